"""Buchli Sec. 5.2 manipulation tasks: the light switch (and the door's friction).

Light switch (Buchli Sec. 5.2.1): ``models/light_switch.sdf`` (a lever on a revolute
joint ``toggle``) placed in the 3-DOF arm's workspace; the arm's tip sphere pushes the
lever by contact (Drake point contact). The two stable positions come from a detent
torque (:class:`DetentTorque`, a double well on the toggle angle psi)::

    V(psi) = E (1 - (psi / psi0)^2)^2,    tau = -dV/dpsi,
    E = tau_b 3 sqrt(3) psi0 / 8          (max |dV/dpsi| = tau_b, the breakaway torque,
                                           at |psi| = psi0 / sqrt(3))

so the switch rests at ``-psi0`` (off) or ``+psi0`` (on) and flips only when pushed
past ``psi = 0`` against up to ``tau_b``. :class:`LightSwitchEnvironment` plugs it into
:func:`dsrl_drake.scenarios.joint_pd.build_joint_pd_diagram` and logs the switch state
``[psi, psi_dot]`` as ``extras["switch"]``.

Cost term ``switch_flipped`` (terminal, Buchli: 0 if flipped, else 500):
:class:`~dsrl_drake.learning.costs.SwitchFlippedCost`.

Door (Buchli Sec. 5.2.2): ``models/door.sdf`` (a 10 kg panel on a vertical hinge) in
the iiwa's workspace; the hinge's static friction is a regularized Coulomb torque
``-tau_s tanh(omega / omega_s)`` (:class:`HingeFriction`, :func:`regularized_coulomb`)
whose breakaway torque ``tau_s`` the initial (low) gains cannot exceed;
:class:`DoorEnvironment` logs ``[psi, psi_dot]`` as ``extras["door"]``. Cost term
``door_opening`` (terminal): ``10^4 max(0, psi_max - psi_N)``, psi_max = 0.3 rad
(:class:`~dsrl_drake.learning.costs.DoorOpeningCost`). The regularization makes the hinge creep at
``omega_s atanh(tau / tau_s)`` under a sub-breakaway torque ``tau`` (explicit friction:
``omega_s`` is bounded below by ``tau_s dt / I`` for stability).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from dsrl_drake.plants.fixtures import detent_energy, detent_torque, regularized_coulomb
from dsrl_drake.scenarios.joint_pd import JointPdEnvironment
from dsrl_drake.scenarios.models import models_dir
from dsrl_drake.systems.fixtures import DetentTorque, HingeFriction

__all__ = ["DetentTorque", "DoorConfig", "DoorEnvironment", "HingeFriction",
           "LightSwitchEnvironment", "SwitchConfig", "detent_energy", "detent_torque",
           "regularized_coulomb"]


# ------------------------------------------------------------- the environment
@dataclass
class SwitchConfig:
    """Where the switch is and how it clicks.

    The pivot sits at horizontal radius ``radius`` from the arm's SR axis, at azimuth
    ``azimuth`` (rad, the SR angle) and height ``height`` (m); the toggle axis is radial
    (so pushing the lever along the tip's arc of decreasing SR turns it from -psi0 to
    +psi0).

    Attributes
    ----------
    psi0 : rad, the stable positions +-psi0 (the switch starts at -psi0, "off").
    tau_b : Nm, breakaway torque of the detent.
    flip_threshold : rad, the switch counts as flipped when psi_N > this.
    """

    azimuth: float = -0.3
    radius: float = 0.173
    height: float = 0.014
    psi0: float = 0.3
    tau_b: float = 0.06
    flip_threshold: float = 0.0
    model_path: str | None = None


class _HingedFixture(JointPdEnvironment):
    """A one-joint fixture welded at ``(radius, azimuth, height)`` around the arm's base
    axis, with a generalized-force system on its joint; logs the fixture's state.

    Subclasses set ``model_file``, ``base_frame``, ``joint_name``, ``system_name``,
    ``signal``, ``config_type`` (the config dataclass, default-constructed when no
    ``cfg`` is given) and ``torque_type`` with ``torque_args``: the joint's torque system
    is ``torque_type(nv, v_index, *(cfg.<arg> for arg in torque_args))``.
    """

    model_file = base_frame = joint_name = system_name = signal = ""
    config_type: type = type(None)
    torque_type: type = LeafSystem
    torque_args: tuple[str, ...] = ()

    def __init__(self, cfg=None):
        self.cfg = self.config_type() if cfg is None else cfg
        self.instance = None

    def pose(self) -> RigidTransform:
        c = self.cfg
        p = [c.radius * np.cos(c.azimuth), c.radius * np.sin(c.azimuth), c.height]
        return RigidTransform(RollPitchYaw(0.0, 0.0, c.azimuth), p)

    def add_models(self, plant: MultibodyPlant) -> None:
        path = self.cfg.model_path or str(models_dir() / self.model_file)
        (self.instance,) = Parser(plant).AddModels(path)
        plant.WeldFrames(plant.world_frame(),
                         plant.GetFrameByName(self.base_frame, self.instance), self.pose())

    def torque_system(self, nv: int, v_index: int) -> LeafSystem:
        """The generalized-force system on the fixture's joint (velocity ``v_index``)."""
        return self.torque_type(nv, v_index, *(getattr(self.cfg, a) for a in self.torque_args))

    def add_systems(self, builder: DiagramBuilder, plant: MultibodyPlant) -> dict:
        joint = plant.GetJointByName(self.joint_name, self.instance)
        system = builder.AddNamedSystem(self.system_name, self.torque_system(
            plant.num_velocities(), joint.velocity_start()))
        state = plant.get_state_output_port(self.instance)
        builder.Connect(state, system.get_input_port(0))
        builder.Connect(system.get_output_port(0),
                        plant.get_applied_generalized_force_input_port())
        return {self.signal: state}


class LightSwitchEnvironment(_HingedFixture):
    """The switch model, its detent and the logged switch state (``"switch"``)."""

    model_file, base_frame, joint_name = "light_switch.sdf", "switch_base", "toggle"
    system_name, signal = "detent", "switch"
    config_type, torque_type, torque_args = SwitchConfig, DetentTorque, ("psi0", "tau_b")

    def set_default_state(self, diagram, plant, root_context) -> None:
        ctx = plant.GetMyMutableContextFromRoot(root_context)
        plant.SetPositionsAndVelocities(ctx, self.instance, [-self.cfg.psi0, 0.0])


@dataclass
class DoorConfig:
    """Door placement (hinge on a vertical axis at ``radius`` from the iiwa's base axis,
    azimuth ``azimuth``, frame height ``height``; the panel extends radially outwards)
    and hinge friction (``tau_s`` Nm breakaway, ``omega_s`` rad/s regularization)."""

    azimuth: float = 0.1
    radius: float = 0.35
    height: float = 0.0
    tau_s: float = 6.0
    omega_s: float = 0.01
    model_path: str | None = None


class DoorEnvironment(_HingedFixture):
    """The door model, its hinge friction and the logged door state (``"door"``)."""

    model_file, base_frame, joint_name = "door.sdf", "door_frame", "hinge"
    system_name, signal = "hinge_friction", "door"
    config_type, torque_type, torque_args = DoorConfig, HingeFriction, ("tau_s", "omega_s")
