"""A shipped fixture model alone in a plant (for the model checks of the fixture tests)."""

from __future__ import annotations

from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from dsrl_drake.scenarios.models import models_dir


def welded_model(file_name: str, base_frame: str, joint_name: str, time_step: float = 0.002):
    """``models/<file_name>`` welded to the world at ``base_frame`` in a finalized
    plant of step ``time_step``; returns ``(plant, joint)`` (the joint ``joint_name``)."""
    plant = MultibodyPlant(time_step)
    (inst,) = Parser(plant).AddModels(str(models_dir() / file_name))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(base_frame, inst))
    plant.Finalize()
    return plant, plant.GetJointByName(joint_name, inst)
