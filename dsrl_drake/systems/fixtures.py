"""The Buchli Sec. 5.2 fixtures as LeafSystems: the switch's detent, the door hinge's friction.

Each drives a plant's applied-generalized-force input from one joint's state; the
arithmetic is :mod:`dsrl_drake.plants.fixtures`. Used by
:class:`~dsrl_drake.scenarios.switch_door.LightSwitchEnvironment` and
:class:`~dsrl_drake.scenarios.switch_door.DoorEnvironment`.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from dsrl_drake.plants.fixtures import detent_torque, regularized_coulomb

__all__ = ["DetentTorque", "HingeFriction", "JointTorqueSystem"]


class JointTorqueSystem(LeafSystem):
    """A torque on one joint from its state, as a plant applied-generalized-force vector.

    The base of the fixtures below; subclass it with your own :meth:`torque` for
    another passive joint (a spring, a ratchet, ...).

    Input ``state`` (2,): ``[psi, psi_dot]`` of the fixture's joint; output
    ``generalized_force`` (nv,): :meth:`torque` of that state at velocity index
    ``v_index``, zero elsewhere.
    """

    def __init__(self, nv: int, v_index: int):
        super().__init__()
        self.nv, self.v_index = int(nv), int(v_index)
        self._in = self.DeclareVectorInputPort("state", 2)
        self.DeclareVectorOutputPort("generalized_force", self.nv, self._calc)

    def torque(self, state: np.ndarray) -> float:
        """The joint torque at ``state = [psi, psi_dot]``: what a subclass defines.

        (LeafSystem's metaclass does not combine with ``abc.ABCMeta``, so this base
        raises instead of being an ``abstractmethod``.)
        """
        raise NotImplementedError(f"{type(self).__name__} must define torque(state)")

    def _calc(self, context, out: BasicVector) -> None:
        f = np.zeros(self.nv)
        f[self.v_index] = self.torque(self._in.Eval(context))
        out.SetFromVector(f)


class DetentTorque(JointTorqueSystem):
    """Detent torque on one joint as a plant applied-generalized-force vector.

    Input ``state`` (2,): ``[psi, psi_dot]`` of the switch instance; output
    ``generalized_force`` (nv,): ``detent_torque(psi)`` at velocity index ``v_index``,
    zero elsewhere (the joint's viscous damping is in the SDF).
    """

    def __init__(self, nv: int, v_index: int, psi0: float, tau_b: float):
        super().__init__(nv, v_index)
        self.psi0, self.tau_b = float(psi0), float(tau_b)

    def torque(self, state: np.ndarray) -> float:
        """``detent_torque(psi, psi0, tau_b)``."""
        return detent_torque(state[0], self.psi0, self.tau_b)


class HingeFriction(JointTorqueSystem):
    """Regularized Coulomb torque on one joint as an applied-generalized-force vector.

    Input ``state`` (2,) ``[psi, omega]``; output (nv,) with
    ``regularized_coulomb(omega, tau_s, omega_s)`` at ``v_index``.
    """

    def __init__(self, nv: int, v_index: int, tau_s: float, omega_s: float):
        super().__init__(nv, v_index)
        self.tau_s, self.omega_s = float(tau_s), float(omega_s)

    def torque(self, state: np.ndarray) -> float:
        """``regularized_coulomb(omega, tau_s, omega_s)``."""
        return regularized_coulomb(state[1], self.tau_s, self.omega_s)
