import numpy as np
import pytest

from dsrl_drake.demos.demonstrations import LASA_SHAPES, Demonstrations, load_lasa


def _demo(n_demos=2, n=5, d=2):
    t = np.tile(np.linspace(0, 1, n), (n_demos, 1))
    x = np.random.default_rng(0).normal(size=(n_demos, n, d))
    return dict(positions=x, velocities=np.gradient(x, axis=1), times=t)


def test_valid_container_properties():
    d = Demonstrations(**_demo(3, 7, 2), units="m")
    assert (d.n_demos, d.n_samples, d.dim) == (3, 7, 2)
    np.testing.assert_allclose(d.goal, d.positions[:, -1].mean(0))
    c = d.centred()
    np.testing.assert_allclose(c.goal, 0.0, atol=1e-15)
    assert d.subset([2]).n_demos == 1
    with pytest.raises(ValueError, match="out of range"):
        d.subset([3])


@pytest.mark.parametrize("field, value, match", [
    ("velocities", np.zeros((2, 4, 2)), "does not match positions"),
    ("times", np.zeros((2, 4)), r"times shape"),
    ("positions", np.zeros((2, 5)), "3 dimensions"),
])
def test_shape_errors(field, value, match):
    kw = _demo()
    kw[field] = value
    with pytest.raises(ValueError, match=match):
        Demonstrations(**kw)


def test_nonfinite_names_demo_and_sample():
    kw = _demo()
    kw["positions"][1, 3, 0] = np.nan
    msg = r"positions contains non-finite values \(demo 1, sample 3\)"
    with pytest.raises(ValueError, match=msg):
        Demonstrations(**kw)


def test_monotonic_times_and_min_samples():
    kw = _demo()
    kw["times"][1, 2] = kw["times"][1, 1]
    with pytest.raises(ValueError, match="demo 1 are not strictly increasing"):
        Demonstrations(**kw)
    with pytest.raises(ValueError, match="at least 2 samples"):
        Demonstrations(np.zeros((2, 1, 2)), np.zeros((2, 1, 2)), np.zeros((2, 1)))


def test_stiffness_shape_checked():
    kw = _demo()
    with pytest.raises(ValueError, match="stiffness shape"):
        Demonstrations(**kw, stiffness=np.ones((2, 4, 1)))
    d = Demonstrations(**kw, stiffness=np.ones((2, 5, 1)))
    assert d.stiffness_dim == 1


def test_save_load_roundtrip(tmp_path):
    kw = _demo()
    d = Demonstrations(**kw, stiffness=np.full((2, 5, 2), 3.0), units="mm", name="x")
    p = d.save(tmp_path / "demos.npz")
    e = Demonstrations.load(p)
    for f in ("positions", "velocities", "times", "stiffness"):
        np.testing.assert_array_equal(getattr(d, f), getattr(e, f))
    assert (e.units, e.name) == ("mm", "x")
    with pytest.raises(FileNotFoundError, match="not found"):
        Demonstrations.load(tmp_path / "missing.npz")
    assert sorted(q.name for q in tmp_path.iterdir()) == ["demos.npz"]  # no temporary left


def test_load_names_a_truncated_or_foreign_file(tmp_path):
    p = Demonstrations(**_demo()).save(tmp_path / "demos.npz")
    p.write_bytes(p.read_bytes()[:-30])  # truncated: the zip directory is gone
    with pytest.raises(ValueError, match="demos.npz"):
        Demonstrations.load(p)
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(ValueError, match="other.npz is not a demonstrations file"):
        Demonstrations.load(tmp_path / "other.npz")


@pytest.mark.parametrize("shape", LASA_SHAPES)
def test_every_lasa_shape_loads_with_goal_at_origin(shape):
    d = load_lasa(shape)
    assert d.units == "mm" and d.dim == 2 and d.n_samples == 1000
    assert np.abs(d.positions[:, -1]).max() < 1.0  # mm
    assert 20 < np.abs(d.positions).max() < 80
    assert 2.0 < d.duration < 10.0


def test_lasa_subsample_scale_and_errors():
    d = load_lasa("NShape", demos=[0, 2], n_samples=50, scale=1e-3)
    full = load_lasa("NShape")
    assert d.positions.shape == (2, 50, 2) and d.units == "m"
    np.testing.assert_allclose(d.positions[1, 0], full.positions[2, 0] * 1e-3)
    np.testing.assert_allclose(d.positions[1, -1], full.positions[2, -1] * 1e-3)
    with pytest.raises(ValueError, match="unknown LASA shape 'Nshape'.*NShape"):
        load_lasa("Nshape")
    with pytest.raises(ValueError, match="out of range"):
        load_lasa("NShape", demos=[9])
    with pytest.raises(ValueError, match="n_samples"):
        load_lasa("NShape", n_samples=1)
