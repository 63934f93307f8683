"""The Buchli Sec. 5.2 fixtures in numpy: the light switch's detent, the door hinge's friction.

Light switch: a double well on the toggle angle psi::

    V(psi) = E (1 - (psi / psi0)^2)^2,    tau = -dV/dpsi,
    E = tau_b 3 sqrt(3) psi0 / 8          (max |dV/dpsi| = tau_b, the breakaway torque,
                                           at |psi| = psi0 / sqrt(3))

Door hinge: the regularized Coulomb torque ``-tau_s tanh(omega / omega_s)``. The
Drake adapters are :class:`dsrl_drake.systems.fixtures.DetentTorque` and
:class:`dsrl_drake.systems.fixtures.HingeFriction`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["detent_energy", "detent_torque", "regularized_coulomb"]


def detent_energy(psi0: float, tau_b: float) -> float:
    """Barrier height ``E`` (J) of the double well with breakaway torque ``tau_b``."""
    return float(tau_b) * 3.0 * np.sqrt(3.0) * float(psi0) / 8.0


def detent_torque(psi, psi0: float, tau_b: float) -> np.ndarray:
    """``-dV/dpsi = 4 E x (1 - x^2) / psi0`` with ``x = psi / psi0`` (Nm)."""
    x = np.asarray(psi, dtype=float) / psi0
    return 4.0 * detent_energy(psi0, tau_b) * x * (1.0 - x * x) / psi0


def regularized_coulomb(omega, tau_static: float, omega_s: float = 0.01) -> np.ndarray:
    """Regularized Coulomb friction torque ``-tau_s tanh(omega / omega_s)`` (door hinge)."""
    return -float(tau_static) * np.tanh(np.asarray(omega, dtype=float) / float(omega_s))
