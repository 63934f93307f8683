"""Options of the PI² / PI^BB learner (:class:`Pi2Config`), validated declaratively.

Every field has one check in :data:`FIELD_CHECKS`; an error names the full key path
(``Pi2Config.h: must be > 0, got -1``, or ``config.pi2.h: ...`` when a run config
passes ``where="config.pi2"`` to :meth:`Pi2Config.from_dict`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from dsrl_drake.core.checks import check_int

__all__ = ["ADAPTIVE_UPDATES", "ADAPT_ON", "ANNEALINGS", "COVARIANCE_FIELDS", "FIELD_CHECKS",
           "TEMPERATURES", "TIME_AVERAGED_UPDATES", "UPDATES", "Pi2Config", "check_choice",
           "check_number", "exploration_scale"]

UPDATES = ("pibb", "pi2", "pibb-cma", "pi2-cma", "cma-es", "cem")
#: Updates that adapt the exploration covariance (:mod:`dsrl_drake.learning.pi2.covariance`).
ADAPTIVE_UPDATES = ("pibb-cma", "pi2-cma", "cma-es", "cem")
#: Updates whose mean step is the time-averaged PI² of Buchli Table 1.
TIME_AVERAGED_UPDATES = ("pi2", "pi2-cma")
#: What the covariance is estimated from under stable sampling / bounds.
ADAPT_ON = ("draws", "samples")
#: The options of the adaptive updates (only allowed, and only serialised, with one).
COVARIANCE_FIELDS = ("covariance_rate", "eigenvalue_floor", "eigenvalue_ceiling",
                     "elite_fraction", "adapt_on")
TEMPERATURES = ("range", "median")
ANNEALINGS = ("rey", "decay", "none")


# ----------------------------------------------------------------------- checks
def _is_number(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(
        v, (bool, np.bool_))


def _is_sequence(v) -> bool:
    return not isinstance(v, (str, bytes, Mapping)) and isinstance(v, (Sequence, np.ndarray))


def check_number(path: str, v, *, lo=None, hi=None, lo_open=False) -> float:
    """A finite number in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``); errors name ``path``."""
    if not _is_number(v):
        raise TypeError(f"{path}: must be a number, got {type(v).__name__} {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"{path}: must be finite, got {v}")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise ValueError(f"{path}: must be {'>' if lo_open else '>='} {lo}, got {v}")
    if hi is not None and v > hi:
        raise ValueError(f"{path}: must be <= {hi}, got {v}")
    return v


def check_choice(path: str, v, choices: Sequence[str]) -> str:
    """One of the strings ``choices``; errors name ``path``."""
    if not isinstance(v, str):
        raise TypeError(f"{path}: must be a string, one of {choices}, "
                        f"got {type(v).__name__} {v!r}")
    if v not in choices:
        raise ValueError(f"{path}: must be one of {choices}, got {v!r}")
    return v


def _integer(minimum: int) -> Callable[[str, Any], int]:
    def check(path: str, v) -> int:
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
            raise TypeError(f"{path}: must be an integer, got {type(v).__name__} {v!r}")
        if int(v) < minimum:
            raise ValueError(f"{path}: must be >= {minimum}, got {v}")
        return int(v)
    return check


def _number(**limits) -> Callable[[str, Any], float]:
    return lambda path, v: check_number(path, v, **limits)


def _choice(choices: Sequence[str]) -> Callable[[str, Any], str]:
    return lambda path, v: check_choice(path, v, choices)


def _boolean(path: str, v) -> bool:
    if not isinstance(v, (bool, np.bool_)):
        raise TypeError(f"{path}: must be a bool, got {type(v).__name__} {v!r}")
    return bool(v)


def _float_or_seq(path: str, v, *, allow_none: bool):
    """float | None | sequence of floats -> float | None | tuple (JSON-friendly)."""
    if v is None and allow_none:
        return None
    if _is_number(v):
        return float(v)
    if not _is_sequence(v):
        raise TypeError(f"{path}: must be a number or a sequence of numbers, "
                        f"got {type(v).__name__}")
    out = []
    for i, x in enumerate(v):
        if not _is_number(x):
            raise TypeError(f"{path}[{i}]: must be a number, got {x!r}")
        out.append(float(x))
    if not out:
        raise ValueError(f"{path}: must not be empty")
    return tuple(out)


def _bounds(path: str, b):
    if b is None:
        return None
    if not _is_sequence(b) or len(b) != 2:
        raise TypeError(f"{path}: must be None or a pair (lower, upper)")
    out = (_float_or_seq(f"{path}[0]", b[0], allow_none=True),
           _float_or_seq(f"{path}[1]", b[1], allow_none=True))
    for i, (side, v) in enumerate(zip(("lower", "upper"), out)):
        if v is not None and any(math.isnan(x) for x in np.atleast_1d(v)):
            raise ValueError(f"{path}[{i}]: the {side} bound contains NaN")
    return out


def _optional_ceiling(path: str, v):
    return None if v is None else check_number(path, v, lo=1.0)


def _control_weights(path: str, R):
    R = _float_or_seq(path, R, allow_none=False)
    r = np.atleast_1d(np.asarray(R, dtype=float))
    if not np.all(np.isfinite(r)) or np.any(r < 0):
        raise ValueError(f"{path}: must be finite and non-negative, got {R}")
    if np.any(r == 0) and np.any(r > 0):
        raise ValueError(f"{path}: a diagonal mixing zero and positive entries is not "
                         "supported (M needs R^-1); use all-positive or 0")
    return R


#: One check per field: ``check(path, value) -> normalised value`` (raises TypeError /
#: ValueError naming ``path``).
FIELD_CHECKS: dict[str, Callable[[str, Any], Any]] = {
    "n_rollouts": _integer(1),
    "update": _choice(UPDATES),
    "temperature": _choice(TEMPERATURES),
    "h": _number(lo=0.0, lo_open=True),
    "annealing": _choice(ANNEALINGS),
    "alpha_floor": _number(lo=0.0, hi=1.0, lo_open=True),
    "gamma": _number(lo=0.0, hi=1.0, lo_open=True),
    "n_elite": _integer(0),
    "include_nominal": _boolean,
    "bounds": _bounds,
    "R": _control_weights,
    "seed": _integer(0),
    "covariance_rate": _number(lo=0.0, hi=1.0, lo_open=True),
    "eigenvalue_floor": _number(lo=0.0, hi=1.0),
    "eigenvalue_ceiling": _optional_ceiling,
    "elite_fraction": _number(lo=0.0, hi=1.0, lo_open=True),
    "adapt_on": _choice(ADAPT_ON),
}

_COV_DEFAULTS = {"covariance_rate": 1.0, "eigenvalue_floor": 0.01, "eigenvalue_ceiling": None,
                 "elite_fraction": 0.5, "adapt_on": "draws"}


def _validate(values: Mapping[str, Any], where: str) -> dict[str, Any]:
    """Every field checked (in field order), then the checks across fields."""
    out = {name: check(f"{where}.{name}", values[name]) for name, check in FIELD_CHECKS.items()}
    if out["include_nominal"] and out["n_rollouts"] < 2:
        raise ValueError(f"{where}.n_rollouts: must be >= 2 with include_nominal "
                         "(the nominal rollout plus at least one noisy rollout)")
    upd = out["update"]
    if upd not in ADAPTIVE_UPDATES:
        changed = [k for k in COVARIANCE_FIELDS if out[k] != _COV_DEFAULTS[k]]
        if changed:
            raise ValueError(f"{where}.{changed[0]}: only applies to the covariance-adapting "
                             f"updates {ADAPTIVE_UPDATES}, got update={upd!r}")
        return out
    if out["annealing"] != "none":
        raise ValueError(f"{where}.annealing: must be 'none' with update={upd!r} (the "
                         f"covariance adaptation replaces the annealing), got "
                         f"{out['annealing']!r}")
    n_noisy = out["n_rollouts"] - (1 if out["include_nominal"] else 0)
    if upd in ("cma-es", "cem") and n_noisy < 2:
        raise ValueError(f"{where}.n_rollouts: update={upd!r} needs at least 2 noisy "
                         f"rollouts per update, got {n_noisy}")
    if upd == "cma-es" and out["n_elite"]:
        raise ValueError(f"{where}.n_elite: must be 0 with update='cma-es' (its evolution "
                         "paths assume the selected steps are draws of the current "
                         "distribution); use pibb-cma or cem for elite reuse")
    return out


# ----------------------------------------------------------------------- config
@dataclass(frozen=True)
class Pi2Config:
    """Validated options of :class:`~dsrl_drake.learning.pi2.Pi2Learner` (JSON/YAML-friendly).

    Parameters
    ----------
    n_rollouts
        Rollouts executed per update, N_r (the nominal one included when
        ``include_nominal``). Reused elites come on top.
    update
        ``"pibb"``: Rey Alg. 1 line 23, ``dtheta = sum_r P_r eps_r`` (raw noise).
        ``"pi2"``: time-averaged PI² of Buchli Table 1 (see ``Pi2Learner.tell``).
        Covariance-adapting (:mod:`dsrl_drake.learning.pi2.covariance`):
        ``"pibb-cma"`` / ``"pi2-cma"`` (the PI^BB / PI² mean step plus the
        reward-weighted covariance of Stulp & Sigaud 2012, episodic / time-averaged),
        ``"cma-es"`` (rank-one + rank-mu CMA-ES with cumulative step-size control,
        Hansen 2016) and ``"cem"`` (cross-entropy with elite fraction and covariance
        smoothing).
    temperature
        Rule for lambda (per time step for ``"pi2"``), with S the rollout costs:
        ``"range"``: ``lambda = (max S - min S) / h`` (Rey Alg. 1 line 19, h = 10).
        ``"median"``: ``lambda = (median S - min S) / h``, the normalisation of the
        authors' published code, so that ``P_r ∝ exp(-h (S_r - min S)/(median S -
        min S))``; if more than half the costs tie at the minimum (median = min)
        it falls back to the range rule. Equal costs give uniform weights.
    h
        Eliteness / temperature divisor (the 10 of Rey Alg. 1 line 19).
    annealing
        Covariance multiplier per update n_iter = 1, 2, ...: ``"rey"``:
        ``alpha = max(1/n_iter, alpha_floor)`` (Rey Alg. 1 line 11);
        ``"decay"``: ``gamma^(n_iter - 1)`` (Buchli Table 1, gamma^(#updates so far);
        it replaces alpha, it never stacks on it); ``"none"``: 1.
    alpha_floor
        The 0.1 of Rey Alg. 1 line 11.
    gamma
        Buchli's decay (0.98 / 0.99 in Buchli Sec. 5; ERRATA: the "lambda = 0.99" of
        Sec. 5.2.2 is this gamma).
    n_elite
        Reuse the best ``n_elite`` rollouts of the previous update (Buchli Sec. 5):
        a reused rollout keeps its theta^r, its eps is recomputed relative to the
        current theta, its immediate/terminal costs and states are reused, and its
        control cost is recomputed with the current theta and eps.
    include_nominal
        Rollout 0 is the current (previous update's) nominal policy with eps = 0
        (Rey Sec. 6); it doubles as the evaluation of the history record.
    bounds
        ``None`` or ``(lower, upper)``, each ``None``, a number or a sequence of P
        numbers; sampled theta^r and the updated theta are clipped to them.
    R
        Control cost matrix: a number (``R * I``) or a sequence of P numbers (the
        diagonal). 0 disables the control cost (M then uses the Euclidean metric;
        M does not depend on the scale of R). Mixed zero/positive diagonals are
        rejected (R^-1 is needed).
    seed
        Root seed (non-negative integer).
    covariance_rate
        c of the adaptive updates ``pibb-cma``, ``pi2-cma`` and ``cem``:
        ``Sigma <- (1 - c) Sigma + c Sigma_hat`` (1: Stulp & Sigaud 2012; ``cma-es``
        has its own rates). See :mod:`dsrl_drake.learning.pi2.covariance`.
    eigenvalue_floor
        Lower bound of the eigenvalues of the adapted covariance relative to the
        initial one: ``Sigma0^-1/2 Sigma Sigma0^-1/2 >= floor I`` (0 disables it).
    eigenvalue_ceiling
        ``None`` or an upper bound (>= 1) of the same relative eigenvalues.
    elite_fraction
        ``cem``: the best ``max(1, floor(f n))`` of the n candidate rollouts are elites.
    adapt_on
        ``"draws"``: the covariance is estimated from the Gaussian draws (before the
        eta-shrinking of stable sampling or clipping to bounds; reused elites enter
        with ``theta^k - theta``); ``"samples"``: from ``theta^k - theta`` of every
        rollout (see ``docs/covariance_adaptation.md``: ``"samples"`` lets Sigma
        collapse under stable sampling).

    The covariance options only apply to (and are only serialised with) the
    updates in :data:`ADAPTIVE_UPDATES`, which need ``annealing="none"``.
    """

    n_rollouts: int = 10
    update: str = "pibb"
    temperature: str = "range"
    h: float = 10.0
    annealing: str = "rey"
    alpha_floor: float = 0.1
    gamma: float = 0.99
    n_elite: int = 0
    include_nominal: bool = False
    bounds: tuple | None = None
    R: float | tuple = 0.0
    seed: int = 0
    covariance_rate: float = 1.0
    eigenvalue_floor: float = 0.01
    eigenvalue_ceiling: float | None = None
    elite_fraction: float = 0.5
    adapt_on: str = "draws"

    def __post_init__(self) -> None:
        values = _validate({f.name: getattr(self, f.name) for f in dataclasses.fields(self)},
                           "Pi2Config")
        for name, v in values.items():
            object.__setattr__(self, name, v)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], where: str = "Pi2Config") -> Pi2Config:
        """Build from a mapping (YAML/JSON); unknown keys are rejected by name.

        ``where`` is the key path of the mapping in error messages (e.g. ``"config.pi2"``
        gives ``config.pi2.h: must be > 0, got -1.0``).
        """
        if not isinstance(d, Mapping):
            raise TypeError(f"{where}: must be a mapping, got {type(d).__name__}")
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(str(k) for k in d if k not in names)
        if unknown:
            raise ValueError(f"{where}: unknown key(s) {unknown}; allowed keys: "
                             f"{sorted(names)}")
        defaults = {f.name: f.default for f in dataclasses.fields(cls)}
        _validate({**defaults, **d}, where)
        return cls(**dict(d))

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-friendly dict (tuples become lists); ``from_dict`` inverts it.

        The covariance options are left out unless the update adapts the covariance
        (so the identity of runs of the fixed-covariance updates is unchanged).
        """
        out = dataclasses.asdict(self)
        if self.update not in ADAPTIVE_UPDATES:
            for k in COVARIANCE_FIELDS:
                del out[k]
        if self.bounds is not None:
            out["bounds"] = [list(v) if isinstance(v, tuple) else v for v in self.bounds]
        if isinstance(self.R, tuple):
            out["R"] = list(self.R)
        return out


def exploration_scale(n_iter: int, annealing: str = "rey", *, alpha_floor: float = 0.1,
                      gamma: float = 0.99) -> float:
    """Covariance multiplier of update ``n_iter`` (counted from 1).

    ``"rey"``: ``max(1/n_iter, alpha_floor)`` (Rey Alg. 1 line 11, ERRATA);
    ``"decay"``: ``gamma^(n_iter - 1)`` (Buchli Table 1: gamma^(#updates so far));
    ``"none"``: 1. The standard deviation is scaled by the square root.
    """
    n_iter = check_int("n_iter", n_iter, minimum=1)
    check_choice("annealing", annealing, ANNEALINGS)
    if annealing == "rey":
        return max(1.0 / n_iter, float(alpha_floor))
    if annealing == "decay":
        return float(gamma) ** (n_iter - 1)
    return 1.0
