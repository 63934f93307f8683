"""Input validation helpers shared by the whole package.

Every public function validates its inputs at the boundary with these helpers,
so a bad input raises a ``ValueError`` (or ``TypeError``) that names the
offending argument instead of a traceback from deep inside numpy or Drake.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def as_float_array(
    name: str,
    value,
    *,
    ndim: int | Sequence[int] | None = None,
    shape: Sequence[int | None] | None = None,
    min_ndim: int | None = None,
    finite: bool = True,
) -> np.ndarray:
    """Convert ``value`` to a float64 array and check its shape and values.

    Parameters
    ----------
    name
        Name used in error messages.
    value
        Array-like input.
    ndim
        Required number of dimensions (or a collection of allowed ones).
    shape
        Required trailing shape; ``None`` entries match any size.
    min_ndim
        Minimum number of dimensions.
    finite
        Reject NaN and infinite entries.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a numeric array, got {type(value).__name__}") from exc
    if ndim is not None:
        allowed = (ndim,) if isinstance(ndim, int) else tuple(ndim)
        if arr.ndim not in allowed:
            raise ValueError(f"{name} must have {' or '.join(map(str, allowed))} dimensions, "
                             f"got shape {arr.shape}")
    if min_ndim is not None and arr.ndim < min_ndim:
        raise ValueError(f"{name} must have at least {min_ndim} dimensions, got shape {arr.shape}")
    if shape is not None:
        shape = tuple(shape)
        if arr.ndim < len(shape) or any(
            s is not None and a != s for a, s in zip(arr.shape[arr.ndim - len(shape):], shape)
        ):
            want = "(..., " + ", ".join("*" if s is None else str(s) for s in shape) + ")"
            raise ValueError(f"{name} must have trailing shape {want}, got shape {arr.shape}")
    if finite and arr.size and not np.all(np.isfinite(arr)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise ValueError(f"{name} contains non-finite values (first at index {bad})")
    return arr


def check_positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    """Return ``value`` as float after checking it is (strictly) positive and finite."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a number, got {value!r}") from exc
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ValueError(f"{name} must be {'non-negative' if allow_zero else 'positive'}, got {v}")
    return v


def check_int(name: str, value, *, minimum: int | None = None) -> int:
    """Return ``value`` as int after checking it is an integer >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an integer, got {value!r}")
    v = int(value)
    if minimum is not None and v < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {v}")
    return v


def as_generator(seed) -> np.random.Generator:
    """Turn a seed, ``SeedSequence`` or ``Generator`` into a ``Generator``."""
    if isinstance(seed, np.random.Generator):
        return seed
    if seed is None:
        raise ValueError("a seed is required (int, SeedSequence or numpy Generator); "
                         "dsrl_drake never draws unseeded randomness")
    return np.random.default_rng(seed)
