"""The ask/tell PI² / PI^BB learner (Rey Alg. 1; Buchli Table 1) and its checkpoints.

The learner is backend-agnostic::

    learner = Pi2Learner(theta0, sampler, Pi2Config(...), control_matrix=policy.control_matrix)
    for _ in range(n_updates):
        thetas, eps = learner.ask()            # (N_r, P) each
        result = backend.run(thetas, ...)      # per-step costs, terminal costs, states
        record = learner.tell(result)          # one history record per update

Seeding: one root seed. The noise of rollout r in update u comes from
``SeedSequence(seed, spawn_key=(u, r, 0))`` and backends that need randomness get
``SeedSequence(seed, spawn_key=(u, r, 1))`` from :meth:`Pi2Learner.rollout_seeds`.
Nothing depends on a generator's running state, so a learner restored with
:meth:`Pi2Learner.from_state` draws bit-identical noise.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from dsrl_drake.core.checks import as_float_array, check_int
from dsrl_drake.learning.pi2.batched import GmrBatchProjection, learner_chunks, step_weights
from dsrl_drake.learning.pi2.config import (
    ADAPTIVE_UPDATES,
    TIME_AVERAGED_UPDATES,
    Pi2Config,
    exploration_scale,
)
from dsrl_drake.learning.pi2.control import GmrControlModel, policy_basis_activation
from dsrl_drake.learning.pi2.covariance import (
    CmaParameters,
    CovarianceState,
    cem_weights,
    clamp_relative_eigenvalues,
    cma_step,
    eigen_factor,
    rank_order,
    time_averaged_weights,
    weighted_second_moment,
)
from dsrl_drake.learning.pi2.projection import metric_inverse, r_vector
from dsrl_drake.learning.pi2.results import RESERVED, ResultBatch, n_rows, parse_result
from dsrl_drake.learning.pi2.seeding import spawn_generators
from dsrl_drake.learning.pi2.update import (
    control_steps,
    cost_weights,
    median_finite,
    time_averaged_update,
    weights_entropy,
)

__all__ = ["STATE_FORMAT", "Pi2Learner"]

#: Format tag of :meth:`Pi2Learner.state`.
STATE_FORMAT = "dsrl_drake.Pi2Learner/1"


@dataclass
class _Tell:
    """A validated result of the pending ask, with the reused elites appended."""

    names: tuple[str, ...]
    batch: ResultBatch
    thetas: np.ndarray
    eps: np.ndarray
    n_reuse: int
    n_new: int


def _to_py(v):
    if isinstance(v, (np.floating, float)):
        return float(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


class Pi2Learner:
    """Ask/tell PI² / PI^BB learner (Rey Alg. 1; Buchli Table 1).

    Parameters
    ----------
    theta0
        ``(P,)`` initial parameters (policy parameterization; 0 for ``delta``).
    sampler
        A :class:`dsrl_drake.learning.exploration.NoiseSampler`.
    config
        :class:`Pi2Config` or a mapping for :meth:`Pi2Config.from_dict`.
    control_matrix
        ``x (..., d) -> G (..., n_out, P)``, batched (e.g. ``policy.control_matrix``
        or :meth:`from_policy`). Required when R != 0 or ``update == "pi2"``.
    basis_activation
        ``x (..., d) -> (..., P)`` activation of each parameter's basis function
        (:func:`policy_basis_activation`); required for ``update == "pi2"``.

    Raises
    ------
    ValueError
        For a sampler with ``requires_convex_update`` (stable exploration)
        combined with the time-averaged update or with bounds: both break the
        convex-combination argument of Rey Eq. (28).
    """

    def __init__(self, theta0, sampler, config: Pi2Config | Mapping | None = None,
                 control_matrix: Callable | None = None,
                 basis_activation: Callable | None = None) -> None:
        if config is None:
            config = Pi2Config()
        elif isinstance(config, Mapping):
            config = Pi2Config.from_dict(config)
        elif not isinstance(config, Pi2Config):
            raise TypeError(f"config must be a Pi2Config or a mapping, got "
                            f"{type(config).__name__}")
        self.config = config
        theta0 = as_float_array("theta0", theta0, ndim=1)
        P = theta0.size
        if P == 0:
            raise ValueError("theta0 must not be empty")
        if not callable(getattr(sampler, "sample", None)):
            raise TypeError(f"sampler must have a sample(rng, theta, n, scale) method, got "
                            f"{type(sampler).__name__}")
        n_s = getattr(sampler, "n_params", None)
        if n_s is not None and int(n_s) != P:
            raise ValueError(f"sampler has n_params = {n_s}, theta0 has {P} parameters")
        if getattr(sampler, "requires_convex_update", False):
            if config.update in TIME_AVERAGED_UPDATES:
                raise ValueError(
                    f"{type(sampler).__name__} (stable exploration) needs the PI^BB update: the "
                    "time-averaged PI² update is not a convex combination of the sampled "
                    "parameters and breaks Rey Eq. (28); use update='pibb'")
            if config.bounds is not None:
                raise ValueError(
                    f"{type(sampler).__name__} (stable exploration) cannot be combined with "
                    "bounds: clipping breaks the convex-combination argument of Rey Eq. (28)")
        self.sampler = sampler
        self._r = r_vector(config.R, P)
        self._rinv = metric_inverse(self._r)
        self._has_control_cost = bool(np.any(self._r > 0))
        if self._has_control_cost and control_matrix is None:
            raise ValueError("control_matrix is required when R != 0 (the learner computes the "
                             "control cost from G(x_t), Rey Alg. 1 lines 15-17)")
        if config.update in TIME_AVERAGED_UPDATES:
            if control_matrix is None:
                raise ValueError(f"update={config.update!r} needs control_matrix (for M_{{t,r}})")
            if basis_activation is None:
                raise ValueError(f"update={config.update!r} needs basis_activation (the "
                                 "per-parameter "
                                 "weights w_{j,t_i} of Buchli Table 1); see "
                                 "policy_basis_activation")
        self.control_matrix = control_matrix
        self.basis_activation = basis_activation
        lo, hi = np.full(P, -np.inf), np.full(P, np.inf)
        if config.bounds is not None:
            for arr, v, side in ((lo, config.bounds[0], "lower"), (hi, config.bounds[1], "upper")):
                if v is None:
                    continue
                v = np.asarray(v, dtype=float)
                if v.ndim == 1 and v.shape != (P,):
                    raise ValueError(f"Pi2Config.bounds {side} has {v.size} entries, theta has {P}")
                arr[:] = v
            if np.any(lo > hi):
                raise ValueError("Pi2Config.bounds: lower > upper for parameters "
                                 f"{np.flatnonzero(lo > hi).tolist()}")
            if np.any(theta0 < lo) or np.any(theta0 > hi):
                raise ValueError("theta0 lies outside Pi2Config.bounds at parameters "
                                 f"{np.flatnonzero((theta0 < lo) | (theta0 > hi)).tolist()}")
        self._lo, self._hi = lo, hi
        self._theta0 = theta0.copy()
        self._theta = theta0.copy()
        self._update = 0
        self._history: list[dict[str, Any]] = []
        self._pending: tuple[np.ndarray, np.ndarray] | None = None
        self._elite_thetas = np.zeros((0, P))
        self._elite_batch: ResultBatch | None = None
        self._components: tuple[str, ...] | None = None
        self._adaptive = config.update in ADAPTIVE_UPDATES
        if self._adaptive:
            self._init_covariance(sampler)

    def _init_covariance(self, sampler) -> None:
        """The adapted distribution's free coordinates and initial covariance."""
        P = self.n_params
        var = getattr(sampler, "variances", None)
        if var is None:
            raise ValueError(f"update={self.config.update!r} needs a sampler with per-parameter "
                             f"'variances' (the initial covariance), got "
                             f"{type(sampler).__name__}")
        var = np.asarray(var, dtype=float)
        if var.shape != (P,):
            raise ValueError(f"sampler.variances has shape {var.shape}, expected ({P},)")
        tied = getattr(sampler, "tied", None)
        tied = np.zeros(P, bool) if tied is None else np.asarray(tied, dtype=bool)
        free = np.flatnonzero((var > 0) & ~tied)
        if free.size == 0:
            raise ValueError("no free coordinate to explore (every variance is 0 or tied)")
        self._free = free
        self._var0 = var[free].copy()
        self._cov = CovarianceState.initial(self._var0)
        self._next_cov: CovarianceState | None = None
        self._pending_draws: np.ndarray | None = None
        self._shaper = getattr(sampler, "shape", None)
        if not callable(self._shaper):
            self._shaper = None
        n_noisy = self.config.n_rollouts - (1 if self.config.include_nominal else 0)
        self._cma = (CmaParameters.standard(free.size, n_noisy)
                     if self.config.update == "cma-es" else None)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_policy(cls, policy, sampler, config: Pi2Config | Mapping | None = None
                    ) -> Pi2Learner:
        """Learner for a ``GmrPolicy``: theta0 = ``policy.theta``, G from
        ``policy.control_matrix`` and activations from ``policy.responsibilities``
        (states may carry extra integrated dimensions beyond ``n_in``)."""
        return cls(policy.theta, sampler, config, control_matrix=GmrControlModel(policy),
                   basis_activation=policy_basis_activation(policy))

    # --------------------------------------------------------------------- properties
    @property
    def theta(self) -> np.ndarray:
        """Current parameters ``(P,)`` (a copy)."""
        return self._theta.copy()

    @property
    def theta0(self) -> np.ndarray:
        return self._theta0.copy()

    @property
    def n_params(self) -> int:
        return self._theta.size

    @property
    def update_index(self) -> int:
        """Number of updates performed so far (the next ask() is update ``update_index``)."""
        return self._update

    @property
    def history(self) -> list[dict[str, Any]]:
        """One flat record per update (see :meth:`tell`)."""
        return [dict(r) for r in self._history]

    @property
    def components(self) -> tuple[str, ...] | None:
        """Cost component names seen so far (immediate, terminal, ``control``, ``total``)."""
        return self._components

    @property
    def free_indices(self) -> np.ndarray | None:
        """Indices of the coordinates the adapted covariance lives on (None: not adaptive)."""
        return self._free.copy() if self._adaptive else None

    @property
    def covariance(self) -> np.ndarray | None:
        """``(P, P)`` the current exploration covariance ``sigma^2 C`` of an adaptive
        update, zero outside the free coordinates (None: not adaptive)."""
        if not self._adaptive:
            return None
        out = np.zeros((self.n_params, self.n_params))
        out[np.ix_(self._free, self._free)] = self._cov.covariance
        return out

    @property
    def covariance_state(self) -> CovarianceState | None:
        """The adapted distribution (a copy; None: not adaptive)."""
        if not self._adaptive:
            return None
        c = self._cov
        return CovarianceState(c.C.copy(), float(c.sigma), c.p_c.copy(), c.p_s.copy())

    @property
    def n_elite_available(self) -> int:
        return self._elite_thetas.shape[0]

    def exploration_scale(self, update_index: int | None = None) -> float:
        """alpha (covariance multiplier) of update ``update_index`` (default: the next)."""
        u = self._update if update_index is None else check_int("update_index", update_index,
                                                                minimum=0)
        c = self.config
        return exploration_scale(u + 1, c.annealing, alpha_floor=c.alpha_floor, gamma=c.gamma)

    # ---------------------------------------------------------------------- ask/tell
    def _clip(self, theta: np.ndarray) -> np.ndarray:
        return np.clip(theta, self._lo, self._hi)

    def rollout_seeds(self) -> list[np.random.SeedSequence]:
        """Per-rollout seeds of the current update for stochastic backends
        (``SeedSequence(seed, spawn_key=(u, r, 1))``), independent of the noise streams."""
        u = self._update
        return [np.random.SeedSequence(self.config.seed, spawn_key=(u, r, 1))
                for r in range(self.config.n_rollouts)]

    def ask(self) -> tuple[np.ndarray, np.ndarray]:
        """Parameter vectors to roll out in the current update.

        Returns
        -------
        thetas : numpy.ndarray
            ``(N_r, P)`` ``theta^r = clip(theta + eps^r)`` (Rey Alg. 1 line 13).
            With ``include_nominal``, row 0 is theta itself.
        eps : numpy.ndarray
            ``(N_r, P)`` the effective noise ``theta^r - theta`` (equal to the sampled
            noise unless clipped), ``eps ~ N(0, alpha Sigma_eps)``.

        Repeated calls before :meth:`tell` return the same batch. Reused elites are
        not part of it (they are not rolled out again).
        """
        if self._pending is None:
            self._pending = self._draw(self._noise_generators())
        thetas, eps = self._pending
        return thetas.copy(), eps.copy()

    def _noise_keys(self) -> list[tuple[int, int, int]]:
        """The spawn keys ``(u, r, 0)`` of the noise of the current update's rollouts."""
        first = 1 if self.config.include_nominal else 0
        return [(self._update, r, 0) for r in range(first, self.config.n_rollouts)]

    def _noise_generators(self) -> list[np.random.Generator]:
        return spawn_generators(self.config.seed, self._noise_keys())

    def _draw(self, generators: Sequence[np.random.Generator]) -> tuple[np.ndarray, np.ndarray]:
        """The batch of :meth:`ask` from the noise generators of its rollouts."""
        c = self.config
        alpha = self.exploration_scale()
        P = self.n_params
        thetas = np.empty((c.n_rollouts, P))
        first = 0
        if c.include_nominal:
            thetas[0] = self._theta
            first = 1
        if self._adaptive:
            return self._draw_adapted(generators, thetas, first)
        each = getattr(self.sampler, "sample_each", None)
        if each is not None and len(generators) == c.n_rollouts - first:
            # the same draws as the loop below, bit for bit (DiagonalNoise.sample_each)
            e = np.asarray(each(generators, self._theta.copy(), alpha), float)
            thetas[first:] = self._clip(self._theta + e)
        else:
            for r, rng in zip(range(first, c.n_rollouts), generators, strict=True):
                e = np.asarray(self.sampler.sample(rng, self._theta.copy(), 1, alpha), float)
                if e.shape != (1, P):
                    raise ValueError(f"sampler returned shape {e.shape}, expected (1, {P})")
                thetas[r] = self._clip(self._theta + e[0])
        eps = thetas - self._theta
        if c.include_nominal:
            eps[0] = 0.0
        return thetas, eps

    def _draw_adapted(self, generators, thetas: np.ndarray, first: int
                      ) -> tuple[np.ndarray, np.ndarray]:
        """``d = sigma B sqrt(ev) z`` on the free coordinates, z from each rollout's
        stream (``standard_normal(n_free)``), shaped by the sampler if it shapes."""
        cov = self._cov
        nf = self._free.size
        B, ev = eigen_factor(cov.C)
        if len(generators) != thetas.shape[0] - first:
            raise ValueError("one noise generator per noisy rollout expected")
        z = np.empty((len(generators), nf))
        for i, rng in enumerate(generators):
            z[i] = rng.standard_normal(nf)
        draws = np.zeros((thetas.shape[0], self.n_params))
        draws[first:, self._free] = cov.sigma * (z @ (B * np.sqrt(ev)).T)
        e = draws[first:]
        if self._shaper is not None and e.shape[0]:
            e = np.asarray(self._shaper(self._theta.copy(), e), dtype=float)
        thetas[first:] = self._clip(self._theta + e)
        eps = thetas - self._theta
        if first:
            eps[0] = 0.0
        self._pending_draws = draws
        return thetas, eps

    @staticmethod
    def ask_many(learners: Sequence[Pi2Learner]) -> list[tuple[np.ndarray, np.ndarray]]:
        """:meth:`ask` of every learner; the noise generators of all are seeded at once.

        Bit-identical to ``[lr.ask() for lr in learners]`` (the seeds are the same
        ``SeedSequence`` words, :func:`~dsrl_drake.learning.pi2.seeding.spawn_generators`).
        """
        todo = [lr for lr in learners if lr._pending is None]
        keys = [lr._noise_keys() for lr in todo]
        ents = [lr.config.seed for lr, k in zip(todo, keys) for _ in k]
        gens = spawn_generators(np.array(ents, dtype=object), [x for k in keys for x in k]) \
            if ents else []
        at = 0
        for lr, k in zip(todo, keys):
            lr._pending = lr._draw(gens[at:at + len(k)])
            at += len(k)
        return [lr.ask() for lr in learners]

    # -- cost bookkeeping ---------------------------------------------------------
    def _control_steps(self, states: np.ndarray | None, eps: np.ndarray, n_steps: int,
                       n_rows: int) -> np.ndarray:
        """``Upsilon (N, S, T)`` for all rollouts (Rey Alg. 1 line 16)."""
        if not self._has_control_cost:
            S = 1 if states is None else states.shape[1]
            return np.zeros((n_rows, S, n_steps))
        if states is None:
            raise ValueError("result.states is required when R != 0 (control cost from G(x_t))")
        return control_steps(self.control_matrix, states, eps, self._theta, self._r,
                             self._rinv)

    def _components_of(self, batch: ResultBatch, control: np.ndarray
                       ) -> dict[str, np.ndarray]:
        comp = {k: v.sum(axis=(1, 2)) for k, v in batch.costs.items()}
        comp.update({k: v.sum(axis=1) for k, v in batch.terminal.items()})
        comp["control"] = 0.5 * control.sum(axis=(1, 2))
        comp["total"] = sum(v for k, v in comp.items())
        return comp

    def noiseless_costs(self, result, theta=None) -> dict[str, np.ndarray]:
        """Cost components ``{name: (n,)}`` of noiseless rollouts of ``theta``.

        With eps = 0 the control cost is ``1/2 sum_t theta^T R theta`` (Rey Alg. 1
        line 16) summed over the situations and steps of the result, so states are
        not needed. ``theta`` defaults to the current one.
        """
        th = self._theta if theta is None else as_float_array("theta", theta, ndim=1,
                                                              shape=(self.n_params,))
        return self._noiseless_components(result, float(th @ (self._r * th)))

    def _noiseless_components(self, result, quad: float) -> dict[str, np.ndarray]:
        batch = parse_result(result, n_rows(result), "noiseless")
        S = max([v.shape[1] for v in batch.costs.values()]
                + [v.shape[1] for v in batch.terminal.values()]
                + ([batch.states.shape[1]] if batch.states is not None else []))
        n = next(iter(list(batch.costs.values()) + list(batch.terminal.values()))).shape[0]
        return self._components_of(batch, np.full((n, S, batch.n_steps), quad))

    def tell(self, result, noiseless=None) -> dict[str, Any]:
        """Update theta from the costs of the rollouts of the last :meth:`ask`.

        Steps (Rey Alg. 1 lines 15-24):

        1. Append the reused elites (``n_elite``), eps recomputed as theta^r - theta.
        2. Control cost ``1/2 sum_t Upsilon_{t,r}``, ``Upsilon = (theta + M_{t,r} eps_r)^T
           R (theta + M_{t,r} eps_r)``, ``M = R^-1 G^T (G R^-1 G^T)^-1 G`` with G at the
           visited states (pseudo-inverse where singular).
        3. ``S_r = terminal + sum_t q_t + control``; weights ``P = softmax(-S/lambda)``
           (:func:`cost_weights`; non-finite S counted in ``n_failed`` and treated
           as the worst finite cost; if every S is non-finite the update is skipped).
        4. ``"pibb"``: ``dtheta = sum_r P_r eps_r``.
           ``"pi2"`` (Buchli Table 1): per step i the cost-to-go
           ``S_{i,r} = terminal + sum_{j>=i} q_j + sum_{j>i} Upsilon_j / 2`` (the step's
           own control cost excluded, Table 1), its own ``lambda_i`` and ``P_{i,r}``,
           time-averaged with the ``(N - i)`` weights and the basis activations
           (:func:`~dsrl_drake.learning.pi2.update.time_averaged_update`).
           ``"pibb-cma"`` / ``"pi2-cma"`` / ``"cma-es"`` / ``"cem"``: the mean step and the
           adapted covariance of :mod:`~dsrl_drake.learning.pi2.covariance` (the next
           ask draws from it; the record gains ``sigma`` and ``cov_trace``).
        5. ``theta <- clip(theta + dtheta)``; keep the best ``n_elite`` finite
           rollouts (new and reused) for the next update.

        Parameters
        ----------
        result
            :class:`RolloutResult` (or mapping / object) for the ``N_r`` rows of ask().
        noiseless
            Optional result of a noiseless rollout of the current theta (before this
            update); fills the record's ``<component>/noiseless`` fields. With
            ``include_nominal`` the nominal rollout fills them instead.

        Returns
        -------
        dict
            The history record (flat, JSON/CSV-friendly): ``update`` (0-based),
            ``alpha``, ``lambda`` (lambda of the whole-trajectory costs; step 0
            for ``"pi2"``), ``weights_entropy``, ``n_failed``, ``skipped``,
            ``n_rollouts`` (rows used, elites included), ``n_elite_reused``,
            ``theta_quad`` (``theta^T R theta`` of the theta this update started
            from), ``delta_theta_norm``, and for every component (immediate,
            terminal, ``control``, ``total``): ``<c>/noiseless`` (the rollout of
            the theta the update started from -- the nominal, or ``noiseless``, or
            :meth:`attach_noiseless`; NaN otherwise), ``<c>/mean`` and
            ``<c>/median`` over the N_r rollouts executed in this update (finite
            values only).
        """
        t = self._begin_tell(result)
        ups = self._control_steps(t.batch.states, t.eps, t.batch.n_steps, t.thetas.shape[0])
        comp = self._components_of(t.batch, ups)
        delta = self._delta(t.batch, ups, t.eps, comp["total"])
        return self._finish_tell(t, comp, delta, noiseless)

    @staticmethod
    def tell_many(learners: Sequence[Pi2Learner], results: Sequence[Any],
                  noiseless: Sequence[Any] | None = None,
                  responsibilities: Sequence[np.ndarray | None] | None = None
                  ) -> list[dict[str, Any]]:
        """:meth:`tell` of every learner, the heavy parts of all as one computation.

        Learners of one GMR policy with the same options (a protocol's runs) have
        their control costs and, for ``update="pi2"``, their time-averaged updates
        computed for all learners x rollouts x steps at once
        (:class:`~dsrl_drake.learning.pi2.batched.GmrBatchProjection`); equal to
        their own :meth:`tell` to round-off (the summation order differs), and a
        learner's result does not depend on the others in the batch. Any other
        learner is told on its own.

        Parameters
        ----------
        learners
            Learners with a pending :meth:`ask`.
        results, noiseless
            One result (and optional noiseless result) per learner, as for :meth:`tell`.
        responsibilities
            Optional ``(N_r, S, T, K)`` responsibilities of the policy at each
            learner's result states (the rollout had them), else recomputed.

        Returns
        -------
        list of dict
            The history records, in the order of ``learners``.
        """
        n = len(learners)
        noiseless = [None] * n if noiseless is None else list(noiseless)
        resp = [None] * n if responsibilities is None else list(responsibilities)
        if len(results) != n or len(noiseless) != n or len(resp) != n:
            raise ValueError("tell_many needs one result (and noiseless, responsibilities) "
                             "per learner")
        tells = [lr._begin_tell(r) for lr, r in zip(learners, results)]
        out: list[dict[str, Any] | None] = [None] * n
        for group in _batch_groups(learners, tells):
            lrs = [learners[i] for i in group]
            ts = [tells[i] for i in group]
            if len(group) == 1:
                lr, t = lrs[0], ts[0]
                ups = lr._control_steps(t.batch.states, t.eps, t.batch.n_steps,
                                        t.thetas.shape[0])
                comp = lr._components_of(t.batch, ups)
                deltas = [lr._delta(t.batch, ups, t.eps, comp["total"])]
                comps = [comp]
            else:
                comps, deltas = _tell_group(lrs, ts, [resp[i] for i in group])
            for i, lr, t, comp, delta in zip(group, lrs, ts, comps, deltas):
                out[i] = lr._finish_tell(t, comp, delta, noiseless[i])
        return out

    def _begin_tell(self, result) -> _Tell:
        """Validate a result of the pending ask and append the reused elites."""
        if self._pending is None:
            raise RuntimeError("tell() called without a pending ask()")
        thetas_new = self._pending[0]
        batch = parse_result(result, thetas_new.shape[0])
        names = tuple(batch.costs) + tuple(batch.terminal) + RESERVED
        if self._components is not None and names != self._components:
            raise ValueError(f"result components {names[:-2]} differ from earlier updates' "
                             f"{self._components[:-2]}")
        batch_all, thetas_all, n_reuse = self._with_elites(batch, thetas_new)
        eps_all = thetas_all - self._theta
        if self.config.include_nominal:
            eps_all[0] = 0.0
        return _Tell(names, batch_all, thetas_all, eps_all, n_reuse, thetas_new.shape[0])

    def _finish_tell(self, t: _Tell, comp: dict[str, np.ndarray], delta, noiseless
                     ) -> dict[str, Any]:
        """Step 5 and the record: theta, history, elites, the next update."""
        dtheta, lam, w, n_failed = delta
        theta_before = self._theta
        self._theta = self._clip(theta_before + dtheta)
        record = self._record(comp, t.names, t.n_new, theta_before, lam, w, n_failed,
                              t.n_reuse, noiseless)
        if self._adaptive:
            self._cov = self._next_cov
            self._next_cov = None
            self._pending_draws = None
            record["sigma"] = float(self._cov.sigma)
            record["cov_trace"] = float(np.trace(self._cov.covariance))
        self._history.append(record)
        self._components = t.names
        self._keep_elites(t.batch, t.thetas, comp["total"])
        self._update += 1
        self._pending = None
        return dict(record)

    def _with_elites(self, batch: ResultBatch, thetas: np.ndarray
                     ) -> tuple[ResultBatch, np.ndarray, int]:
        """Step 1: the new rollouts followed by the reused elites."""
        n_reuse = self.n_elite_available
        if not n_reuse:
            return batch, thetas, 0
        if self._elite_batch.signature() != batch.signature():
            raise ValueError("elite reuse needs results of identical structure (components, "
                             "situations, n_steps, states) in every update")
        return (batch.concat(self._elite_batch),
                np.concatenate([thetas, self._elite_thetas]), n_reuse)

    def _delta(self, batch: ResultBatch, ups: np.ndarray, eps: np.ndarray, S_tot: np.ndarray):
        """Steps 3-4: ``(dtheta, lambda, weights, n_failed)``."""
        c = self.config
        w, lam, n_failed = cost_weights(S_tot, c.temperature, c.h)
        if self._adaptive:
            self._next_cov = self._cov
        if n_failed == S_tot.shape[0]:                        # every rollout failed: skip
            return np.zeros(self.n_params), lam, w, n_failed
        if self._adaptive:
            return self._adaptive_delta(batch, ups, eps, S_tot, w, lam, n_failed)
        if c.update == "pibb":
            return w @ eps, lam, w, n_failed
        if batch.states is None:
            raise ValueError("update='pi2' needs result.states (M_{t,r} and h^k(x_t))")
        q, term = batch.summed()
        dtheta, lam, w = time_averaged_update(self.control_matrix, self.basis_activation, q,
                                              term, ups, batch.states, eps, self._rinv,
                                              c.temperature, c.h)
        return dtheta, lam, w, n_failed

    def _adaptive_delta(self, batch: ResultBatch, ups: np.ndarray, eps: np.ndarray,
                        S_tot: np.ndarray, w: np.ndarray, lam, n_failed):
        """Mean step and next covariance of the adaptive updates (module
        :mod:`~dsrl_drake.learning.pi2.covariance`); the covariance goes to ``_next_cov``."""
        c = self.config
        cov = self._cov
        N = S_tot.shape[0]
        first = 1 if c.include_nominal else 0
        n_new = self._pending[0].shape[0]
        Y = eps.copy()
        if c.adapt_on == "draws":           # reused elites (rows >= n_new) keep theta^k - theta
            Y[first:n_new] = self._pending_draws[first:n_new]
        Yf = Y[:, self._free]

        def smoothed(S_hat: np.ndarray) -> CovarianceState:
            C = (1.0 - c.covariance_rate) * cov.C + c.covariance_rate * S_hat
            C = clamp_relative_eigenvalues(C, self._var0, c.eigenvalue_floor,
                                           c.eigenvalue_ceiling)
            return CovarianceState(C, 1.0, cov.p_c, cov.p_s)

        if c.update in ("pibb-cma", "pi2-cma"):
            if c.update == "pibb-cma":
                dtheta, wc = w @ eps, w
            else:
                if batch.states is None:
                    raise ValueError("update='pi2-cma' needs result.states")
                q, term = batch.summed()
                dtheta, lam, w = time_averaged_update(
                    self.control_matrix, self.basis_activation, q, term, ups, batch.states,
                    eps, self._rinv, c.temperature, c.h)
                wc = time_averaged_weights(q, term, ups.sum(axis=1), c.temperature, c.h)
            wc = wc[first:] / wc[first:].sum()        # the nominal's eps = 0 left out
            self._next_cov = smoothed(weighted_second_moment(Yf[first:], wc))
            return dtheta, lam, w, n_failed
        w_all = np.zeros(N)
        if c.update == "cem":
            wc, _ = cem_weights(S_tot[first:], c.elite_fraction)
            w_all[first:] = wc
            self._next_cov = smoothed(weighted_second_moment(Yf[first:], wc, center=True))
            return w_all @ eps, math.nan, w_all, n_failed
        # cma-es: rank-based weights on the best mu candidates, the CMA-ES update
        par = self._cma
        order = rank_order(S_tot[first:])[: par.mu] + first
        w_all[order] = par.weights
        st = cma_step(cov, par, Yf[order] / cov.sigma, self._update)
        if c.eigenvalue_floor > 0 or c.eigenvalue_ceiling is not None:
            s2 = st.sigma ** 2
            C_eff = clamp_relative_eigenvalues(s2 * st.C, self._var0, c.eigenvalue_floor,
                                               c.eigenvalue_ceiling)
            st = CovarianceState(C_eff / s2, st.sigma, st.p_c, st.p_s)
        self._next_cov = st
        return par.weights @ eps[order], math.nan, w_all, n_failed

    def _record(self, comp, names, n_new: int, theta_before: np.ndarray, lam, w, n_failed,
                n_reuse: int, noiseless) -> dict[str, Any]:
        """The history record of the update that started from ``theta_before``."""
        c = self.config
        record: dict[str, Any] = {
            "update": self._update,
            "alpha": self.exploration_scale(),
            "lambda": float(lam),
            "weights_entropy": float(weights_entropy(w)),
            "n_failed": int(n_failed),
            "skipped": bool(n_failed == comp["total"].shape[0]),
            "n_rollouts": int(comp["total"].shape[0]),
            "n_elite_reused": int(n_reuse),
            "theta_quad": float(theta_before @ (self._r * theta_before)),
            "delta_theta_norm": float(np.linalg.norm(self._theta - theta_before)),
        }
        nominal = None
        if c.include_nominal:
            nominal = {k: float(v[0]) for k, v in comp.items()}
        elif noiseless is not None:
            nominal = {k: float(v[0]) for k, v in
                       self.noiseless_costs(noiseless, theta_before).items()}
        with np.errstate(all="ignore"):
            for k in names:
                vals = comp[k][:n_new]
                vals = vals[np.isfinite(vals)]
                record[f"{k}/noiseless"] = math.nan if nominal is None else nominal[k]
                # np.mean's own sum and division (bit-identical), without its overhead
                record[f"{k}/mean"] = (float(np.add.reduce(vals) / vals.size) if vals.size
                                       else math.nan)
                record[f"{k}/median"] = float(median_finite(vals)) if vals.size else math.nan
        return record

    def _keep_elites(self, batch: ResultBatch, thetas: np.ndarray, S_tot: np.ndarray) -> None:
        """Step 5: the best ``n_elite`` finite rollouts, for the next update."""
        if self.config.n_elite:
            finite = np.flatnonzero(np.isfinite(S_tot))
            order = finite[np.argsort(S_tot[finite], kind="stable")][: self.config.n_elite]
            self._elite_thetas = thetas[order].copy()
            self._elite_batch = batch.take(order)

    def attach_noiseless(self, result, update: int = -1) -> dict[str, Any]:
        """Fill ``<c>/noiseless`` of history record ``update`` from a noiseless rollout.

        The rollout must be of the theta that update started from (the learner's
        ``theta`` before that ``tell``: ``theta0`` for update 0, the result of
        update u-1 for update u); its control cost uses the record's
        ``theta_quad``. Returns the updated record.
        """
        if not self._history:
            raise ValueError("no history record to attach a noiseless evaluation to")
        rec = self._history[update]
        comp = self._noiseless_components(result, float(rec["theta_quad"]))
        for k, v in comp.items():
            key = f"{k}/noiseless"
            if key not in rec:
                raise ValueError(f"noiseless component {k!r} is not in the record (components "
                                 f"{self._components})")
            rec[key] = float(v[0])
        return dict(rec)

    # ------------------------------------------------------------- new parameters
    def extended(self, added_theta, sampler, *, control_matrix: Callable | None = None,
                 basis_activation: Callable | None = None) -> Pi2Learner:
        """This learner continued on ``theta' = [theta, added_theta]`` (parameters appended,
        e.g. the kernel of a recruited Gaussian, :func:`~dsrl_drake.policies.recruit.recruit`).

        Kept: the config (seed, update rule), the update counter and the history, so
        the next :meth:`ask` is update ``update_index`` of the same noise streams (drawn
        in the new dimension). ``theta0`` is extended with ``added_theta`` (the new
        parameters start where they are inserted). The reused elites are dropped: their
        rollouts ran the old parameterization. An adapted covariance keeps what it
        learned on the old free coordinates and starts the new ones at the sampler's
        initial variances (``sampler.variances[P:]``, the homogeneous rule of Rey Eq.
        (14)-(18) for a recruited kernel): ``C' = diag(C, v_new / sigma^2)`` so that
        their exploration ``sigma^2 C'`` is ``v_new``, uncorrelated with the old ones;
        CMA-ES's evolution paths get zeros there (so ``|p_s|`` is short against
        ``E|N(0, I)|`` of the new dimension for a few updates and the step size shrinks
        a little meanwhile) and its learning rates are those of the new dimension.
        ``R`` and ``bounds`` must be scalars (per-parameter ones are refused); stable
        (SEDS) samplers are refused. ``control_matrix`` / ``basis_activation``: those of the new
        policy (``Pi2Learner.from_policy`` of it gives them).

        Parameters
        ----------
        added_theta : array (n_add,)
        sampler
            The exploration of the extended theta: ``n_params = P + n_add``; for an
            adaptive update its first P variances (and tied mask) are those the
            learner was built with.

        Returns
        -------
        Pi2Learner
        """
        added = as_float_array("added_theta", added_theta, ndim=1)
        if added.size == 0:
            raise ValueError("added_theta is empty: nothing to extend")
        P, n_new = self.n_params, self.n_params + added.size
        n_s = getattr(sampler, "n_params", None)
        if n_s is None:
            raise ValueError(f"extended: the sampler ({type(sampler).__name__}) does not say "
                             f"how many parameters it explores (n_params)")
        if n_s != n_new:
            raise ValueError(f"the sampler explores {n_s} parameters; the "
                             f"extended theta has {n_new} ({P} + {added.size})")
        if getattr(sampler, "requires_convex_update", False):
            raise ValueError("extended: stable (SEDS) sampling cannot take recruited "
                             "parameters (a linearised kernel is not of SEDS form)")
        old_var = getattr(self.sampler, "variances", None)
        new_var = getattr(sampler, "variances", None)
        if old_var is not None and new_var is not None and \
                not np.array_equal(np.asarray(new_var)[:P], np.asarray(old_var)):
            raise ValueError("the extended sampler changes the exploration of the old "
                             "parameters: its first P variances must be the learner's")
        b = self.config.bounds
        for name, v in (("R", [self.config.R]), ("bounds", [] if b is None else list(b))):
            if any(x is not None and np.size(x) > 1 for x in v):
                raise ValueError(f"extended: pi2.{name} is given per parameter ({P} of them); "
                                 f"give it as a scalar to extend theta")
        obj = type(self)(np.concatenate([self._theta0, added]), sampler, self.config,
                         control_matrix=control_matrix, basis_activation=basis_activation)
        obj._theta = np.concatenate([self._theta, added])
        obj._update = self._update
        obj._history = [dict(r) for r in self._history]
        obj._components = self._components
        if self._adaptive:
            old = self._free
            if not np.array_equal(obj._free[:old.size], old) or \
                    not np.array_equal(obj._var0[:old.size], self._var0):
                raise ValueError("the extended sampler changes the exploration of the old "
                                 "parameters: its first P variances (and tied mask) must be "
                                 "the learner's")
            new_var = obj._var0[old.size:]
            c = self._cov
            n_f = obj._free.size
            C = np.zeros((n_f, n_f))
            C[:old.size, :old.size] = c.C
            C[old.size:, old.size:] = np.diag(new_var / c.sigma ** 2)
            pad = np.zeros(n_f - old.size)
            obj._cov = CovarianceState(C, float(c.sigma), np.concatenate([c.p_c, pad]),
                                       np.concatenate([c.p_s, pad]))
        return obj

    # ----------------------------------------------------------------- checkpoints
    def state(self) -> dict[str, Any]:
        """Checkpoint as a flat dict of numpy arrays and plain values (npz/JSON-able).

        ``np.savez(path, **learner.state())`` then ``np.load(path, allow_pickle=False)``
        round-trips; so does JSON after ``.tolist()`` of the arrays. The pending
        ask is not saved: it is re-drawn identically from (seed, update).
        """
        st: dict[str, Any] = {
            "format": STATE_FORMAT,
            "config_json": json.dumps(self.config.to_dict()),
            "theta": self._theta.copy(),
            "theta0": self._theta0.copy(),
            "update": int(self._update),
            "history_json": json.dumps([{k: _to_py(v) for k, v in r.items()}
                                        for r in self._history]),
            "components_json": json.dumps(None if self._components is None
                                          else list(self._components)),
            "elite_thetas": self._elite_thetas.copy(),
        }
        if self._adaptive:
            st["cov_C"] = self._cov.C.copy()
            st["cov_sigma"] = float(self._cov.sigma)
            st["cov_p_c"] = self._cov.p_c.copy()
            st["cov_p_s"] = self._cov.p_s.copy()
        eb = self._elite_batch
        if eb is not None and self._elite_thetas.shape[0]:
            st["elite_cost_names_json"] = json.dumps(list(eb.costs))
            st["elite_terminal_names_json"] = json.dumps(list(eb.terminal))
            st["elite_n_steps"] = int(eb.n_steps)
            for i, v in enumerate(eb.costs.values()):
                st[f"elite_cost_{i}"] = v.copy()
            for i, v in enumerate(eb.terminal.values()):
                st[f"elite_terminal_{i}"] = v.copy()
            if eb.states is not None:
                st["elite_states"] = eb.states.copy()
        return st

    @classmethod
    def from_state(cls, state: Mapping[str, Any], sampler,
                   control_matrix: Callable | None = None,
                   basis_activation: Callable | None = None) -> Pi2Learner:
        """Restore a learner written by :meth:`state` (dict or loaded ``.npz``)."""

        def get(key, default=None):
            if key not in state:
                if default is not None:
                    return default
                raise ValueError(f"learner state is missing {key!r}")
            v = state[key]
            if isinstance(v, np.ndarray) and v.ndim == 0:
                v = v.item()
            return v

        fmt = str(get("format"))
        if fmt != STATE_FORMAT:
            raise ValueError(f"not a Pi2Learner state (format {fmt!r}, expected "
                             f"{STATE_FORMAT!r})")
        config = Pi2Config.from_dict(json.loads(str(get("config_json"))))
        obj = cls(np.asarray(state["theta0"], dtype=float), sampler, config,
                  control_matrix=control_matrix, basis_activation=basis_activation)
        obj._theta = np.array(state["theta"], dtype=float)
        obj._update = int(get("update"))
        obj._history = [dict(r) for r in json.loads(str(get("history_json")))]
        comps = json.loads(str(get("components_json")))
        obj._components = None if comps is None else tuple(comps)
        elite = np.array(state["elite_thetas"], dtype=float).reshape(-1, obj.n_params)
        obj._elite_thetas = elite
        if obj._adaptive:
            nf = obj._free.size
            C = np.array(get("cov_C"), dtype=float)
            if C.shape != (nf, nf):
                raise ValueError(f"learner state cov_C has shape {C.shape}, the sampler's free "
                                 f"coordinates need ({nf}, {nf})")
            obj._cov = CovarianceState(C, float(get("cov_sigma")),
                                       np.array(get("cov_p_c"), dtype=float).reshape(nf),
                                       np.array(get("cov_p_s"), dtype=float).reshape(nf))
        if elite.shape[0]:
            cn = json.loads(str(get("elite_cost_names_json")))
            tn = json.loads(str(get("elite_terminal_names_json")))
            costs = {k: np.array(state[f"elite_cost_{i}"], dtype=float) for i, k in enumerate(cn)}
            term = {k: np.array(state[f"elite_terminal_{i}"], dtype=float)
                    for i, k in enumerate(tn)}
            states = (np.array(state["elite_states"], dtype=float) if "elite_states" in state
                      else None)
            obj._elite_batch = ResultBatch(costs, term, states, int(get("elite_n_steps")))
        return obj

    def __repr__(self) -> str:
        c = self.config
        return (f"Pi2Learner(P={self.n_params}, update={c.update!r}, n_rollouts={c.n_rollouts}, "
                f"updates_done={self._update})")


# ------------------------------------------------------------- lockstep learners
def _batch_key(lr: Pi2Learner, t: _Tell):
    """What learners told as one computation must share (None: told on its own)."""
    c, cm, st = lr.config, lr.control_matrix, t.batch.states
    needs = lr._has_control_cost or c.update == "pi2"
    if lr._adaptive:
        return None
    if type(lr) is not Pi2Learner or type(cm) is not GmrControlModel or st is None \
            or not needs or t.batch.n_steps == 0:
        return None
    return (id(cm.policy), c.update, c.temperature, c.h, lr._r.tobytes(), st.shape)


def _batch_groups(learners: Sequence[Pi2Learner], tells: Sequence[_Tell]) -> list[list[int]]:
    groups: dict = {}
    alone = []
    for i, (lr, t) in enumerate(zip(learners, tells)):
        key = _batch_key(lr, t)
        if key is None:
            alone.append([i])
        else:
            groups.setdefault(key, []).append(i)
    return list(groups.values()) + alone


def _stacked(arrays: Sequence[np.ndarray]) -> np.ndarray:
    """``np.stack(arrays)``, as a view when they are consecutive, equal slices of one array
    (the learners' rows of one rollout batch), else a copy."""
    a0 = arrays[0]
    base = a0.base
    if base is not None and a0.ndim and all(
            a.base is base and a.shape == a0.shape and a.strides == a0.strides
            and a.dtype == a0.dtype for a in arrays):
        step = a0.shape[0] * a0.strides[0]
        p0 = a0.__array_interface__["data"][0]
        if all(a.__array_interface__["data"][0] == p0 + i * step
               for i, a in enumerate(arrays)):
            return np.lib.stride_tricks.as_strided(a0, (len(arrays),) + a0.shape,
                                                   (step,) + a0.strides, writeable=False)
    return np.stack(arrays)


def _tell_group(lrs: Sequence[Pi2Learner], ts: Sequence[_Tell],
                resp: Sequence[np.ndarray | None]):
    """Components and ``(dtheta, lambda, weights, n_failed)`` of stacked learners."""
    lr0 = lrs[0]
    cm, c = lr0.control_matrix, lr0.config
    states = _stacked([t.batch.states for t in ts])                     # (L, N, S, T, d)
    eps = np.stack([t.eps for t in ts])                                  # (L, N, P)
    L, N, S, T, _ = states.shape
    K = cm.policy.n_components
    h = None
    if all(r is not None and t.n_reuse == 0 and np.shape(r) == (N, S, T, K)
           for r, t in zip(resp, ts)):
        h = _stacked([np.asarray(r, float) for r in resp])
    thetas = np.stack([lr._theta for lr in lrs])
    quads = np.array([float(lr._theta @ (lr._r * lr._theta)) for lr in lrs])
    comps: list = []
    deltas: list = []
    for sl in learner_chunks(L, N, S * T, K * (cm.n_in + 1)):
        proj = GmrBatchProjection(cm, states[sl], eps[sl], lr0._rinv, thetas[sl], quads[sl],
                                  None if h is None else h[sl])
        if lr0._has_control_cost:
            ups = proj.control_cost
        else:
            ups = np.zeros((len(ts[sl]), N, S, T))
        comp = [lr._components_of(t.batch, u) for lr, t, u in zip(lrs[sl], ts[sl], ups)]
        comps += comp
        if c.update == "pibb":
            deltas += [lr._delta(t.batch, u, t.eps, cp["total"])
                       for lr, t, u, cp in zip(lrs[sl], ts[sl], ups, comp)]
            continue
        summed = [t.batch.summed() for t in ts[sl]]
        Pw, lam = step_weights(np.stack([s[0] for s in summed]),          # (Lc, T, N)
                               np.stack([s[1] for s in summed]), ups, c.temperature, c.h)
        dtheta = proj.time_averaged(Pw, cm.kernel)
        for i, cp in enumerate(comp):
            w, lam0, n_failed = cost_weights(cp["total"], c.temperature, c.h)
            if n_failed == N:                                # every rollout failed: skip
                deltas.append((np.zeros(lrs[0].n_params), lam0, w, n_failed))
            else:
                deltas.append((dtheta[i], float(lam[i, 0]), Pw[i, 0], n_failed))
    return comps, deltas
