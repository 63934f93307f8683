"""The common-random-numbers situation schedule (dsrl_drake.rollouts.schedule)."""

import numpy as np
import pytest

from dsrl_drake.rollouts import SituationSchedule


def test_balanced_distinct_and_seeded():
    s = SituationSchedule(8, 1)
    first = [int(s.indices(0, u)[0]) for u in range(8)]
    assert sorted(first) == list(range(8))                 # one epoch: every bed once
    second = [int(s.indices(0, u)[0]) for u in range(8, 16)]
    assert sorted(second) == list(range(8)) and second != first   # a new permutation
    assert [int(s.indices(0, u)[0]) for u in range(8)] == first   # deterministic
    assert [int(s.indices(1, u)[0]) for u in range(8)] != first   # seeded
    k3 = SituationSchedule(8, 3)   # 2 updates per epoch, 6 distinct beds per epoch
    a, b = k3.indices(5, 0), k3.indices(5, 1)
    assert len(set(a.tolist()) | set(b.tolist())) == 6
    assert k3.rows(5, 0, 4).shape == (4, 3)
    np.testing.assert_array_equal(k3.rows(5, 0, 4)[2], a)


def test_counts_over_many_updates_are_even():
    s = SituationSchedule(5, 2)            # epochs of 2 updates use 4 of the 5 beds
    counts = np.bincount(np.concatenate([s.indices(7, u) for u in range(200)]), minlength=5)
    assert counts.sum() == 400 and counts.min() >= 60 and counts.max() <= 100


@pytest.mark.parametrize("args, match", [((3, 4), "<= n_situations"), ((0, 1), ">= 1"),
                                         ((3, 0), ">= 1")])
def test_bad_schedule(args, match):
    with pytest.raises(ValueError, match=match):
        SituationSchedule(*args)


def test_pool_maps_to_the_backend_indices():
    s = SituationSchedule(3, 1, pool=(8, 2, 5))
    got = sorted(int(s.indices(4, u)[0]) for u in range(3))
    assert got == [2, 5, 8]
    with pytest.raises(ValueError, match="distinct"):
        SituationSchedule(2, 1, pool=(1, 1))
