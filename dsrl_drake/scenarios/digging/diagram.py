"""The digging Diagram (Rey Eq. (36)-(38)), built once, and its per-rollout reset and simulation.

Diagram (:func:`build_digging_diagram`)::

    ReferenceIntegrator --x_ref--> GmrPolicySystem (input_offset = goal)
      state [x1, x2, phi]_ref  <--v_ref, omega_ref--+    | stiffness
      (world frame)                                  |    v
      x_ref, phi_ref ---------------------------> CartesianImpedanceController
                                   v_ref, omega_ref  ^ state(iiwa)   | actuation
                                                     |               v
                            MultibodyPlant (iiwa + shovel + gravel box + pebbles) + SceneGraph
                                 | reaction forces, state(iiwa)
                                 v
                            WeldWrenchSensor (the F/T weld, world frame)

Per rollout (:meth:`DiggingDiagram.reset`): the default Context is restored with
``SetTimeStateAndParametersFrom``; then theta, the bed's pebble state, the arm at
rest at ``q_start`` and the integrator at ``xi(q_start)`` are set and the logs
cleared, so the same theta on the same bed gives bit-identical logs. Also
:func:`initial_policy` (GMR of the demos, Rey Sec. 6).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context, Diagram, DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, VectorLogSink

from dsrl_drake.demos.demonstrations import Demonstrations
from dsrl_drake.plants.digging import GRAVITY, load_digging_demos
from dsrl_drake.policies.gmr import GmrPolicy
from dsrl_drake.scenarios.digging.beds import Bed
from dsrl_drake.scenarios.digging.config import DiggingConfig, as_digging_config
from dsrl_drake.scenarios.digging.scene import Scene, add_scene, solve_tool_pose, tool_pose
from dsrl_drake.scenarios.digging.sleep import PebbleSleeper
from dsrl_drake.scenarios.models import make_control_plant
from dsrl_drake.systems.cartesian_impedance import CartesianImpedanceController
from dsrl_drake.systems.context import sub_contexts
from dsrl_drake.systems.gmr_policy import GmrPolicySystem
from dsrl_drake.systems.reference_integrator import ReferenceIntegrator
from dsrl_drake.systems.wrench_sensor import WeldWrenchSensor

__all__ = ["DiggingDiagram", "build_digging_diagram", "initial_policy"]


def initial_policy(cfg: DiggingConfig | Mapping | str | None = None,
                   default_stiffness: float | None = None, demos: Any = None) -> GmrPolicy:
    """The initial policy of Rey Sec. 6: GMR of the demos, uniform stiffness ``s0``.

    ``GmrPolicy.fit(demos, cfg.policy.n_components, n_in=2, extra_names=("omega",),
    default_stiffness=s0, seed=cfg.policy.em_seed)`` on the goal-centred demos
    (default: ``cfg.demos``); ``s0`` defaults to ``cfg.policy.default_stiffness``.
    """
    cfg = as_digging_config(cfg)
    if demos is None:
        demos = load_digging_demos(cfg.resolve(cfg.demos)).demos
    if not isinstance(demos, Demonstrations):
        raise TypeError(f"demos must be Demonstrations, got {type(demos).__name__}")
    s0 = cfg.policy.default_stiffness if default_stiffness is None else default_stiffness
    return GmrPolicy.fit(demos, cfg.policy.n_components, seed=cfg.policy.em_seed, n_in=2,
                         extra_names=("omega",), default_stiffness=float(s0))


@dataclass
class DiggingDiagram:
    """A built digging Diagram and what a rollout needs to reuse it.

    Attributes
    ----------
    diagram : Diagram
    scene : Scene
        Plant, SceneGraph, model handles, the gravel instance and the pebble bodies.
    controller : CartesianImpedanceController
    policy_system : GmrPolicySystem
        Holds theta (numeric parameter); evaluates the policy at ``x_ref - goal``.
    integrator : ReferenceIntegrator
        State ``[x1, x2, phi]`` of the reference, world frame.
    sensor : WeldWrenchSensor
    loggers : dict[str, VectorLogSink]
        ``"task_state"`` (6), ``"reference"`` (3), ``"stiffness"`` (1), ``"wrench"`` (6).
    simulator : Simulator
    context, default_context : Context
    cfg : DiggingConfig
    policy : GmrPolicy
    q_start : array (7,)
        Arm configuration at the start (solved for ``cfg.episode.start``).
    xi_start : array (3,)
        Tool pose at ``q_start`` (world), the start of the reference.
    goal : array (3,)
        ``cfg.episode.goal`` (world).
    empty_weight : float
        The empty-shovel reading ``m_s g`` (N).
    visualizer : MeshcatVisualizer or None
    """

    diagram: Diagram
    scene: Scene
    controller: CartesianImpedanceController
    policy_system: GmrPolicySystem
    integrator: ReferenceIntegrator
    sensor: WeldWrenchSensor
    loggers: dict[str, VectorLogSink]
    simulator: Simulator
    context: Context
    default_context: Context
    cfg: DiggingConfig
    policy: Any
    q_start: np.ndarray
    xi_start: np.ndarray
    goal: np.ndarray
    empty_weight: float
    visualizer: Any = None
    sleeper: PebbleSleeper | None = None
    _sub: dict = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._sub = sub_contexts(self.context, {
            "policy": self.policy_system, "integrator": self.integrator, "plant": self.scene.plant})
        self._log_contexts = sub_contexts(self.context, self.loggers)

    @property
    def plant(self) -> MultibodyPlant:
        """The simulated plant."""
        return self.scene.plant

    @property
    def plant_context(self) -> Context:
        """The plant's sub-context of :attr:`context`."""
        return self._sub["plant"]

    @property
    def n_steps(self) -> int:
        """Plant steps of one episode."""
        return self.cfg.n_steps

    def reset(self, bed: Bed | None, theta: Sequence[float] | None = None) -> None:
        """Restore the default Context; set theta, the bed, the arm at rest and the reference.

        ``bed=None`` keeps the pebbles at their default (unsettled) positions (for
        scenes without gravel). Logs are cleared. ``bed`` is not checked here (once per
        rollout would redraw the pebble radii): check it once when loading it
        (:func:`load_beds` with the config, :meth:`Bed.check`; :class:`DiggingBackend`
        checks its beds).
        """
        self.context.SetTimeStateAndParametersFrom(self.default_context)
        if theta is not None:
            self.policy_system.set_theta(self._sub["policy"], theta)
        pc = self._sub["plant"]
        plant = self.scene.plant
        if bed is not None:
            plant.SetPositions(pc, self.scene.gravel, bed.q)
            plant.SetVelocities(pc, self.scene.gravel, bed.v)
        iiwa = self.scene.models.iiwa
        plant.SetPositions(pc, iiwa, self.q_start)
        plant.SetVelocities(pc, iiwa, np.zeros(self.q_start.size))
        self.integrator.set_initial_state(self._sub["integrator"], self.xi_start)
        for k, logger in self.loggers.items():
            logger.GetMutableLog(self._log_contexts[k]).Clear()
        if self.sleeper is not None:
            self.sleeper.reset()

    def simulate(self, bed: Bed | None, theta: Sequence[float] | None = None,
                 duration: float | None = None) -> dict[str, np.ndarray]:
        """One rollout: reset, simulate ``duration`` (default the episode), return the logs.

        With pebble sleeping (``cfg.gravel.sleep``) the Simulator advances in chunks
        of ``sleep_interval`` plant steps and :class:`PebbleSleeper` updates the locks
        in between (the same steps and events as one ``AdvanceTo``: without lock
        changes the logs are identical).

        Returns
        -------
        dict
            ``"t" (n+1,)``, ``"xi" (n+1, 3)`` measured tool pose (world),
            ``"xi_dot" (n+1, 3)``, ``"xi_ref" (n+1, 3)`` reference (world),
            ``"stiffness" (n+1, 1)`` applied, ``"wrench" (n+1, 6)`` weld wrench on the
            shovel (world), ``"wall_time"`` and ``"cpu_time"`` (s, this process) of the
            simulation, ``"locked"`` (n_chunks,) pebbles asleep after each chunk.
        """
        dt = self.cfg.dt
        n = self.n_steps if duration is None else int(round(duration / dt))
        self.reset(bed, theta)
        t0, c0 = time.perf_counter(), time.process_time()
        self.simulator.Initialize()
        locked = []
        if self.sleeper is None:
            self.simulator.AdvanceTo(n * dt)
        else:
            k = self.cfg.gravel.sleep_interval
            pc = self._sub["plant"]
            for end in range(k, n + k, k):
                self.simulator.AdvanceTo(min(end, n) * dt)
                if end < n:
                    locked.append(self.sleeper.update(pc))
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        data = {k: lg.GetLog(self._log_contexts[k]) for k, lg in self.loggers.items()}
        ts = data["task_state"].data().T
        if ts.shape[0] != n + 1:  # pragma: no cover - guards Drake's event timing
            raise RuntimeError(f"expected {n + 1} logged samples, got {ts.shape[0]}")
        return {"t": data["task_state"].sample_times().copy(), "xi": ts[:, :3].copy(),
                "xi_dot": ts[:, 3:].copy(), "xi_ref": data["reference"].data().T.copy(),
                "stiffness": data["stiffness"].data().T.copy(),
                "wrench": data["wrench"].data().T.copy(), "wall_time": np.array(wall),
                "cpu_time": np.array(cpu), "locked": np.array(locked, dtype=float)}


def build_digging_diagram(policy: GmrPolicy, cfg: DiggingConfig | Mapping | str | None = None,
                          *, meshcat: Any = None, publish_period: float | None = None
                          ) -> DiggingDiagram:
    """Build policy + integrator + Cartesian impedance controller + plant + F/T weld, once.

    Parameters
    ----------
    policy : GmrPolicy
        Goal-centred inputs ``[x1, x2]`` (n_in = 2), blocks ``velocity`` (2),
        ``omega`` (1), ``stiffness`` (1) (``GmrPolicy.fit(demos, 4, n_in=2,
        extra_names=("omega",), default_stiffness=s0)``).
    cfg : DiggingConfig, mapping or YAML path, optional
        Default :data:`DEFAULT_CONFIG_PATH`.
    meshcat : pydrake.geometry.Meshcat, optional
        Adds a ``MeshcatVisualizer`` (illustration geometry) publishing every
        ``publish_period`` (default ``max(dt, 1/32 s)``). Create it bound to localhost:
        ``Meshcat(MeshcatParams(host="localhost"))``.
    """
    cfg = as_digging_config(cfg)
    if not isinstance(policy, GmrPolicy):
        raise TypeError(f"policy must be a GmrPolicy, got {type(policy).__name__}")
    blocks = dict(policy.blocks)
    if policy.n_in != 2 or blocks.get("velocity") != 2 or blocks.get("omega") != 1 \
            or blocks.get("stiffness") != 1:
        raise ValueError(f"the digging policy needs n_in = 2 and blocks velocity(2), omega(1), "
                         f"stiffness(1); got n_in = {policy.n_in}, blocks {policy.blocks}")
    dt = cfg.dt
    builder = DiagramBuilder()
    scene = add_scene(builder, cfg)
    plant, models = scene.plant, scene.models
    cplant, ch = make_control_plant()
    q_start = solve_tool_pose(cplant, ch.tool_frame, cfg.episode.start)
    xi_start = tool_pose(cplant, ch.tool_frame, q_start)
    goal = np.array(cfg.episode.goal, dtype=float)
    c = cfg.controller
    controller = builder.AddNamedSystem("controller", CartesianImpedanceController(
        cplant, ch.tool_frame, gains=c.gains(), q_nominal=q_start, damping_mode=c.damping_mode,
        time_step=dt if c.cap_at_time_step else None))
    policy_system = builder.AddNamedSystem("policy", GmrPolicySystem(
        policy, input_offset=goal[:2]))
    integrator = builder.AddNamedSystem("integrator", ReferenceIntegrator.from_policy(
        policy, dt, xi_start))
    sensor = builder.AddNamedSystem("ft_weld", WeldWrenchSensor(plant, models.shovel_weld,
                                                                model_plant=cplant))

    builder.Connect(integrator.get_state_output_port("velocity"),
                    policy_system.get_x_ref_input_port())
    for block in ("velocity", "omega"):
        builder.Connect(policy_system.get_block_output_port(block),
                        integrator.get_rate_input_port(block))
    builder.Connect(integrator.get_state_output_port("velocity"),
                    controller.get_reference_input_port("x_ref"))
    builder.Connect(integrator.get_state_output_port("omega"),
                    controller.get_reference_input_port("phi_ref"))
    builder.Connect(policy_system.get_block_output_port("velocity"),
                    controller.get_reference_input_port("v_ref"))
    builder.Connect(policy_system.get_block_output_port("omega"),
                    controller.get_reference_input_port("omega_ref"))
    builder.Connect(policy_system.get_block_output_port("stiffness"),
                    controller.get_reference_input_port("stiffness"))
    builder.Connect(plant.get_state_output_port(models.iiwa), controller.get_state_input_port())
    builder.Connect(controller.get_actuation_output_port(),
                    plant.get_actuation_input_port(models.iiwa))
    builder.Connect(plant.get_reaction_forces_output_port(),
                    sensor.get_reaction_forces_input_port())
    builder.Connect(plant.get_state_output_port(models.iiwa), sensor.get_state_input_port())

    loggers = {
        "task_state": LogVectorOutput(controller.get_task_state_output_port(), builder, dt),
        "reference": LogVectorOutput(integrator.GetOutputPort("integrated_state"), builder, dt),
        "stiffness": LogVectorOutput(controller.GetOutputPort("applied_stiffness"), builder,
                                     dt),
        "wrench": LogVectorOutput(sensor.get_output_port(), builder, dt),
    }
    for name, logger in loggers.items():
        logger.set_name(f"{name}_logger")
    visualizer = None
    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams

        params = MeshcatVisualizerParams()
        params.publish_period = max(dt, 1.0 / 32) if publish_period is None else publish_period
        visualizer = MeshcatVisualizer.AddToBuilder(builder, scene.scene_graph, meshcat, params)
    diagram = builder.Build()
    diagram.set_name("iiwa_digging")
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    m_s = plant.CalcTotalMass(plant.CreateDefaultContext(), [models.shovel])
    handle = DiggingDiagram(
        diagram=diagram, scene=scene, controller=controller, policy_system=policy_system,
        integrator=integrator, sensor=sensor, loggers=loggers, simulator=simulator,
        context=context, default_context=context.Clone(), cfg=cfg, policy=policy,
        q_start=q_start, xi_start=xi_start, goal=goal, empty_weight=float(m_s * GRAVITY),
        visualizer=visualizer,
        sleeper=PebbleSleeper(scene, cfg) if cfg.gravel.sleep and cfg.gravel.count else None)
    plant.SetPositions(handle.plant_context, models.iiwa, q_start)
    handle.default_context.SetTimeStateAndParametersFrom(context)
    return handle
