"""The batched Monte Carlo path equals one mission at a time, bit for bit."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from fusion.batch import BatchRequest, plan_fim_batch
from fusion.metrics import per_step_stats
from fusion.planners.base import Limits
from fusion.planners.fim_planner import plan_fim
from swarm.sim.batch import batch_supported, run_missions
from swarm.kernel.scenario import Scenario, with_overrides
from swarm.sim.mission import run_mission
from swarm.sim.montecarlo import monte_carlo
from tests.test_planners import LIM, random_request


@pytest.mark.parametrize("uavs", [1, 2, 3])
def test_batched_missions_equal_single_runs_bit_for_bit(uavs):
    sc = with_overrides(Scenario(), uavs=uavs, steps=40, seed=100 * uavs)
    seeds = range(sc.run.seed, sc.run.seed + 6)
    batched = run_missions(sc, seeds, keep_positions=True)
    for b, seed in zip(batched, seeds):
        single = run_mission(sc, "grid", "fim", seed)
        assert b.seed == seed
        assert b.trace() == single.trace()  # estimates, P and UAV positions, every step
        assert np.array_equal(b.pcrlb_trace, single.pcrlb_trace)
        assert np.array_equal(b.nees, single.nees)
        assert b.clipped == single.clipped
    loop = [run_mission(sc, "grid", "fim", s, keep_positions=False) for s in seeds]
    assert per_step_stats(batched) == per_step_stats(loop)


def test_monte_carlo_takes_the_batched_path_and_keeps_seed_order():
    sc = with_overrides(Scenario(), uavs=3, steps=12, seed=7)
    assert batch_supported(sc, "grid", "fim")
    assert not batch_supported(sc, "ekf", "fim") and not batch_supported(sc, "grid", "straight")
    assert not batch_supported(with_overrides(sc, uavs=5), "grid", "fim")
    done = []
    fast = monte_carlo(sc, "grid", "fim", 9, workers=2, progress=done.append)
    assert [r.seed for r in fast] == list(range(7, 16))
    assert done[-1] == 9 and done == sorted(done)
    slow = [run_mission(sc, "grid", "fim", s, keep_positions=False) for s in range(7, 16)]
    assert per_step_stats(fast) == per_step_stats(slow)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 3), tight=st.booleans(),
       fused=st.booleans())
def test_batched_planner_equals_plan_fim_on_random_problems(seed, n, tight, fused):
    """Random problems, tight distance limits included (where the fine joint grid and the
    least-violating rule decide): the batched planner picks plan_fim's headings exactly, in
    one compiled call (fused) or stage by stage on numpy's candidates (where the compiled
    ones would differ)."""
    from unittest import mock

    from fusion import batch_kernels

    rng = np.random.default_rng(seed)
    lim = Limits(416.67, math.radians(40.0), 400.0, 1500.0) if tight else LIM
    reqs = [random_request(rng, n, lim, spread=500.0 if tight else 5000.0) for _ in range(8)]
    batch = BatchRequest(np.stack([r.positions for r in reqs]),
                         np.stack([r.headings for r in reqs]),
                         np.stack([r.estimate for r in reqs]),
                         np.stack([r.prior_information for r in reqs]), 3.0, 10.0, 3.0, lim)
    with mock.patch.object(batch_kernels, "exact", batch_kernels.exact if fused else
                           (lambda: False)):
        got = plan_fim_batch(batch)
    for r, h in zip(reqs, got):
        assert np.array_equal(h, plan_fim(r))


# -- the compiled kernels repeat numpy's floats ---------------------------------------------
def _bits(a):
    return np.asarray(a).view(np.uint32 if np.asarray(a).dtype == np.float32 else np.uint64)


def _needs_exact_grid():
    from fusion.estimators import grid_compiled

    if not grid_compiled.exact():
        pytest.skip("this machine's float32 log10 / exp are not glibc's: the batch uses numpy")
    return grid_compiled


def _c_library(name: str):
    """The C library's own float32 log10 or float64 exp, element by element (numba calls
    libm's function for a scalar): what the replicas repeat, whatever numpy uses."""
    from numba import njit

    fn = np.log10 if name == "log10f" else np.exp

    @njit
    def each(x, out):
        for i in range(x.size):
            out[i] = fn(x[i])

    def call(x):
        out = np.empty_like(x)
        each(x, out)
        return out
    return call


def test_log10f_replica_is_numpys_float32_log10():
    """Two whole binades, a stride through every positive normal float32, the cases where
    log10f_from_one applies (x >= 1): numpy's bits where numpy's float32 log10 is the C
    library's, else the C library's own (0 mismatches over every positive float32 were found
    once, in ~40 s; this is the quick form)."""
    from fusion.estimators import grid_compiled as g

    reference = np.log10 if g.exact() else _c_library("log10f")
    whole = np.concatenate([np.arange(0x3f800000, 0x40000000, dtype=np.uint32),
                            np.arange(0x49800000, 0x4a000000, dtype=np.uint32)])
    stride = np.arange(0x00800000, 0x7f800000, 997, dtype=np.uint32)
    for bits in (whole, stride):
        x = bits.view(np.float32)
        for from_one in (False, True):
            v = x[x >= 1.0] if from_one else x
            out = np.empty_like(v)
            g.log10f_array(v, out, from_one)
            assert np.array_equal(_bits(out), _bits(reference(v))), from_one


def test_exp_replica_is_numpys_exp_on_a_posteriors_log_weights():
    """A million log-weights over glibc's paths: its table range (-512, -2^-54], the tiny
    (1 + d: the best cell), below -512 (the library's call), -inf: numpy's exp where it is
    the C library's, else the C library's own."""
    from fusion.estimators import grid_compiled as g

    reference = np.exp if g.exact() else _c_library("exp")
    rng = np.random.default_rng(6)
    d = np.concatenate([[0.0, -0.0, -np.inf, -5e-324, -2.0 ** -54, -511.9999999],
                        -np.geomspace(1e-300, 1100.0, 10000), rng.uniform(-1100.0, 0.0, 1 << 20),
                        -rng.exponential(50.0, 1 << 18)])[None, :]
    shifted = d - np.max(d, axis=-1, keepdims=True)
    want = reference(shifted.ravel()).reshape(shifted.shape)
    assert np.array_equal(_bits(g.posterior_weights(d)), _bits(want))


@pytest.mark.parametrize("d0_m", [10.0, 0.5])
def test_compiled_loglik_equals_numpy_on_random_grids(d0_m):
    """-inf rows and cells (the disc), samples on a cell centre (clamped at d0), histories
    of 1 to 300 samples (several float32 chunks), d0 above and below 1 m."""
    from fusion.estimators.grid import add_grid_loglik
    from swarm.kernel.scenario import Channel

    g = _needs_exact_grid()
    ch = Channel(d0_m=d0_m)
    rng = np.random.default_rng(int(d0_m * 10))
    for trial in range(25):
        m = int(rng.integers(1, 300))
        scale = rng.uniform(0.01, 1.0) * (7000.0 if d0_m > 1 else 50.0)
        xs = rng.uniform(-1, 1) * scale + np.linspace(-scale, scale, 64)
        ys = rng.uniform(-1, 1) * scale + np.linspace(-scale, scale, 64)
        pos = rng.uniform(-2 * scale, 2 * scale, (m, 2))
        pos[0] = (xs[int(rng.integers(64))], ys[int(rng.integers(64))])
        rss = rng.uniform(-100.0, 20.0, m)
        d2 = (ys[:, None] ** 2 + xs[None, :] ** 2).ravel()
        prior = np.where(d2 <= rng.uniform(0.3, 1.5) * scale ** 2, 0.0, -np.inf)
        want, got = prior.copy(), prior.copy()
        add_grid_loglik(want, xs, ys, pos, rss, ch)
        g.add_grid_loglik_compiled(got, xs, ys, pos, rss, ch)
        assert np.array_equal(_bits(got), _bits(want)), trial
        runs_want = np.stack([want, want])
        runs_got = np.stack([prior, prior])
        g.add_grid_loglik_runs(runs_got, np.stack([xs, xs]), np.stack([ys, ys]),
                               np.stack([pos, pos]), np.stack([rss, rss]), ch)
        assert np.array_equal(_bits(runs_got), _bits(runs_want))


def test_compiled_weights_and_zoom_test_equal_numpys(monkeypatch):
    from fusion.batch import GridBatch
    from swarm.kernel.scenario import Area, Channel

    g = _needs_exact_grid()
    rng = np.random.default_rng(3)
    logp = -rng.exponential(200.0, (40, 64 * 64))
    logp[:, :300] = -np.inf
    logp[5, :] = -rng.uniform(0.0, 2.0, 64 * 64)  # support everywhere: no zoom
    logp[7, :] = -1e4
    logp[7, 64 * 20 + 30] = -5.0  # one cell: zooms
    want = np.exp(logp - np.max(logp, axis=-1, keepdims=True))
    assert np.array_equal(_bits(g.posterior_weights(logp)), _bits(want))
    compiled = GridBatch(Channel(), Area(), 40)
    monkeypatch.setattr(g, "exact", lambda: False)
    plain = GridBatch(Channel(), Area(), 40)
    assert compiled.compiled and not plain.compiled
    compiled.logp[:], plain.logp[:] = logp, logp
    zooming = plain.zooming()
    assert np.array_equal(compiled.zooming(), zooming)
    assert not zooming[5] and zooming[7]


def test_compiled_candidates_equal_numpys(monkeypatch):
    from fusion import batch_kernels

    if not batch_kernels.exact():
        pytest.skip("this machine's cos / sin are not the C library's: the batch uses numpy")
    rng = np.random.default_rng(4)
    reqs = [random_request(rng, 3) for _ in range(6)]
    req = BatchRequest(np.stack([r.positions for r in reqs]),
                       np.stack([r.headings for r in reqs]),
                       np.stack([r.estimate for r in reqs]),
                       np.stack([r.prior_information for r in reqs]), 3.0, 10.0, 3.0, LIM)
    req.estimate[0] = req.positions[0, 1] + LIM.step_m * np.array([1.0, 0.0])  # inside d0
    heads = req.headings[:, :, None] + rng.uniform(-40.0, 40.0, (6, 3, 50))
    heads[0, 1, 0] = req.headings[0, 1] - req.headings[0, 1]  # reaches the estimate
    got = req.candidates(heads)
    monkeypatch.setattr(batch_kernels, "exact", lambda: False)  # numpy, as where they differ
    want = req.candidates(heads)
    for a, b in zip((*got[0], *got[1]), (*want[0], *want[1])):
        assert np.array_equal(_bits(a), _bits(b))


def test_compiled_kinematics_equal_follow():
    """Feasible commands, turns past the limit, waypoints off the heading."""
    from agents.kinematics import follow
    from agents.kinematics_compiled import CLIPPED, UNDECIDED, follow_all

    rng = np.random.default_rng(5)
    pos = rng.uniform(-5000.0, 5000.0, (50, 3, 2))
    head = rng.uniform(-20.0, 20.0, (50, 3))
    cmd = head + rng.uniform(-1.5, 1.5, (50, 3)) * LIM.max_turn_rad
    wp = pos + LIM.step_m * np.stack([np.cos(cmd), np.sin(cmd)], axis=-1)
    wp[::4] += rng.uniform(-1.0, 1.0, wp[::4].shape)
    new_pos, new_head, outcome = pos.copy(), head.copy(), np.empty((50, 3), np.int8)
    follow_all(new_pos, new_head, wp, cmd, LIM.step_m, LIM.max_turn_rad, outcome)
    assert not np.any(outcome == UNDECIDED) and np.any(outcome == CLIPPED)
    for r in range(50):
        for a in range(3):
            p, h, problem = follow(tuple(pos[r, a]), float(head[r, a]), tuple(wp[r, a]),
                                   float(cmd[r, a]), LIM.step_m, LIM.max_turn_rad)
            assert (tuple(new_pos[r, a]), new_head[r, a]) == (p, h)
            assert (outcome[r, a] == CLIPPED) == (problem is not None)


def test_batched_missions_equal_single_runs_where_the_kernels_would_differ(monkeypatch):
    """A machine whose log10 / exp / cos are not glibc's runs the batch on numpy: still the
    single runs' floats."""
    from fusion import batch_kernels
    from fusion.estimators import grid_compiled

    monkeypatch.setattr(grid_compiled, "exact", lambda: False)
    monkeypatch.setattr(batch_kernels, "exact", lambda: False)
    sc = with_overrides(Scenario(), uavs=3, steps=25, seed=5)
    for b, seed in zip(run_missions(sc, [5, 6, 7], keep_positions=True), [5, 6, 7]):
        assert b.trace() == run_mission(sc, "grid", "fim", seed).trace()


def test_a_large_swarm_fuses_with_the_compiled_loglik_and_numpys_floats(monkeypatch):
    """From COMPILED_FROM UAVs the grid adds its log-likelihood compiled: ``grid_compiled``'s
    where its kernels give numpy's bits on this machine, else ``grid_hybrid``'s (a numpy with
    AVX-512 has exp and log10 of its own): either way the same mission, estimates, P and
    positions every step, as with numpy's (a hundred samples a step: two float32 chunks a
    cell, and zooms rebuilt from the whole history)."""
    from fusion.estimators import builtin, grid_compiled, grid_hybrid

    chosen = (grid_compiled, "add_grid_loglik_compiled") if grid_compiled.exact() else (
        grid_hybrid, "add_grid_loglik_hybrid")
    assert grid_compiled.exact() or grid_hybrid.exact()  # (numpy's own log10: always exact)
    calls = []
    kernel = getattr(*chosen)
    monkeypatch.setattr(*chosen, lambda *a: calls.append(1) or kernel(*a))
    sc = with_overrides(Scenario(), uavs=builtin.COMPILED_FROM, steps=6, seed=3)
    compiled = run_mission(sc, "grid", "fim", 3)
    assert len(calls) >= 6  # (every step's update, and the rebuilds of its zooms)
    monkeypatch.setattr(builtin, "COMPILED_FROM", 10**9)
    calls.clear()
    assert compiled.trace() == run_mission(sc, "grid", "fim", 3).trace()
    assert not calls


@pytest.mark.parametrize("samples", [0, 1, 63, 64, 65, 200])
def test_the_hybrid_loglik_is_numpys_bits(samples):
    """numpy's log10 between two compiled passes: grid_loglik's floats for any number of
    samples (chunks of 64), samples on cell centres (clamped at d0), rows already -inf (left
    so), on a grid that is not square in metres."""
    from fusion.estimators.grid import add_grid_loglik
    from fusion.estimators.grid_hybrid import add_grid_loglik_hybrid
    from swarm.kernel.scenario import Channel

    rng = np.random.default_rng(samples)
    ch = Channel()
    xs, ys = np.linspace(-1500.0, 4500.0, 48), np.linspace(-800.0, 2200.0, 48)
    pos = rng.uniform(-6000.0, 6000.0, (samples, 2))
    on_centres = [(xs[2], ys[7]), (xs[40], ys[0]), (xs[11], ys[11])][:samples]
    pos[:len(on_centres)] = np.reshape(on_centres, (-1, 2))
    rss = rng.uniform(-95.0, -15.0, samples)
    prior = rng.normal(0.0, 3.0, 48 * 48)
    prior[:48 * 5] = -np.inf  # (a zoomed grid's rows outside the disc)
    prior[-48 * 2:] = -np.inf
    want, got = prior.copy(), prior.copy()
    add_grid_loglik(want, xs, ys, pos, rss, ch)
    add_grid_loglik_hybrid(got, xs, ys, pos, rss, ch)
    assert np.array_equal(got.view(np.int64), want.view(np.int64))