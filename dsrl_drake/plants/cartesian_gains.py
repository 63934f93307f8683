"""Gains and modes of the planar Cartesian impedance law (Rey Sec. 6): the configuration.

:class:`CartesianImpedanceGains` (stiffness bounds, out-of-plane and nullspace gains,
damping ratio, modal-frequency cap) and the damping / inertia modes of
:func:`dsrl_drake.plants.cartesian.task_impedance` (see that module's docstring).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from typing import Literal

import numpy as np

from dsrl_drake.core.checks import as_float_array

__all__ = [
    "DAMPING_MODES",
    "GAIN_NAMES",
    "INERTIA_MODES",
    "CartesianGainFields",
    "CartesianImpedanceGains",
    "DampingMode",
    "InertiaMode",
]

DAMPING_MODES = ("double_diagonalization", "diagonal")
INERTIA_MODES = ("full", "decoupled")

DampingMode = Literal["double_diagonalization", "diagonal"]
InertiaMode = Literal["full", "decoupled"]


@dataclass(frozen=True)
class CartesianGainFields:
    """The gain fields (and defaults) a configuration states, without checks.

    The base of :class:`CartesianImpedanceGains` (which adds ``y_plane`` and
    ``omega_max`` and validates) and of the digging scenario's ``ControllerConfig``;
    :meth:`gain_values` gives them as keywords for :class:`CartesianImpedanceGains`.
    """

    damping_ratio: float = 1.0
    orientation_scale: float = 10.0
    k_out_translation: float = 2000.0
    k_out_rotation: float = 50.0
    k_null: float = 10.0
    d_null: float = 2.0
    s_min: float = 10.0
    s_max: float = 3000.0

    def gain_values(self) -> dict[str, float]:
        """The fields of :class:`CartesianGainFields` as a dict (keywords of the gains)."""
        return {f.name: getattr(self, f.name) for f in fields(CartesianGainFields)}


@dataclass(frozen=True)
class CartesianImpedanceGains(CartesianGainFields):
    """Gains of the planar Cartesian impedance law (Rey Sec. 6), SI units.

    Attributes
    ----------
    damping_ratio : float
        zeta of ``D = 2 zeta sqrt(K Lambda)`` (default 1: critical, Rey Sec. 5.2).
    orientation_scale : float
        ``c_phi``: the pitch stiffness is ``c_phi s`` (Nm/rad per N/m); 10 in Rey Sec. 6.
    k_out_translation : float
        Stiffness holding the world-y position on the task plane (N/m).
    k_out_rotation : float
        Stiffness holding roll and yaw (Nm/rad).
    k_null : float
        Nullspace posture stiffness towards ``q_nominal`` (Nm/rad).
    d_null : float
        Nullspace joint damping (Nm s/rad).
    s_min, s_max : float
        The applied stiffness is ``clip(s, s_min, s_max)`` (N/m); a negative or
        non-finite ``s`` is an error, not clamped.
    y_plane : float
        World y of the task plane (m).
    omega_max : float
        Cap on the closed loop's modal natural frequencies (rad/s), for the sampled
        loop (see :mod:`dsrl_drake.plants.cartesian`); ``inf`` (default) disables it. Set it to
        about ``0.3 / dt`` when the plant step ``dt`` is large.
    """

    y_plane: float = 0.0
    omega_max: float = float("inf")

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            try:
                v = float(v)
            except (TypeError, ValueError) as exc:
                raise TypeError(f"gains.{f.name} must be a number, got {v!r}") from exc
            if np.isnan(v) or (np.isinf(v) and f.name != "omega_max"):
                raise ValueError(f"gains.{f.name} must be finite, got {v}")
            object.__setattr__(self, f.name, v)
        for name in ("damping_ratio", "orientation_scale", "k_out_translation",
                     "k_out_rotation", "k_null", "d_null", "s_min"):
            if getattr(self, name) < 0:
                raise ValueError(f"gains.{name} must be >= 0, got {getattr(self, name)}")
        if self.s_max < self.s_min:
            raise ValueError(f"gains.s_max ({self.s_max}) must be >= gains.s_min ({self.s_min})")
        if not self.omega_max > 0:
            raise ValueError(f"gains.omega_max must be > 0 (inf disables it), got "
                             f"{self.omega_max}")

    def to_vector(self) -> np.ndarray:
        """Pack as a vector in :data:`GAIN_NAMES` order."""
        return np.array([getattr(self, n) for n in GAIN_NAMES], dtype=float)

    @classmethod
    def from_vector(cls, vector: Sequence[float]) -> CartesianImpedanceGains:
        """Inverse of :meth:`to_vector` (validated)."""
        vector = as_float_array("gains vector", vector, ndim=1, shape=(len(GAIN_NAMES),),
                                finite=False)
        return cls(**dict(zip(GAIN_NAMES, vector.tolist())))

    def replace(self, **changes: float) -> CartesianImpedanceGains:
        """A copy with some fields changed (validated)."""
        unknown = set(changes) - set(GAIN_NAMES)
        if unknown:
            raise ValueError(f"unknown gain names {sorted(unknown)}; known: {list(GAIN_NAMES)}")
        return CartesianImpedanceGains(**{**asdict(self), **changes})


#: Field order of :meth:`CartesianImpedanceGains.to_vector`.
GAIN_NAMES: tuple[str, ...] = tuple(f.name for f in fields(CartesianImpedanceGains))
