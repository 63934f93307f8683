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

__all__ = ["DetentTorque", "HingeFriction"]


class DetentTorque(LeafSystem):
    """Detent torque on one joint as a plant applied-generalized-force vector.

    Input ``state`` (2,): ``[psi, psi_dot]`` of the switch instance; output
    ``generalized_force`` (nv,): ``detent_torque(psi)`` at velocity index ``v_index``,
    zero elsewhere (the joint's viscous damping is in the SDF).
    """

    def __init__(self, nv: int, v_index: int, psi0: float, tau_b: float):
        super().__init__()
        self.nv, self.v_index = int(nv), int(v_index)
        self.psi0, self.tau_b = float(psi0), float(tau_b)
        self._in = self.DeclareVectorInputPort("state", 2)
        self.DeclareVectorOutputPort("generalized_force", self.nv, self._calc)

    def _calc(self, context, out: BasicVector) -> None:
        psi = self._in.Eval(context)[0]
        f = np.zeros(self.nv)
        f[self.v_index] = detent_torque(psi, self.psi0, self.tau_b)
        out.SetFromVector(f)


class HingeFriction(LeafSystem):
    """Regularized Coulomb torque on one joint as an applied-generalized-force vector.

    Input ``state`` (2,) ``[psi, omega]``; output (nv,) with
    ``regularized_coulomb(omega, tau_s, omega_s)`` at ``v_index``.
    """

    def __init__(self, nv: int, v_index: int, tau_s: float, omega_s: float):
        super().__init__()
        self.nv, self.v_index = int(nv), int(v_index)
        self.tau_s, self.omega_s = float(tau_s), float(omega_s)
        self._in = self.DeclareVectorInputPort("state", 2)
        self.DeclareVectorOutputPort("generalized_force", self.nv, self._calc)

    def _calc(self, context, out: BasicVector) -> None:
        f = np.zeros(self.nv)
        f[self.v_index] = regularized_coulomb(self._in.Eval(context)[1], self.tau_s,
                                              self.omega_s)
        out.SetFromVector(f)
