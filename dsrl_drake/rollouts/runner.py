"""The one per-rollout loop and failure policy of every simulator backend.

A simulator backend (a Drake diagram built once, reset per rollout) only says
how to simulate one rollout in one situation; :func:`run_each` does the rest the
same way for every scenario:

- the output arrays are allocated NaN-filled, ``(N, S, ...)``;
- a rollout whose theta is not finite is *failed* without being simulated;
- a rollout whose simulation raises one of ``catch`` (by default ``ValueError``
  and ``RuntimeError``: Drake's solver failures and our own checks) is failed; its
  remaining situations are skipped;
- a rollout whose outputs contain a non-finite value is failed;
- a failed rollout is NaN in every output (:func:`mark_failed`), and the reason
  is recorded (``RunOutcome.reasons``); it is never dropped and never crashes the
  batch, so the learner sees it (worst cost) and the history counts it.

Anything else (``KeyboardInterrupt``, ``MemoryError``, a programming error such as
``TypeError``) propagates: it is not a property of the rollout.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["RunOutcome", "mark_failed", "run_each", "situation_indices"]


@dataclass
class RunOutcome:
    """What :func:`run_each` returns.

    Attributes
    ----------
    arrays : dict of name -> array ``(N, S, *shape)``
        The outputs, NaN where a rollout failed.
    failed : bool array (N,)
    reasons : dict of int -> str
        Rollout index -> why it failed (``"non-finite theta"``, the exception's
        type and message, or ``"non-finite output 'x'"``).
    """

    arrays: dict[str, np.ndarray]
    failed: np.ndarray
    reasons: dict[int, str] = field(default_factory=dict)


def run_each(thetas: np.ndarray, n_situations: int,
             simulate: Callable[[int, int, np.ndarray], Mapping[str, Any]],
             shapes: Mapping[str, Sequence[int]], *,
             catch: tuple[type[BaseException], ...] = (ValueError, RuntimeError)) -> RunOutcome:
    """Simulate every rollout in every situation with one failure policy.

    Parameters
    ----------
    thetas : array (N, P)
        Validated parameter vectors (NaN allowed: such a rollout fails unsimulated).
    n_situations : int
        ``S``; situation ``s`` of rollout ``r`` is simulated by ``simulate(r, s, theta_r)``.
    simulate : callable(r, s, theta) -> mapping
        One rollout in one situation; returns at least the keys of ``shapes``
        (arrays of those shapes; extra keys are ignored).
    shapes : mapping name -> shape
        Per-rollout, per-situation shape of each output.
    catch : tuple of exception types
        What counts as a failed rollout.

    Returns
    -------
    RunOutcome
    """
    thetas = np.asarray(thetas, dtype=float)
    N, S = thetas.shape[0], int(n_situations)
    arrays = {k: np.full((N, S, *tuple(shape)), np.nan) for k, shape in shapes.items()}
    failed = np.zeros(N, dtype=bool)
    reasons: dict[int, str] = {}
    for r in range(N):
        if not np.all(np.isfinite(thetas[r])):
            failed[r] = True
            reasons[r] = "non-finite theta"
            continue
        for s in range(S):
            try:
                out = simulate(r, s, thetas[r])
            except catch as exc:
                failed[r] = True
                reasons[r] = f"situation {s}: {type(exc).__name__}: {exc}"
                break
            for k, a in arrays.items():
                a[r, s] = out[k]
    for k, a in arrays.items():
        bad = ~np.all(np.isfinite(a.reshape(N, -1)), axis=1) & ~failed
        for r in np.flatnonzero(bad):
            reasons[int(r)] = f"non-finite output {k!r}"
        failed |= bad
    for a in arrays.values():
        a[failed] = np.nan
    return RunOutcome(arrays, failed, reasons)


def mark_failed(tb: Any) -> Any:
    """Fail the rollouts of a ``TrajectoryBatch`` with non-finite values; NaN-fill all failed.

    For vectorized backends (which simulate every rollout at once): the same
    policy as :func:`run_each` applied after the fact (``x``, ``velocities``,
    ``stiffness`` and the float extras). Returns ``tb`` (modified in place).
    """
    arrays = [a for a in (tb.x, tb.velocities, tb.stiffness) if a is not None]
    arrays += [v for v in tb.extras.values() if isinstance(v, np.ndarray)
               and v.dtype.kind == "f"]
    n = tb.x.shape[0]
    failed = np.zeros(n, bool) if tb.failed is None else np.asarray(tb.failed, bool).copy()
    for a in arrays:
        failed |= ~np.all(np.isfinite(a.reshape(n, -1)), axis=1)
    tb.failed = failed
    for a in arrays + ([tb.policy_states] if tb.policy_states is not None else []):
        a[failed] = np.nan
    return tb


def situation_indices(situations: Any, n_rollouts: int, n_situations: int, *,
                      what: str = "situation") -> np.ndarray:
    """The situations each rollout runs in, ``(N, S)`` indices (the backends' ``situations=``).

    Parameters
    ----------
    situations : None or int array (N,) or (N, S)
        None: every rollout in every situation (``S = n_situations``, in order);
        (N,): rollout ``r`` runs in situation ``situations[r]`` only (``S = 1``);
        (N, S): rollout ``r`` runs in situations ``situations[r]`` (e.g. the common
        beds of an update, :class:`~dsrl_drake.rollouts.schedule.SituationSchedule`).
    n_rollouts, n_situations : int
    what : str
        What a situation is, for the errors (e.g. ``"bed"``: "... out of range (2 beds)").

    Returns
    -------
    int array (N, S)
    """
    if situations is None:
        return np.broadcast_to(np.arange(n_situations), (n_rollouts, n_situations)).copy()
    idx = np.asarray(situations)
    if idx.ndim not in (1, 2) or idx.shape[0] != n_rollouts or idx.dtype.kind not in "iu" \
            or idx.size == 0:
        raise ValueError(f"situations must be {n_rollouts} integer {what} indices (or "
                         f"({n_rollouts}, S) of them), got {situations!r}")
    if np.any(idx < 0) or np.any(idx >= n_situations):
        raise ValueError(f"{what} indices {idx.tolist()} out of range ({n_situations} "
                         f"{what}s)")
    return (idx[:, None] if idx.ndim == 1 else idx).astype(int)
