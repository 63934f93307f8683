"""Common random numbers: the situation (e.g. gravel bed) schedule of a learning run.

With ``bed_mode: update`` every rollout of an update -- the nominal included -- runs in
the same ``k`` situations, so the reward weighting of PI² compares the rollouts' thetas
on equal terms (common random numbers), and the situations change from update to
update. :class:`SituationSchedule` draws them balanced: the updates are grouped into
epochs of ``n // k`` updates that each use ``(n // k) * k`` distinct situations of one
seeded permutation (``SeedSequence(seed, spawn_key=(SCHEDULE_KEY, epoch))``), so every
situation is used about equally often and no update repeats one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsrl_drake.core.checks import check_int

__all__ = ["SCHEDULE_KEY", "SituationSchedule"]

#: First spawn-key entry of the schedule's streams (apart from the noise and rollout keys).
SCHEDULE_KEY = 2**22


@dataclass(frozen=True)
class SituationSchedule:
    """Which ``per_update`` of ``n_situations`` situations update ``u`` of a run uses.

    Parameters
    ----------
    n_situations : int
        Situations to draw from (e.g. the training beds), >= 1.
    per_update : int
        Situations per update (every rollout of the update runs in all of them and the
        task averages its cost over them), ``1 <= per_update <= n_situations``.
    pool : tuple of int, optional
        The backend's situation indices to draw from (e.g. the training beds among all
        the scene's beds); default ``0 .. n_situations - 1``. Its length is
        ``n_situations``.
    """

    n_situations: int
    per_update: int = 1
    pool: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        check_int("n_situations", self.n_situations, minimum=1)
        check_int("per_update", self.per_update, minimum=1)
        if self.pool is not None:
            pool = tuple(check_int("pool entry", i, minimum=0) for i in self.pool)
            if len(pool) != self.n_situations or len(set(pool)) != len(pool):
                raise ValueError(f"pool must hold n_situations ({self.n_situations}) "
                                 f"distinct indices, got {list(self.pool)}")
            object.__setattr__(self, "pool", pool)
        if self.per_update > self.n_situations:
            raise ValueError(f"per_update ({self.per_update}) must be <= n_situations "
                             f"({self.n_situations})")

    def indices(self, seed: int, update: int) -> np.ndarray:
        """The situations of update ``update`` of the run with root seed ``seed``, (k,)."""
        check_int("update", update, minimum=0)
        k, n = self.per_update, self.n_situations
        m = n // k  # updates per epoch
        epoch, pos = divmod(int(update), m)
        rng = np.random.default_rng(np.random.SeedSequence(int(seed),
                                                           spawn_key=(SCHEDULE_KEY, epoch)))
        idx = rng.permutation(n)[pos * k:(pos + 1) * k].astype(np.int64)
        return idx if self.pool is None else np.asarray(self.pool, dtype=np.int64)[idx]

    def rows(self, seed: int, update: int, n_rollouts: int) -> np.ndarray:
        """``(n_rollouts, k)`` situation indices: every rollout in the update's situations."""
        return np.broadcast_to(self.indices(seed, update), (n_rollouts, self.per_update)).copy()
