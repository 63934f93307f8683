"""Dynamic movement primitives with learned gain schedules (Buchli et al.), batched numpy.

The time-dependent policy family of Buchli Sec. 3-4: one DMP transformation system
per DOF with a goal attractor (Buchli Eq. (14), (19)), one canonical system shared by
all DOFs (Eq. (15)), Gaussian basis functions in the phase (Eq. (16)-(17)), and one
proportional-gain schedule per DOF as a normalized-basis function approximator of the
same phase (Eq. (21)-(22), with ``alpha_K -> inf``: ``K_P = g_K^T theta_K``), damping
``xi sqrt(K_P)`` (Eq. (20)). The parameter vector is::

    theta = [theta_ref^1 (B), ..., theta_ref^n (B), theta_K^1 (B_K), ..., theta_K^n (B_K)]

(trajectory weights DOF-major, then gain weights DOF-major; :attr:`Dmp.traj_slice`,
:attr:`Dmp.gain_slice`).

Discretization (the servo step ``dt``; the Drake :class:`~dsrl_drake.systems.dmp.DmpSystem`
uses the same :meth:`Dmp.step`, so both agree to round-off). With ``tau = 1/duration``
(Buchli's ``1/tau`` factor: time is normalised by the movement duration)::

    s_i   = exp(-alpha_s tau t_i)                                    (Eq. (15), exact)
    f_i   = (g - q_0) sum_j theta_j w_j(s_i) s_i / sum_k w_k(s_i)    (Eq. (16)-(17))
    v_i+1 = v_i + dt tau (alpha (beta (g - q_i) - v_i) + f_i)        (Eq. (14), Euler)
    q_i+1 = q_i + dt tau v_i+1                                        (semi-implicit)
    outputs at step i: q_d = q_i, qd_d = tau v_i, K_P = g_K(s_i)^T theta_K (Eq. (21)-(22))

Learning (Buchli Table 1) lives one layer up: :mod:`dsrl_drake.learning.dmp` (the
control matrix ``DmpControl``, Table 1's ``dmp_pi2_config``, ``DmpProblem``) and
:mod:`dsrl_drake.learning.costs.dmp` (the cost terms of Eq. (23)-(25)); the PD law of
Eq. (20) and the kinematic backend are in :mod:`dsrl_drake.plants.joint_pd`. This module
offers what they read: :meth:`Dmp.basis_activation` (the Gaussian activation ``w_{j,t_i}``
of Eq. (17) of every parameter, Table 1's time-averaging weights),
:meth:`Dmp.learner_states` (the phases, the learner's "states"), :meth:`Dmp.param_bounds`
(gain weights in ``[k_min, k_max]``, Buchli note 3) and
:meth:`Dmp.exploration_variances`.

Pure numpy; never imports Drake.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dsrl_drake.core.checks import as_float_array, check_int, check_positive

__all__ = [
    "DEFAULT_ALPHA_S",
    "Dmp",
    "DmpRollout",
    "PhaseBasis",
    "minimum_jerk",
]

#: Canonical-system decay: the phase falls from 1 to 0.01 over the movement.
DEFAULT_ALPHA_S = math.log(100.0)


# --------------------------------------------------------------------------- basis
class PhaseBasis:
    """Gaussian basis functions of the phase, Buchli Eq. (17).

    ``w_j(s) = exp(-0.5 h_j (s - c_j)^2)``; the centres are equally spaced in *time*
    over the movement, ``c_j = exp(-alpha_s j / (B - 1))``, and each Gaussian falls to
    ``intersection`` (0.5: half height) half-way to the next centre (the last one
    keeps its neighbour's width), the usual choice of DMP implementations.

    Parameters
    ----------
    n_basis
        Number B of basis functions (>= 1; one basis function is centred at the middle
        of the movement).
    alpha_s
        Canonical-system decay (Eq. (15)).
    intersection
        Height in (0, 1) of ``w_j`` half-way to the next centre.
    """

    def __init__(self, n_basis: int, alpha_s: float = DEFAULT_ALPHA_S,
                 intersection: float = 0.5) -> None:
        self.n_basis = check_int("n_basis", n_basis, minimum=1)
        self.alpha_s = check_positive("alpha_s", alpha_s)
        intersection = float(intersection)
        if not 0.0 < intersection < 1.0:
            raise ValueError(f"intersection must be in (0, 1), got {intersection}")
        self.intersection = intersection
        B = self.n_basis
        if B == 1:
            self.centres = np.array([math.exp(-0.5 * self.alpha_s)])
            self.widths = np.array([1.0])
        else:
            self.centres = np.exp(-self.alpha_s * np.arange(B) / (B - 1))
            d = np.abs(np.diff(self.centres))
            h = -8.0 * math.log(intersection) / d**2
            self.widths = np.append(h, h[-1])

    def log_activations(self, s) -> np.ndarray:
        """``log w_j(s)``, shape ``(..., B)``."""
        s = np.asarray(s, dtype=float)[..., None]
        return -0.5 * self.widths * (s - self.centres) ** 2

    def activations(self, s) -> np.ndarray:
        """``w_j(s)`` (Eq. (17)), shape ``(..., B)``."""
        return np.exp(self.log_activations(s))

    def normalized(self, s) -> np.ndarray:
        """``w_j(s) / sum_k w_k(s)`` (Eq. (22)), shape ``(..., B)``; sums to 1 everywhere
        (computed with the log-sum-exp shift, so no 0/0 far from every centre)."""
        la = self.log_activations(s)
        la = la - la.max(axis=-1, keepdims=True)
        w = np.exp(la)
        return w / w.sum(axis=-1, keepdims=True)

    def __repr__(self) -> str:
        return f"PhaseBasis(n_basis={self.n_basis}, alpha_s={self.alpha_s:.4g})"


# ------------------------------------------------------------------ minimum jerk
def minimum_jerk(q0, goal, duration: float, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-jerk trajectory from rest at ``q0`` to rest at ``goal`` (Buchli Sec. 5.1.1).

    ``q(t) = q0 + (g - q0) (10 u^3 - 15 u^4 + 6 u^5)``, ``u = t / duration`` clipped to
    [0, 1].

    Returns
    -------
    q, qd, qdd : numpy.ndarray
        ``(len(t), n)`` positions, velocities, accelerations.
    """
    q0 = as_float_array("q0", q0, ndim=1)
    goal = as_float_array("goal", goal, ndim=1, shape=q0.shape)
    duration = check_positive("duration", duration)
    t = as_float_array("t", t, ndim=1)
    u = np.clip(t / duration, 0.0, 1.0)[:, None]
    inside = ((t >= 0) & (t <= duration))[:, None]
    d = goal - q0
    q = q0 + d * (10 * u**3 - 15 * u**4 + 6 * u**5)
    qd = np.where(inside, d * (30 * u**2 - 60 * u**3 + 30 * u**4) / duration, 0.0)
    qdd = np.where(inside, d * (60 * u - 180 * u**2 + 120 * u**3) / duration**2, 0.0)
    return q, qd, qdd


# ------------------------------------------------------------------------- the DMP
def _per_dof(name: str, value, n: int, *, allow_inf: bool = False) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a number or have shape ({n},), got {arr.shape}")
    bad = np.isnan(arr) if allow_inf else ~np.isfinite(arr)
    if np.any(bad):
        raise ValueError(f"{name} must be {'not NaN' if allow_inf else 'finite'}, got {arr}")
    return arr


@dataclass
class DmpRollout:
    """A batch of DMP rollouts (reference trajectories and gain schedules).

    Attributes
    ----------
    t : (T+1,) times ``i dt``.
    s : (T+1,) phases.
    q : (..., T+1, n) reference positions q_d.
    qd : (..., T+1, n) reference velocities ``tau v``.
    qdd : (..., T, n) reference accelerations of steps 0..T-1 (``tau vdot``).
    gains : (..., T+1, n) K_P from the gain schedule, clipped to ``[k_min, k_max]``.
    """

    t: np.ndarray
    s: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    gains: np.ndarray


class Dmp:
    """Multi-DOF DMP with a gain schedule per DOF (Buchli Eq. (14)-(22)).

    Parameters
    ----------
    q0, goal
        ``(n,)`` start and goal (Eq. (14), (16)); the movement lasts ``duration``.
    duration
        Movement duration in s (``tau = 1/duration``).
    dt
        Integration / servo step in s; ``duration / dt`` must be an integer
        (:attr:`n_steps`).
    n_basis, n_gain_basis
        Basis functions per DOF of the trajectory (Eq. (16)) and of the gain
        schedule (Eq. (22)); ``n_gain_basis`` defaults to ``n_basis``.
    alpha, beta
        Transformation-system gains (Eq. (14)); ``beta`` defaults to ``alpha / 4``
        (critically damped).
    alpha_s
        Canonical-system decay (Eq. (15)); default: phase 0.01 at the end.
    intersection
        Basis overlap (:class:`PhaseBasis`).
    theta
        ``(P,)`` parameters; default: zero trajectory weights and gains ``gains``.
    gains
        Initial constant gains (a number or ``(n,)``), used when ``theta`` is None.
    k_min, k_max
        Gain bounds ``0 <= k_min <= k_max`` (numbers or ``(n,)``; ``k_max`` may be
        ``inf``): :meth:`param_bounds` and the clipped gains of :meth:`gains`.
    """

    def __init__(self, q0, goal, duration: float, dt: float, *, n_basis: int = 10,
                 n_gain_basis: int | None = None, alpha: float = 25.0,
                 beta: float | None = None, alpha_s: float = DEFAULT_ALPHA_S,
                 intersection: float = 0.5, theta=None, gains=1.0, k_min=0.0,
                 k_max=np.inf) -> None:
        self.q0 = as_float_array("q0", q0, ndim=1)
        n = self.q0.shape[0]
        if n == 0:
            raise ValueError("q0 must not be empty")
        self.goal = as_float_array("goal", goal, ndim=1, shape=(n,))
        self.duration = check_positive("duration", duration)
        self.dt = check_positive("dt", dt)
        ratio = self.duration / self.dt
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
            raise ValueError(f"duration / dt must be a positive integer, got {self.duration} / "
                             f"{self.dt} = {ratio}")
        self.n_steps = int(round(ratio))
        self.alpha = check_positive("alpha", alpha)
        self.beta = self.alpha / 4.0 if beta is None else check_positive("beta", beta)
        self.basis = PhaseBasis(n_basis, alpha_s, intersection)
        self.gain_basis = PhaseBasis(n_basis if n_gain_basis is None else n_gain_basis,
                                     alpha_s, intersection)
        self.alpha_s = self.basis.alpha_s
        self.k_min = _per_dof("k_min", k_min, n)
        self.k_max = _per_dof("k_max", k_max, n, allow_inf=True)
        if np.any(self.k_min < 0) or np.any(self.k_max < self.k_min):
            raise ValueError(f"gain bounds must satisfy 0 <= k_min <= k_max, got k_min = "
                             f"{self.k_min}, k_max = {self.k_max}")
        if theta is None:
            g = _per_dof("gains", gains, n)
            theta = np.concatenate([np.zeros(n * self.n_basis),
                                    np.repeat(g, self.n_gain_basis)])
        self._theta = as_float_array("theta", theta, ndim=1, shape=(self.n_params,))
        self._theta.setflags(write=False)
        self._intersection = float(intersection)

    # ----------------------------------------------------------------- structure
    @property
    def n_dofs(self) -> int:
        return self.q0.shape[0]

    @property
    def n_basis(self) -> int:
        return self.basis.n_basis

    @property
    def n_gain_basis(self) -> int:
        return self.gain_basis.n_basis

    @property
    def n_params(self) -> int:
        """P = n (B + B_K)."""
        return self.n_dofs * (self.n_basis + self.n_gain_basis)

    @property
    def traj_slice(self) -> slice:
        return slice(0, self.n_dofs * self.n_basis)

    @property
    def gain_slice(self) -> slice:
        return slice(self.n_dofs * self.n_basis, self.n_params)

    @property
    def tau(self) -> float:
        """Buchli's ``tau`` = 1 / duration."""
        return 1.0 / self.duration

    @property
    def amplitude(self) -> np.ndarray:
        """``g - q0`` (n,), the scaling of Eq. (16)."""
        return self.goal - self.q0

    @property
    def theta(self) -> np.ndarray:
        """Current parameters (a copy)."""
        return self._theta.copy()

    @property
    def times(self) -> np.ndarray:
        """``(T+1,)`` sample times ``i dt``."""
        return np.arange(self.n_steps + 1) * self.dt

    @property
    def phases(self) -> np.ndarray:
        """``(T+1,)`` phases at the sample times."""
        return self.phase(self.times)

    def with_theta(self, theta) -> Dmp:
        """A copy with other parameters."""
        return self._copy(theta=theta)

    def _copy(self, **kw) -> Dmp:
        args = dict(q0=self.q0, goal=self.goal, duration=self.duration, dt=self.dt,
                    n_basis=self.n_basis, n_gain_basis=self.n_gain_basis, alpha=self.alpha,
                    beta=self.beta, alpha_s=self.alpha_s, intersection=self._intersection,
                    theta=self._theta, k_min=self.k_min, k_max=self.k_max)
        args.update(kw)
        return Dmp(**args)

    def split(self, theta) -> tuple[np.ndarray, np.ndarray]:
        """``theta (..., P)`` -> trajectory weights ``(..., n, B)`` and gain weights
        ``(..., n, B_K)``."""
        theta = np.asarray(theta, dtype=float)
        lead = theta.shape[:-1]
        return (theta[..., self.traj_slice].reshape(lead + (self.n_dofs, self.n_basis)),
                theta[..., self.gain_slice].reshape(lead + (self.n_dofs, self.n_gain_basis)))

    def pack(self, w_traj, w_gain) -> np.ndarray:
        """Inverse of :meth:`split`."""
        w_traj = np.asarray(w_traj, dtype=float)
        w_gain = np.asarray(w_gain, dtype=float)
        lead = np.broadcast_shapes(w_traj.shape[:-2], w_gain.shape[:-2])
        return np.concatenate([np.broadcast_to(w_traj, lead + w_traj.shape[-2:]).reshape(
            lead + (-1,)), np.broadcast_to(w_gain, lead + w_gain.shape[-2:]).reshape(
            lead + (-1,))], axis=-1)

    def param_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` of shape ``(P,)``: trajectory weights free, gain weights in
        ``[k_min, k_max]`` of their DOF (Buchli note 3), for ``Pi2Config.bounds``."""
        lo = np.full(self.n_params, -np.inf)
        hi = np.full(self.n_params, np.inf)
        lo[self.gain_slice] = np.repeat(self.k_min, self.n_gain_basis)
        hi[self.gain_slice] = np.repeat(self.k_max, self.n_gain_basis)
        return lo, hi

    # ------------------------------------------------------------------ dynamics
    def phase(self, t) -> np.ndarray:
        """``s(t) = exp(-alpha_s tau t)`` (Eq. (15), solved exactly)."""
        return np.exp(-self.alpha_s * self.tau * np.asarray(t, dtype=float))

    def forcing_features(self, s) -> np.ndarray:
        """``w_j(s) s / sum_k w_k(s)`` (Eq. (16) without the ``g - q0`` factor), ``(..., B)``."""
        s = np.asarray(s, dtype=float)
        return self.basis.normalized(s) * s[..., None]

    def gain_features(self, s) -> np.ndarray:
        """``g_K`` (Eq. (22)), ``(..., B_K)``."""
        return self.gain_basis.normalized(s)

    def forcing(self, theta, s) -> np.ndarray:
        """``g_t^T theta_ref`` per DOF (Eq. (14), (16)), ``(..., n)``; theta and s broadcast."""
        w, _ = self.split(theta)
        return self.amplitude * np.sum(w * self.forcing_features(s)[..., None, :], axis=-1)

    def gains(self, theta, s, *, clip: bool = True) -> np.ndarray:
        """``K_P = g_K(s)^T theta_K`` per DOF (Eq. (21)-(22)), ``(..., n)``, clipped to
        ``[k_min, k_max]`` unless ``clip=False``."""
        _, wk = self.split(theta)
        K = np.sum(wk * self.gain_features(s)[..., None, :], axis=-1)
        return np.clip(K, self.k_min, self.k_max) if clip else K

    def step(self, q, v, t, theta) -> tuple[np.ndarray, np.ndarray]:
        """One step of Eq. (14) from time ``t``: ``(q_i, v_i) -> (q_{i+1}, v_{i+1})``.

        Semi-implicit Euler (see the module docstring); all arguments broadcast
        (``q, v (..., n)``, ``theta (..., P)``, ``t`` scalar or ``(...)``).
        """
        return self.step_forced(q, v, self.forcing(theta, self.phase(t)))

    def step_forced(self, q, v, f) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`step` with the forcing ``f = g_t^T theta_ref`` (``(..., n)``) given."""
        vdot = self.tau * (self.alpha * (self.beta * (self.goal - q) - v) + f)
        v_next = v + self.dt * vdot
        return q + self.dt * self.tau * v_next, v_next

    def rollout(self, thetas=None) -> DmpRollout:
        """Batched rollout of Eq. (14)-(22) over the movement (no loop over rollouts).

        Parameters
        ----------
        thetas
            ``(..., P)`` (default: :attr:`theta`).

        Returns
        -------
        DmpRollout
        """
        th = self._theta if thetas is None else as_float_array(
            "thetas", thetas, min_ndim=1, shape=(self.n_params,))
        lead = th.shape[:-1]
        n, T = self.n_dofs, self.n_steps
        t = self.times
        s = self.phase(t)
        w, _ = self.split(th)
        # the forcing of every step at once: (..., T, n)
        f = self.amplitude * np.einsum("...db,tb->...td", w, self.forcing_features(s[:T]))
        q = np.empty(lead + (T + 1, n))
        v = np.empty_like(q)
        qdd = np.empty(lead + (T, n))
        q[..., 0, :] = self.q0
        v[..., 0, :] = 0.0
        a, b, tau, dt, g = self.alpha, self.beta, self.tau, self.dt, self.goal
        for i in range(T):
            vdot = tau * (a * (b * (g - q[..., i, :]) - v[..., i, :]) + f[..., i, :])
            v[..., i + 1, :] = v[..., i, :] + dt * vdot
            q[..., i + 1, :] = q[..., i, :] + dt * tau * v[..., i + 1, :]
            qdd[..., i, :] = tau * vdot
        return DmpRollout(t=t, s=s, q=q, qd=tau * v, qdd=qdd, gains=self.gains(th[..., None, :],
                                                                                  s))

    # ------------------------------------------------------------------- fitting
    def fit(self, q, *, ridge: float = 1e-9) -> Dmp:
        """Trajectory weights from a trajectory sampled on the DMP's grid (regression).

        The targets are the forcing values that make the discrete system of
        :meth:`step` reproduce ``q`` exactly (``v_i`` from backward differences, ``v_0 =
        0``); the weights solve the ridge-regularised least squares ``min ||A theta -
        f||^2 + lambda ||theta||^2`` per DOF, ``lambda = ridge * trace(A^T A) / B``. A DOF
        with ``g = q0`` cannot be shaped (Eq. (16) vanishes): its weights are 0. The
        gain weights are kept.

        Parameters
        ----------
        q
            ``(T+1, n)`` positions at :attr:`times`; ``q[0]`` and ``q[-1]`` should be
            :attr:`q0` and :attr:`goal`.
        """
        n, T = self.n_dofs, self.n_steps
        q = as_float_array("q", q, ndim=2, shape=(T + 1, n))
        ridge = check_positive("ridge", ridge, allow_zero=True)
        tau, dt = self.tau, self.dt
        v = np.zeros((T + 1, n))
        v[1:] = np.diff(q, axis=0) / (dt * tau)
        f = (v[1:] - v[:-1]) / (dt * tau) - self.alpha * (self.beta * (self.goal - q[:-1])
                                                          - v[:-1])   # (T, n)
        phi = self.forcing_features(self.phases[:T])                  # (T, B)
        w = np.zeros((n, self.n_basis))
        for d in range(n):
            amp = self.amplitude[d]
            if amp == 0.0:
                continue
            A = amp * phi
            lam = ridge * np.trace(A.T @ A) / self.n_basis
            w[d] = np.linalg.solve(A.T @ A + lam * np.eye(self.n_basis), A.T @ f[:, d])
        _, wk = self.split(self._theta)
        return self.with_theta(self.pack(w, wk))

    @classmethod
    def from_trajectory(cls, times, q, dt: float, *, ridge: float = 1e-9, **kwargs) -> Dmp:
        """A DMP fitted to a demonstration (Buchli Sec. 5.2.1: "trained" DMPs).

        ``q (n_samples, n)`` at ``times (n_samples,)`` (increasing) is linearly
        resampled on the ``dt`` grid; start, goal and duration come from the
        demonstration. Smooth the demonstration first (Buchli low-pass filters theirs).
        ``kwargs`` go to :class:`Dmp` (``n_basis``, ``gains``, bounds, ...).
        """
        times = as_float_array("times", times, ndim=1)
        q = as_float_array("q", q, ndim=2)
        if q.shape[0] != times.shape[0] or times.shape[0] < 2:
            raise ValueError(f"times {times.shape} and q {q.shape} must have the same number "
                             "(>= 2) of samples")
        if np.any(np.diff(times) <= 0):
            raise ValueError("times must be strictly increasing")
        duration = float(times[-1] - times[0])
        dmp = cls(q[0], q[-1], duration, dt, **kwargs)
        grid = times[0] + dmp.times
        grid[-1] = min(grid[-1], times[-1])
        qs = np.stack([np.interp(grid, times, q[:, d]) for d in range(q.shape[1])], axis=1)
        return dmp.fit(qs, ridge=ridge)

    @classmethod
    def from_minimum_jerk(cls, q0, goal, duration: float, dt: float, *, ridge: float = 1e-9,
                          **kwargs) -> Dmp:
        """A DMP trained on the minimum-jerk trajectory ``q0 -> goal`` (Buchli Sec. 5.1.1)."""
        dmp = cls(q0, goal, duration, dt, **kwargs)
        q, _, _ = minimum_jerk(dmp.q0, dmp.goal, dmp.duration, dmp.times)
        return dmp.fit(q, ridge=ridge)

    # ------------------------------------------------------ what PI² reads
    def basis_activation(self, x) -> np.ndarray:
        """Activation ``w_{j,t}`` (Eq. (17)) of every parameter at states ``x (..., >=1)``
        whose entry 0 is the phase: ``(..., P)`` (Buchli Table 1's time-averaging weights)."""
        s = np.asarray(x, dtype=float)[..., 0]
        n = self.n_dofs
        return np.concatenate([np.tile(self.basis.activations(s), n),
                               np.tile(self.gain_basis.activations(s), n)], axis=-1)

    def learner_states(self) -> np.ndarray:
        """``(T, 1)`` the phases of steps 0..T-1, the "states" of a rollout for the learner."""
        return self.phases[: self.n_steps, None]

    def trajectory_sensitivity(self) -> np.ndarray:
        """``(n, B)`` peak ``|Delta q_d|`` (rad) caused by a unit change of each trajectory
        weight (the DMP is linear in theta, so this is exact)."""
        n, B = self.n_dofs, self.n_basis
        eye = np.zeros((n * B, self.n_params))
        eye[np.arange(n * B), np.arange(n * B)] = 1.0
        base = self.rollout(np.zeros(self.n_params)).q
        dq = self.rollout(eye).q - base                                # (nB, T+1, n)
        peak = np.abs(dq).max(axis=1)                                 # (nB, n)
        return peak[np.arange(n * B), np.repeat(np.arange(n), B)].reshape(n, B)

    def exploration_variances(self, traj_std, gain_std) -> np.ndarray:
        """Diagonal noise variances ``(P,)`` (for the learner's ``DiagonalNoise``).

        Trajectory weight ``(d, j)`` gets ``(traj_std_d / sensitivity_{d,j})^2``, so one
        basis function's noise moves the reference of DOF d by ``traj_std_d`` rad at its
        peak (:meth:`trajectory_sensitivity`; Buchli gives no via-point variances); gain
        weights get ``gain_std_d^2`` (Nm/rad; with the normalized basis one weight's
        noise moves ``K_P`` near its centre by about that much). A DOF that does not
        move (``g = q0``) cannot be shaped: its trajectory weights get 0 variance.
        """
        n = self.n_dofs
        ts = _per_dof("traj_std", traj_std, n)
        gs = _per_dof("gain_std", gain_std, n)
        if np.any(ts < 0) or np.any(gs < 0):
            raise ValueError("traj_std and gain_std must be non-negative")
        sens = self.trajectory_sensitivity()
        with np.errstate(divide="ignore"):
            vt = np.where(sens > 0, (ts[:, None] / np.where(sens > 0, sens, 1.0)) ** 2, 0.0)
        return np.concatenate([vt.ravel(), np.repeat(gs**2, self.n_gain_basis)])

    def __repr__(self) -> str:
        return (f"Dmp(n_dofs={self.n_dofs}, n_basis={self.n_basis}, "
                f"n_gain_basis={self.n_gain_basis}, duration={self.duration}, dt={self.dt})")
