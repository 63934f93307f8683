import numpy as np
import pytest

from dsrl_drake.demos import load_lasa
from dsrl_drake.policy import GmrPolicy


@pytest.fixture(scope="session")
def nshape_demos():
    return load_lasa("NShape", demos=[0, 1, 2], n_samples=200)


@pytest.fixture(scope="session")
def nshape_policy(nshape_demos):
    return GmrPolicy.fit(nshape_demos, 4, seed=0)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
