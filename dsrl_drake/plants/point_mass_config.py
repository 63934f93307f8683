"""Configuration of the impedance-controlled point mass (Rey Sec. 5.2, 5.4): numpy core.

:class:`PointMassConfig` (time step, horizon, mass, damping, stiffness bounds and
mode, the disturbances of :mod:`dsrl_drake.plants.force_fields`), the trial
conditions :class:`Situation` and :func:`expand_situations`, and the stiffness-mode
and bound checks the impedance law (:mod:`dsrl_drake.plants.point_mass`) shares.

Stiffness modes: *isotropic* (the policy outputs one stiffness, used for every
dimension, Rey App. C.1) or *diagonal* (one stiffness per dimension, Rey Sec. 5.2).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from dsrl_drake.core.checks import as_float_array, check_int, check_positive
from dsrl_drake.plants.force_fields import DivergentFieldSpec, HalfPlaneSpec, as_float_tuple

__all__ = [
    "STIFFNESS_MODES",
    "PointMassConfig",
    "Situation",
    "check_stiffness_bounds",
    "expand_situations",
    "stiffness_mode_of",
]

#: ``"isotropic"``: one stiffness for every dimension; ``"diagonal"``: one per dimension.
STIFFNESS_MODES = ("isotropic", "diagonal")


def stiffness_mode_of(n_stiffness: int, dims: int) -> str:
    """``"isotropic"`` for one stiffness, ``"diagonal"`` for ``dims`` (``dims > 1``)."""
    if n_stiffness == dims and dims > 1:
        return "diagonal"
    if n_stiffness == 1:
        return "isotropic"
    raise ValueError(f"a stiffness of size {n_stiffness} fits neither isotropic (1) nor "
                     f"diagonal ({dims}) control of {dims} dimensions")


def check_stiffness_bounds(s_min: float, s_max: float) -> tuple[float, float]:
    """Validated bounds ``0 <= s_min <= s_max`` of the applied stiffness (Rey Sec. 5.2).

    ``s_min`` must be finite, ``s_max`` may be ``inf``. Returns them as floats;
    ``TypeError`` for non-numbers, ``ValueError`` otherwise.
    """
    try:
        lo, hi = float(s_min), float(s_max)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"s_min and s_max must be numbers, got {s_min!r}, {s_max!r}") from exc
    if not np.isfinite(lo) or lo < 0:
        raise ValueError(f"s_min must be finite and >= 0, got {lo}")
    if np.isnan(hi) or hi < lo:
        raise ValueError(f"s_max must be >= s_min = {lo}, got {hi}")
    return lo, hi


@dataclass(frozen=True)
class Situation:
    """One trial condition of a rollout (Rey Sec. 5.4: with or without disturbance).

    Each disturbance of the config is multiplied by its scale (1: as configured,
    0: off). A scale for a disturbance the config does not have is ignored.
    """

    name: str = "nominal"
    field_scale: float = 1.0
    half_plane_scale: float = 1.0

    def __post_init__(self) -> None:
        for attr in ("field_scale", "half_plane_scale"):
            v = float(as_float_array(attr, getattr(self, attr), ndim=0))
            object.__setattr__(self, attr, v)


@dataclass(frozen=True)
class PointMassConfig:
    """The impedance-controlled point mass of Rey Sec. 5 (state units: mm, s, kg).

    The paper gives no mass, damping, time step or horizon. Defaults, for the LASA
    millimetre workspace (~50 mm wide, demos of 2.5-5 s, speeds up to ~60 mm/s):

    - ``dt = 0.01`` s and ``n_steps = 600`` (6 s): the PI² studies' policy time step
      and horizon.
    - ``mass = 0.1`` kg: with positions in mm, forces are mN and stiffness N/m
      (mN/mm). Rey's s0 = 10-20 N/m then give natural frequencies sqrt(s/m) of
      10-14 rad/s, fast against the ~0.25 Hz LASA motions, so the undisturbed point
      mass tracks the reference closely (Rey Fig. 12: "tracks almost perfectly";
      NShape, s = 10: max error 1.4 mm, mean 0.4 mm), while a constant disturbance f
      still moves it by f / s. With m = 1 kg the lag would be ~5 mm (10 % of the
      workspace) from inertia alone.
    - ``damping = 0.1`` N s/m ("some damping", Rey Sec. 5.2): a lag of ``c v / s``
      ~ 0.6 mm at 60 mm/s with s = 10.
    - ``s_min = 1`` N/m: keeps ``sqrt(s m)`` real and the controller alive when the
      learned stiffness goes to or below zero.
    - ``s_max = 500`` N/m: ``omega dt = 0.71``, inside the stability limit of
      semi-implicit Euler for a critically damped axis,
      ``s dt^2/m + 4 sqrt(s dt^2/m) + 2 c dt/m < 4`` (``s < 680`` N/m here; see
      :meth:`max_stable_stiffness`, checked at construction).

    Attributes
    ----------
    dt : float
        Time step of the policy, the reference integrator, the controller and the
        plant (s).
    n_steps : int
        Episode length in steps.
    mass : float
        Point mass m (the plant's body mass and the controller's m, Rey Sec. 5.2).
    damping : float
        Viscous damping c of Rey Eq. (31) (force per unit velocity), applied
        explicitly at the previous step's velocity.
    s_min, s_max : float
        Bounds of the applied stiffness.
    stiffness_mode : {"auto", "isotropic", "diagonal"}
        Checked against the policy's stiffness block (``"auto"``: from its size).
    fixed_stiffness : tuple of float, optional
        Constant stiffness (1 or d values) for a policy without a stiffness block.
    field : DivergentFieldSpec, optional
        The divergent force field (Rey Eq. (50)); None: none.
    half_plane : HalfPlaneSpec, optional
        The half-plane constant force (Rey Sec. 5.4); None: none.
    model_path : str, optional
        SDF of the point mass (default: the repository's ``models/point_mass_2d.sdf``).
    """

    dt: float = 0.01
    n_steps: int = 600
    mass: float = 0.1
    damping: float = 0.1
    s_min: float = 1.0
    s_max: float = 500.0
    stiffness_mode: Literal["auto", "isotropic", "diagonal"] = "auto"
    fixed_stiffness: tuple[float, ...] | None = None
    field: DivergentFieldSpec | None = None
    half_plane: HalfPlaneSpec | None = None
    model_path: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "dt", check_positive("dt", self.dt))
        object.__setattr__(self, "n_steps", check_int("n_steps", self.n_steps, minimum=1))
        object.__setattr__(self, "mass", check_positive("mass", self.mass))
        object.__setattr__(self, "damping",
                           check_positive("damping", self.damping, allow_zero=True))
        lo, hi = check_stiffness_bounds(self.s_min, self.s_max)
        object.__setattr__(self, "s_min", lo)
        object.__setattr__(self, "s_max", hi)
        limit = self.max_stable_stiffness()
        if np.isfinite(hi) and hi >= limit:
            raise ValueError(f"s_max = {hi} makes the discrete point mass unstable (semi-"
                             f"implicit Euler, critically damped: needs s < {limit:.4g} for "
                             f"mass {self.mass}, damping {self.damping}, dt {self.dt}); "
                             "lower s_max or dt (s_max = inf skips this check)")
        if self.stiffness_mode not in ("auto",) + STIFFNESS_MODES:
            raise ValueError(f"stiffness_mode must be 'auto', 'isotropic' or 'diagonal', got "
                             f"{self.stiffness_mode!r}")
        if self.fixed_stiffness is not None:
            fs = as_float_tuple("fixed_stiffness", self.fixed_stiffness, 1)
            if not fs or min(fs) < 0:
                raise ValueError(f"fixed_stiffness must be non-empty and >= 0, got {fs}")
            object.__setattr__(self, "fixed_stiffness", fs)
        if self.field is not None and not isinstance(self.field, DivergentFieldSpec):
            raise TypeError(f"field must be a DivergentFieldSpec, got {type(self.field).__name__}")
        if self.half_plane is not None and not isinstance(self.half_plane, HalfPlaneSpec):
            raise TypeError(f"half_plane must be a HalfPlaneSpec, got "
                            f"{type(self.half_plane).__name__}")

    def max_stable_stiffness(self) -> float:
        """Largest stiffness for which one undisturbed axis is stable (discrete).

        The step of one axis with stiffness s, damping ``D + c`` (``D = 2 sqrt(s m)``)
        has the characteristic polynomial ``l^2 - (2 - a - b) l + (1 - b)`` with
        ``a = s dt^2 / m``, ``b = (D + c) dt / m``; it is stable (Jury) iff
        ``b < 2`` and ``a + 2 b < 4``, i.e. ``a + 4 sqrt(a) + 2 c dt / m < 4``.
        (The first condition then holds too.) Returns 0 if ``2 c dt / m >= 4``.
        """
        k = 4.0 - 2.0 * self.damping * self.dt / self.mass
        if k <= 0:
            return 0.0
        root = -2.0 + np.sqrt(4.0 + k)  # sqrt(a) solving a + 4 sqrt(a) = k
        # b < 2 also needs 2 sqrt(a) + c dt/m < 2, weaker than the above when k > 0.
        return float(root * root * self.mass / self.dt ** 2)

    def stiffness_size(self, policy: Any, dims: int) -> int:
        """Size of the stiffness the controller receives (the policy's block or fixed).

        Raises ``ValueError`` if the policy has no stiffness block and no
        ``fixed_stiffness`` is given, if both are given, or if the size disagrees
        with ``stiffness_mode``.
        """
        slices = getattr(policy, "block_slices", {})
        if "stiffness" in slices:
            if self.fixed_stiffness is not None:
                raise ValueError("the policy has a stiffness block; do not also give "
                                 "fixed_stiffness")
            sl = slices["stiffness"]
            n = sl.stop - sl.start
        elif self.fixed_stiffness is not None:
            n = len(self.fixed_stiffness)
        else:
            raise ValueError("the policy has no 'stiffness' output block: give "
                             "fixed_stiffness in the config")
        mode = stiffness_mode_of(n, dims)
        if self.stiffness_mode != "auto" and mode != self.stiffness_mode:
            raise ValueError(f"stiffness_mode is {self.stiffness_mode!r} but the stiffness "
                             f"has size {n} ({mode}) for {dims} dimensions")
        return n


def expand_situations(starts, situations: Sequence[Situation] | None = None):
    """The S axis of a rollout: every start state with every situation (start-major).

    Parameters
    ----------
    starts : array (n_starts, d) or (d,)
    situations : sequence of Situation, optional
        Default: one :class:`Situation` (every configured disturbance on).

    Returns
    -------
    x0s : array (n_starts * n_situations, d)
    sits : list of Situation (same length)
        Index ``s = i_start * n_situations + i_situation``.
    """
    starts = as_float_array("starts", np.atleast_2d(starts), ndim=2)
    situations = [Situation()] if situations is None else list(situations)
    if not situations:
        raise ValueError("situations must hold at least one Situation")
    for i, sit in enumerate(situations):
        if not isinstance(sit, Situation):
            raise TypeError(f"situations[{i}] must be a Situation, got {type(sit).__name__}")
    x0s = np.repeat(starts, len(situations), axis=0)
    return x0s, situations * starts.shape[0]

