"""The KUKA digging task of Rey Sec. 6: scene config, plant, gravel beds, Diagram and backend.

One Drake Diagram (:func:`build_digging_diagram`, Rey Eq. (36)-(38)): reference
integrator -> GMR policy -> Cartesian impedance controller -> MultibodyPlant (iiwa 14
+ shovel on the F/T weld + gravel box + pebbles) -> :class:`WeldWrenchSensor`; built
once and reset per rollout on a stored gravel :class:`Bed`; :class:`DiggingBackend`
runs rollouts for PI². The design of the scene (why planar pebbles, their size,
friction and density, the teacher, sleeping; measured trade-offs) is in
``docs/digging_design.md``.

Modules
-------
``config``         :class:`DiggingConfig` and its sections, :func:`load_digging_config`
``plant_config``   :class:`PlantConfig` (Drake's ``MultibodyPlantConfig`` + directives)
``scene``          the plant and SceneGraph (:func:`add_scene`), tool-pose helpers
``beds``           :class:`Bed`, :func:`settle_bed`, :func:`load_beds`
``sleep``          :class:`PebbleSleeper`
``diagram``        :func:`build_digging_diagram`, :class:`DiggingDiagram`, :func:`initial_policy`
``backend``        :class:`DiggingBackend`, :func:`build_digging_backend`,
                   :func:`digging_backend_spec`
"""

from dsrl_drake.scenarios.digging.backend import (
    BED_MODES,
    DiggingBackend,
    build_digging_backend,
    digging_backend_spec,
)
from dsrl_drake.scenarios.digging.beds import (
    Bed,
    bed_surface,
    bed_surface_profile,
    load_beds,
    settle_bed,
)
from dsrl_drake.scenarios.digging.config import (
    DEFAULT_CONFIG_PATH,
    SMOKE_CONFIG_PATH,
    ControllerConfig,
    DiggingConfig,
    EpisodeConfig,
    GravelConfig,
    PolicyConfig,
    TeacherConfig,
    as_digging_config,
    load_digging_config,
    rebase_scene_paths,
)
from dsrl_drake.scenarios.digging.diagram import (
    DiggingDiagram,
    build_digging_diagram,
    initial_policy,
)
from dsrl_drake.scenarios.digging.plant_config import DEFAULT_PLANT, PlantConfig
from dsrl_drake.scenarios.digging.scene import (
    GRAVEL_INSTANCE,
    Scene,
    add_scene,
    solve_tool_pose,
    tool_pose,
)
from dsrl_drake.scenarios.digging.sleep import PebbleSleeper
from dsrl_drake.systems.wrench_sensor import WeldWrenchSensor

__all__ = [
    "BED_MODES",
    "DEFAULT_CONFIG_PATH",
    "DEFAULT_PLANT",
    "GRAVEL_INSTANCE",
    "SMOKE_CONFIG_PATH",
    "Bed",
    "ControllerConfig",
    "DiggingBackend",
    "DiggingConfig",
    "DiggingDiagram",
    "EpisodeConfig",
    "GravelConfig",
    "PebbleSleeper",
    "PlantConfig",
    "PolicyConfig",
    "Scene",
    "TeacherConfig",
    "WeldWrenchSensor",
    "add_scene",
    "as_digging_config",
    "bed_surface",
    "bed_surface_profile",
    "build_digging_backend",
    "build_digging_diagram",
    "digging_backend_spec",
    "initial_policy",
    "load_beds",
    "load_digging_config",
    "rebase_scene_paths",
    "settle_bed",
    "solve_tool_pose",
    "tool_pose",
]
