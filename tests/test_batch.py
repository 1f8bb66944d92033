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
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 3), tight=st.booleans())
def test_batched_planner_equals_plan_fim_on_random_problems(seed, n, tight):
    """Random problems, tight distance limits included (where the fine joint grid and the
    least-violating rule decide): the batched planner picks plan_fim's headings exactly."""
    rng = np.random.default_rng(seed)
    lim = Limits(416.67, math.radians(40.0), 400.0, 1500.0) if tight else LIM
    reqs = [random_request(rng, n, lim, spread=500.0 if tight else 5000.0) for _ in range(8)]
    batch = BatchRequest(np.stack([r.positions for r in reqs]),
                         np.stack([r.headings for r in reqs]),
                         np.stack([r.estimate for r in reqs]),
                         np.stack([r.prior_information for r in reqs]), 3.0, 10.0, 3.0, lim)
    got = plan_fim_batch(batch)
    for r, h in zip(reqs, got):
        assert np.array_equal(h, plan_fim(r))
