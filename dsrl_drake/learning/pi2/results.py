"""What a backend hands the learner (:class:`RolloutResult`) and its validation."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from dsrl_drake.core.checks import as_float_array

__all__ = ["RESERVED", "ResultBatch", "RolloutResult", "n_rows", "parse_result"]

#: Component names the learner adds itself.
RESERVED = ("control", "total")


@dataclass
class RolloutResult:
    """What a backend returns for a batch of rollouts (any object with these fields works).

    Attributes
    ----------
    costs
        ``{name: (N, T) or (N, S, T)}`` per-step immediate cost components.
    terminal
        ``{name: (N,) or (N, S)}`` terminal components, or one array, or None.
    states
        ``(N, T[+1], d)`` or ``(N, S, T[+1], d)`` visited states, or None.
    """

    costs: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    terminal: Any = None
    states: Any = None


@dataclass
class ResultBatch:
    """A parsed result: components ``(N, S, T)`` / ``(N, S)``, states ``(N, S, T, d)``."""

    costs: dict[str, np.ndarray]      # (N, Sc, T)
    terminal: dict[str, np.ndarray]   # (N, St)
    states: np.ndarray | None         # (N, S, T, d)
    n_steps: int

    def take(self, idx) -> ResultBatch:
        """The rollouts ``idx``."""
        return ResultBatch({k: v[idx] for k, v in self.costs.items()},
                           {k: v[idx] for k, v in self.terminal.items()},
                           None if self.states is None else self.states[idx], self.n_steps)

    def concat(self, other: ResultBatch) -> ResultBatch:
        """These rollouts followed by ``other``'s (same structure, :meth:`signature`)."""
        return ResultBatch(
            {k: np.concatenate([v, other.costs[k]]) for k, v in self.costs.items()},
            {k: np.concatenate([v, other.terminal[k]]) for k, v in self.terminal.items()},
            None if self.states is None else np.concatenate([self.states, other.states]),
            self.n_steps)

    def signature(self):
        """Shapes of every component and of the states, rollout axis dropped."""
        return ({k: v.shape[1:] for k, v in self.costs.items()},
                {k: v.shape[1:] for k, v in self.terminal.items()},
                None if self.states is None else self.states.shape[1:])

    def summed(self) -> tuple[np.ndarray, np.ndarray]:
        """Immediate ``(N, T)`` and terminal ``(N,)`` costs, components and situations summed."""
        N = next(iter(list(self.costs.values()) + list(self.terminal.values()))).shape[0]
        q = np.zeros((N, self.n_steps))
        for v in self.costs.values():
            q += v.sum(axis=1)
        term = np.zeros(N)
        for v in self.terminal.values():
            term += v.sum(axis=1)
        return q, term


def _field(result, key):
    if isinstance(result, Mapping):
        return result.get(key)
    return getattr(result, key, None)


def parse_result(result, n_rows: int, name: str = "result") -> ResultBatch:
    """Validate a backend result for ``n_rows`` rollouts (errors name ``name``)."""
    if isinstance(result, Mapping):
        unknown = set(result) - {"costs", "terminal", "states"}
        if unknown:
            raise ValueError(f"{name} has unknown keys {sorted(unknown)}; expected 'costs', "
                             "'terminal', 'states'")
    elif not any(hasattr(result, k) for k in ("costs", "terminal", "states")):
        raise TypeError(f"{name} must be a mapping or an object with costs/terminal/states, "
                        f"got {type(result).__name__}")
    costs_in = _field(result, "costs") or {}
    if not isinstance(costs_in, Mapping):
        raise TypeError(f"{name}.costs must be a dict of per-step cost components")
    costs: dict[str, np.ndarray] = {}
    T = None
    for k, v in costs_in.items():
        k = str(k)
        if k in RESERVED:
            raise ValueError(f"{name}.costs uses the reserved component name {k!r}")
        a = as_float_array(f"{name}.costs[{k!r}]", v, ndim=(2, 3), finite=False)
        if a.shape[0] != n_rows:
            raise ValueError(f"{name}.costs[{k!r}] has {a.shape[0]} rollouts, expected {n_rows}")
        if a.ndim == 2:
            a = a[:, None, :]
        if T is None:
            T = a.shape[-1]
        elif a.shape[-1] != T:
            raise ValueError(f"{name}.costs components disagree on n_steps ({a.shape[-1]} vs {T})")
        costs[k] = a
    term_in = _field(result, "terminal")
    terminal: dict[str, np.ndarray] = {}
    if term_in is not None:
        items = term_in.items() if isinstance(term_in, Mapping) else [("terminal", term_in)]
        for k, v in items:
            k = str(k)
            if k in RESERVED or k in costs:
                raise ValueError(f"{name}.terminal component {k!r} clashes with a reserved or "
                                 "per-step component name")
            a = as_float_array(f"{name}.terminal[{k!r}]", v, ndim=(1, 2), finite=False)
            if a.shape[0] != n_rows:
                raise ValueError(f"{name}.terminal[{k!r}] has {a.shape[0]} rollouts, "
                                 f"expected {n_rows}")
            terminal[k] = a[:, None] if a.ndim == 1 else a
    states = _field(result, "states")
    if states is not None:
        st = as_float_array(f"{name}.states", states, ndim=(3, 4), finite=False)
        if st.ndim == 3:
            st = st[:, None]
        if st.shape[0] != n_rows:
            raise ValueError(f"{name}.states has {st.shape[0]} rollouts, expected {n_rows}")
        if T is None:
            T = st.shape[2]
        elif st.shape[2] == T + 1:
            st = st[:, :, :T]
        elif st.shape[2] != T:
            raise ValueError(f"{name}.states has {st.shape[2]} time steps; the per-step costs "
                             f"have {T} (states must have n_steps or n_steps + 1)")
        S = st.shape[1]
        for k, a in list(costs.items()) + list(terminal.items()):
            if a.shape[1] not in (1, S):
                raise ValueError(f"{name} component {k!r} has {a.shape[1]} situations, the "
                                 f"states have {S}")
        states = st
    if not costs and not terminal:
        raise ValueError(f"{name} holds no cost components")
    return ResultBatch(costs, terminal, states, 0 if T is None else T)


def n_rows(result) -> int:
    """Number of rollouts in a result (from its first non-empty field)."""
    for key in ("costs", "terminal", "states"):
        v = _field(result, key)
        if v is None:
            continue
        if isinstance(v, Mapping):
            if not v:
                continue
            v = next(iter(v.values()))
        return int(np.shape(v)[0]) if np.ndim(v) else 1
    raise ValueError("result holds no cost components")
