import os

import numpy as np
import pytest

from dsrl_drake.demos.demonstrations import load_lasa
from dsrl_drake.policies.gmr import GmrPolicy
from dsrl_drake.viz import meshcat_viz as viz

#: CI=true turns a missing browser into a failure instead of a skip.
IN_CI = os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")
CHROMIUM = viz.find_chromium()


@pytest.fixture(scope="session")
def nshape_demos():
    return load_lasa("NShape", demos=[0, 1, 2], n_samples=200)


@pytest.fixture(scope="session")
def nshape_policy(nshape_demos):
    return GmrPolicy.fit(nshape_demos, 4, seed=0)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def browser():
    if CHROMIUM is None:
        msg = "chromium not found (run .ci/install_chromium.sh or set DSRL_CHROMIUM)"
        if IN_CI:
            pytest.fail(f"CI=true: {msg}")
        pytest.skip(msg)
    with viz.HeadlessChromium(CHROMIUM) as b:
        yield b
