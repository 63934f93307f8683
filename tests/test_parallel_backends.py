"""Parallel backends: process pool and Ray == in-process, bit for bit; failures retried once.

Runs on the cheap point mass (Drake and numpy) and the kinematic reference
scenario. The failure paths use :mod:`support.flaky` (``tests/support/``: a backend
that kills its worker, raises or returns NaN on sentinel thetas). The Ray tests
skip only if Ray is missing outside CI (``CI=true``: they fail instead).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle

import numpy as np
import pytest
from support import flaky as T
from support.optional import require_ray, under_ci

from dsrl_drake.learning.costs import TrajectoryBatch
from dsrl_drake.plants.point_mass import HalfPlaneSpec, PointMassConfig, Situation
from dsrl_drake.policies.gmr import GmrPolicy
from dsrl_drake.rollouts.base import RolloutBackend
from dsrl_drake.rollouts.parallel import BackendSpec, ProcessPoolBackend
from dsrl_drake.scenarios.point_mass import build_point_mass_backend, point_mass_spec
from dsrl_drake.scenarios.reference_2d import reference_spec

N_ROLLOUTS = 7  # odd: uneven chunks
SEEDS = np.arange(100, 100 + N_ROLLOUTS)
SITUATIONS = [Situation("on"), Situation("off", half_plane_scale=0.0)]


def _fields(tb: TrajectoryBatch) -> dict:
    out = {"x": tb.x, "policy_states": tb.policy_states, "stiffness": tb.stiffness,
           "velocities": tb.velocities, "failed": tb.failed}
    out.update({f"extras.{k}": v for k, v in tb.extras.items()})
    return out


def assert_same(a: TrajectoryBatch, b: TrajectoryBatch, rows=None) -> None:
    """Bit-identical batches (optionally only ``rows``); NaN == NaN."""
    fa, fb = _fields(a), _fields(b)
    assert fa.keys() == fb.keys()
    assert a.dt == b.dt
    for k in fa:
        if fa[k] is None or fb[k] is None:
            assert fa[k] is None and fb[k] is None, k
            continue
        x, y = np.asarray(fa[k]), np.asarray(fb[k])
        if rows is not None:
            x, y = x[rows], y[rows]
        np.testing.assert_array_equal(x, y, err_msg=k)


# ------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def scen(nshape_demos, nshape_policy):
    pm_policy = GmrPolicy.fit(nshape_demos, 3, seed=0, default_stiffness=20.0)
    x0 = nshape_demos.positions[:, 0].mean(0)
    cfg = PointMassConfig(n_steps=60, s_min=5.0,
                          half_plane=HalfPlaneSpec(force=(0.0, 40.0), offset=-30.0))
    ref_starts = np.stack([x0, x0 + [3.0, -2.0]])
    specs = {
        "pm_drake": point_mass_spec(pm_policy, cfg, x0, SITUATIONS, kind="drake"),
        "pm_numpy": point_mass_spec(pm_policy, cfg, x0, SITUATIONS, kind="numpy"),
        "ref_drake": reference_spec(nshape_policy, ref_starts, 0.01, 80, kind="drake"),
        "ref_numpy": reference_spec(nshape_policy, ref_starts, 0.01, 80, kind="numpy"),
    }
    thetas = {}
    for name, spec in specs.items():
        th = np.random.default_rng(7).normal(size=(N_ROLLOUTS, spec.n_params)) * 0.02
        th[0] = 0.0
        th[4] = np.nan  # invalid: reported failed by every backend, not retried
        thetas[name] = th
    in_process = {k: s.build() for k, s in specs.items()}
    expected = {k: b.run(thetas[k], SEEDS) for k, b in in_process.items()}
    return dict(specs=specs, thetas=thetas, in_process=in_process, expected=expected)


@pytest.fixture(scope="module")
def pools(scen):
    made: dict = {}

    def get(name: str, n_workers: int) -> ProcessPoolBackend:
        if (name, n_workers) not in made:
            made[name, n_workers] = ProcessPoolBackend(scen["specs"][name], n_workers)
        return made[name, n_workers]

    yield get
    for pool in made.values():
        pool.close()


@pytest.fixture(scope="module")
def flaky(scen, tmp_path_factory):
    """Flaky Drake point mass: fresh specs, thetas with sentinels, an in-process twin."""
    inner = scen["specs"]["pm_drake"]
    spent = tmp_path_factory.mktemp("spent")  # markers exist: the *_ONCE sentinels behave
    for tag in ("die_once", "raise_once"):
        (spent / tag).touch()
    th = np.random.default_rng(3).normal(size=(8, inner.n_params)) * 0.02
    th[1, 0], th[3, 0], th[4, 0] = T.DIE, T.RAISE, T.DIVERGE
    th[5] = np.nan
    th[6, 0] = T.DIE_ONCE  # (RAISE_ONCE is tested alone: a neighbour's death would spend it)
    return dict(make_spec=lambda: T.flaky_spec(inner, tmp_path_factory.mktemp("once")),
                twin=T.flaky_spec(inner, spent).build(), thetas=th, seeds=np.arange(8) * 11,
                failed=[False, True, False, True, True, True, False, False])


def _expected(flaky, th, rows):
    """What the well-behaved rollouts ``rows`` of ``th`` give in-process."""
    return flaky["twin"].run(th[rows], flaky["seeds"][rows])


def _require_ray():
    return require_ray("the Ray backend test")


@pytest.fixture(scope="module")
def ray_flaky(flaky):
    """A RayBackend on the flaky point mass that starts (and owns) a local Ray instance."""
    ray = _require_ray()
    from dsrl_drake.rollouts.ray_backend import RayBackend

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    assert not ray.is_initialized()
    rb = RayBackend(flaky["make_spec"](), n_workers=2, cpus_per_worker=0.5,
                    init_kwargs=dict(log_to_driver=False), sys_path=[T.TESTS_DIR])
    yield rb
    rb.close()
    assert not ray.is_initialized()


# ----------------------------------------------------------------------- specs
@pytest.mark.parametrize("name", ["pm_drake", "pm_numpy", "ref_drake", "ref_numpy"])
def test_spec_round_trip(scen, name):
    spec = scen["specs"][name]
    back = pickle.loads(pickle.dumps(spec))
    assert back.factory_path == spec.factory_path and back.n_params == spec.n_params
    th = scen["thetas"][name]
    assert_same(back.build().run(th, SEEDS), scen["expected"][name])
    # the spec of an in-process backend rebuilds the same backend
    assert_same(scen["in_process"][name].worker_spec().build().run(th, SEEDS),
                scen["expected"][name])


def test_spec_accepts_strings_and_rejects_bad_factories(scen):
    spec = scen["specs"]["pm_numpy"]
    by_name = BackendSpec("dsrl_drake.scenarios.point_mass:build_point_mass_backend",
                          spec.kwargs)
    assert by_name.resolve() is build_point_mass_backend
    assert_same(by_name.build().run(scen["thetas"]["pm_numpy"]),
                scen["in_process"]["pm_numpy"].run(scen["thetas"]["pm_numpy"]))
    with pytest.raises(ValueError, match="top-level"):
        BackendSpec(lambda: None)
    with pytest.raises(ValueError, match="factory must be .package.module:attr."):
        BackendSpec("no_colon")
    with pytest.raises(ImportError, match="no attribute"):
        BackendSpec("dsrl_drake.rollouts.parallel:nope").resolve()
    with pytest.raises(ValueError, match="n_params"):
        BackendSpec(spec.factory, spec.kwargs, n_params=spec.n_params + 1).build()


# ------------------------------------------------------------- process pool
@pytest.mark.parametrize("name,n_workers", [("pm_drake", 1), ("pm_drake", 2),
                                            ("ref_drake", 1), ("ref_drake", 2),
                                            ("pm_numpy", 2), ("ref_numpy", 2)])
def test_pool_is_bit_identical_to_in_process(scen, pools, name, n_workers):
    pool = pools(name, n_workers)
    tb = pool.run(scen["thetas"][name], SEEDS)
    assert_same(tb, scen["expected"][name])
    assert tb.failed.tolist() == [False] * 4 + [True] + [False] * 2
    assert pool.last_stats.retried == 0 and pool.last_stats.failed == 1  # the NaN theta


@pytest.mark.parametrize("name", ["pm_drake", "ref_numpy"])
def test_pool_results_do_not_depend_on_chunking(scen, pools, name):
    pool = pools(name, 2)
    expected = scen["expected"][name]
    for chunk in (1, 3, 100):
        pool.chunk = chunk
        assert len(pool.chunks(N_ROLLOUTS)) == -(-N_ROLLOUTS // chunk)
        assert_same(pool.run(scen["thetas"][name], SEEDS), expected)
    pool.chunk = None
    # a sub-batch, in another order, gives the same rollouts
    order = [5, 2, 0]
    assert_same(pool.run(scen["thetas"][name][order], SEEDS[order]),
                scen["in_process"][name].run(scen["thetas"][name][order], SEEDS[order]))


def test_pool_reports_progress_per_chunk_and_not_for_retries(scen, pools):
    """on_progress(done, total) after each first-round chunk: increasing, ending at N;
    results unchanged by the hook."""
    pool = pools("ref_numpy", 2)
    calls = []
    pool.on_progress = lambda done, total: calls.append((done, total))
    pool.chunk = 2
    try:
        tb = pool.run(scen["thetas"]["ref_numpy"], SEEDS)
    finally:
        pool.chunk, pool.on_progress = None, None
    assert_same(tb, scen["expected"]["ref_numpy"])
    n_chunks = -(-N_ROLLOUTS // 2)
    assert [t for _, t in calls] == [N_ROLLOUTS] * n_chunks
    done = [d for d, _ in calls]
    assert done == sorted(done) and done[-1] == N_ROLLOUTS and done[0] == 2


@pytest.mark.parametrize("name", ["pm_drake", "pm_numpy", "ref_drake", "ref_numpy"])
def test_situations_pick_one_situation_per_rollout_and_travel_to_the_pool(scen, pools, name):
    """``run(thetas, seeds, situations)``: rollout r runs in situation situations[r] only
    (S = 1), the same numbers as that situation of the full run; a pool passes them on."""
    backend, th, full = scen["in_process"][name], scen["thetas"][name], scen["expected"][name]
    S = full.x.shape[1]
    pick = np.arange(N_ROLLOUTS) % S
    tb = backend.run(th, SEEDS, pick)
    assert tb.x.shape == (N_ROLLOUTS, 1) + full.x.shape[2:]
    assert tb.failed.tolist() == full.failed.tolist()
    rows = np.arange(N_ROLLOUTS)
    expected = full.x[rows, pick][:, None]
    if name.endswith("drake"):  # one simulation per (rollout, situation): bit for bit
        np.testing.assert_array_equal(tb.x, expected)
    else:  # vectorized over other batch shapes: to round-off
        np.testing.assert_allclose(tb.x, expected, rtol=0, atol=1e-12)
    if name == "pm_drake":
        np.testing.assert_array_equal(tb.stiffness, full.stiffness[rows, pick][:, None])
        np.testing.assert_array_equal(tb.extras["actuation"],
                                      full.extras["actuation"][rows, pick][:, None])
    assert_same(pools(name, 2).run(th, SEEDS, pick), tb)
    with pytest.raises(ValueError, match="situation"):
        backend.run(th, SEEDS, np.full(N_ROLLOUTS, S))
    with pytest.raises(ValueError, match="situation"):
        backend.run(th, SEEDS, pick[:2])


def test_drake_backends_record_why_a_rollout_failed(scen):
    """The one failure policy (``rollouts.runner.run_each``): failed, NaN, reason kept."""
    for name in ("pm_drake", "ref_drake"):
        backend = scen["in_process"][name]
        tb = backend.run(scen["thetas"][name], SEEDS)
        assert backend.last_reasons == {4: "non-finite theta"}
        assert np.all(np.isnan(tb.x[4])) and not np.any(np.isnan(tb.x[[0, 1, 2, 3, 5, 6]]))


def test_pool_checks_inputs_before_starting(scen):
    pool = ProcessPoolBackend(scen["specs"]["pm_numpy"], 2)
    assert isinstance(pool, RolloutBackend) and pool.n_params == scen["specs"]["pm_numpy"].n_params
    with pytest.raises(ValueError, match="thetas"):
        pool.run(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="seeds"):
        pool.run(scen["thetas"]["pm_numpy"], SEEDS[:2])
    with pytest.raises(TypeError, match="seeds"):
        pool.run(scen["thetas"]["pm_numpy"], SEEDS + 0.5)
    with pytest.raises(ValueError, match="fork"):
        ProcessPoolBackend(scen["specs"]["pm_numpy"], start_method="fork")
    assert pool.worker_pids == []  # nothing was started
    pool.close()
    with pytest.raises(RuntimeError, match="closed"):
        pool.run(scen["thetas"]["pm_numpy"])


def test_pool_exception_and_nonfinite_state_are_failed_after_one_retry(flaky):
    th, seeds = flaky["thetas"].copy(), flaky["seeds"]
    th[1, 0], th[6, 0], th[7, 0] = 0.01, 0.02, T.RAISE_ONCE  # no worker death here
    with ProcessPoolBackend(flaky["make_spec"](), 2, chunk=3) as pool:
        tb = pool.run(th, seeds)
        st = pool.last_stats
    assert tb.failed.tolist() == [False, False, False, True, True, True, False, False]
    good = [0, 1, 2, 5, 6, 7]  # 5: NaN theta, failed by the backend itself
    assert_same(_subset(tb, good), _expected(flaky, th, good))
    assert np.isnan(tb.x[[3, 4]]).all() and np.isnan(tb.stiffness[3]).all()
    # chunks [3, 4, 5] (RAISE) and [6, 7] (RAISE_ONCE) raised: their rollouts are retried
    # alone; RAISE raises again, DIVERGE is non-finite again, RAISE_ONCE recovers
    assert (st.retried, st.recovered, st.failed, st.errors, st.worker_deaths) == (5, 2, 3, 3, 0)
    assert any("theta[0] == RAISE" in m for m in st.messages)


def test_pool_worker_death_is_retried_then_failed_and_the_next_run_works(flaky, scen):
    th, seeds = flaky["thetas"], flaky["seeds"]
    with ProcessPoolBackend(flaky["make_spec"](), 2, chunk=2) as pool:
        tb = pool.run(th, seeds)
        st = pool.last_stats
        assert tb.failed.tolist() == flaky["failed"]
        good = [0, 2, 5, 6, 7]
        assert_same(_subset(tb, good), _expected(flaky, th, good))
        assert np.isnan(tb.x[[1, 3, 4, 5]]).all() and np.isnan(tb.stiffness[[1, 3]]).all()
        assert st.failed == 4 and st.worker_deaths >= 2 and st.restarts >= 1
        assert st.retried >= 4 and st.recovered >= 1  # DIE_ONCE recovers
        # the pool recovers: a clean run on a fresh pool
        th2 = scen["thetas"]["pm_drake"]
        assert_same(pool.run(th2, SEEDS), flaky["twin"].run(th2, SEEDS))
        assert pool.last_stats.retried == 0 and pool.stats.runs == 2
        pids = pool.started_pids
        assert len(pids) >= 2 + st.restarts  # the dead pools' workers were replaced
    _assert_reaped(pids)


def test_pool_build_error_is_raised_not_retried():
    spec = BackendSpec(T.build_broken_backend, n_params=3)
    with ProcessPoolBackend(spec, 1) as pool:
        with pytest.raises(RuntimeError, match="cannot be built"):
            pool.run(np.zeros((2, 3)))
        assert pool.stats.retried == 0


def test_close_joins_every_worker(scen):
    pool = ProcessPoolBackend(scen["specs"]["ref_numpy"], 2)
    infos = pool.start()
    assert all(i["n_params"] == scen["specs"]["ref_numpy"].n_params for i in infos)
    pids = pool.started_pids
    assert len(pids) == 2 and pool.worker_pids == pids
    pool.close()
    pool.close()  # idempotent
    assert pool.worker_pids == []
    _assert_reaped(pids)


def _subset(tb: TrajectoryBatch, rows) -> TrajectoryBatch:
    return TrajectoryBatch(x=tb.x[rows], dt=tb.dt, policy_states=tb.policy_states[rows],
                           stiffness=None if tb.stiffness is None else tb.stiffness[rows],
                           velocities=None if tb.velocities is None else tb.velocities[rows],
                           extras={k: v[rows] for k, v in tb.extras.items()},
                           failed=tb.failed[rows])


def _assert_reaped(pids) -> None:
    """None of ``pids`` is left, not even as a zombie (which still answers kill(pid, 0))."""
    assert not {p.pid for p in mp.active_children()} & set(pids)
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


# ------------------------------------------------------------------------ Ray
def test_ray_is_bit_identical_to_pool_and_in_process(ray_flaky, flaky, scen, pools):
    th = scen["thetas"]["pm_drake"]
    expected = flaky["twin"].run(th, SEEDS)
    for chunk in (None, 1):
        ray_flaky.chunk = chunk
        assert_same(ray_flaky.run(th, SEEDS), expected)
    ray_flaky.chunk = None
    # and equal to the pool / in-process Drake point mass (without the seed extras)
    tb = ray_flaky.run(th, SEEDS)
    del tb.extras["seed_noise"]
    assert_same(tb, scen["expected"]["pm_drake"])
    assert_same(tb, pools("pm_drake", 2).run(th, SEEDS))


def test_ray_worker_death_and_exception_are_retried_then_failed(ray_flaky, flaky, scen):
    th, seeds = flaky["thetas"], flaky["seeds"]
    ray_flaky.chunk = 2
    tb = ray_flaky.run(th, seeds)
    st = ray_flaky.last_stats
    ray_flaky.chunk = None
    assert tb.failed.tolist() == flaky["failed"]
    good = [0, 2, 5, 6, 7]
    assert_same(_subset(tb, good), _expected(flaky, th, good))
    assert np.isnan(tb.x[[1, 3, 4, 5]]).all()
    assert st.failed == 4 and st.worker_deaths == st.restarts == 3  # DIE twice, DIE_ONCE
    assert st.retried >= 4 and st.recovered >= 1
    th2 = scen["thetas"]["pm_drake"]
    assert_same(ray_flaky.run(th2, SEEDS), flaky["twin"].run(th2, SEEDS))
    assert ray_flaky.last_stats.retried == 0


def test_ray_reference_scenario_on_a_shared_instance(ray_flaky, scen):
    import ray

    from dsrl_drake.rollouts.ray_backend import RayBackend

    with RayBackend(scen["specs"]["ref_drake"], n_workers=2, cpus_per_worker=0.5) as rb:
        assert_same(rb.run(scen["thetas"]["ref_drake"], SEEDS), scen["expected"]["ref_drake"])
    assert ray.is_initialized()  # it joined the fixture's instance: closing leaves it up


def test_ray_actors_preload_the_allocator_like_the_pool(ray_flaky, scen):
    """preload='jemalloc' maps jemalloc into each actor (runtime_env LD_PRELOAD);
    preload=None leaves the default allocator; the rollouts are the same."""
    from dsrl_drake.rollouts.parallel import find_allocator
    from dsrl_drake.rollouts.ray_backend import RayBackend

    lib = find_allocator("jemalloc")
    if lib is None:
        msg = "libjemalloc2 not installed (.ci/install_system.sh installs it)"
        if under_ci():
            pytest.fail(f"CI=true: {msg}")
        pytest.skip(msg)
    th = scen["thetas"]["ref_numpy"]
    for preload, want in (("jemalloc", lib), (None, None)):
        with RayBackend(scen["specs"]["ref_numpy"], n_workers=1, cpus_per_worker=0.5,
                        preload=preload) as rb:
            assert rb.preload == want
            assert_same(rb.run(th, SEEDS), scen["expected"]["ref_numpy"])
            infos = [i for i in rb.actor_infos if i is not None]
            assert infos and all(i["allocator"] == want for i in infos)


def test_ray_missing_gives_an_install_hint(monkeypatch):
    import builtins

    from dsrl_drake.rollouts import ray_backend

    real_import = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray" or name.startswith("ray."):
            raise ImportError("No module named 'ray'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(ImportError, match=r"dsrl-drake\[ray\]"):
        ray_backend.import_ray()
