import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from fusion.planners.base import Limits, PlanRequest, next_positions, wrap_angle
from fusion.planners.constraints import total_violation
from fusion.planners.fim_planner import plan_fim
from fusion.planners.joint import plan_exhaustive
from fusion.planners.objective import FimObjective
from fusion.registry import make_planner

LIM = Limits(416.67, math.radians(40.0), 100.0, 20000.0)


def random_request(rng, n, limits=LIM, spread=5000.0):
    pos = rng.uniform(-spread, spread, (n, 2))
    head = rng.uniform(-np.pi, np.pi, n)
    est = rng.uniform(-6000, 6000, 2)
    sd = rng.uniform(20, 3000, 2)
    rot = rng.uniform(0, np.pi)
    c, s = np.cos(rot), np.sin(rot)
    Rm = np.array([[c, -s], [s, c]])
    P = Rm @ np.diag(sd ** 2) @ Rm.T
    return PlanRequest(pos, head, est, np.linalg.inv(P), 3.0, 10.0, 3.0, limits, seed=1, step=3,
                       ids=tuple(range(1, n + 1)))


@pytest.mark.parametrize("n", [1, 2, 3])
def test_fim_planner_within_0p1_percent_of_exhaustive_grid(n):
    rng = np.random.default_rng(100 + n)
    for _ in range(40):
        req = random_request(rng, n)
        obj = FimObjective(req)
        chosen = plan_fim(req)
        best = plan_exhaustive(req, step_deg=1.0)
        assert total_violation(next_positions(req.positions, chosen, req.limits.step_m), LIM) <= \
            total_violation(next_positions(req.positions, best, req.limits.step_m), LIM) + 1e-6
        assert obj.det(chosen) >= 0.999 * obj.det(best)


def test_fim_planner_under_tight_distance_limits_matches_exhaustive_feasibility():
    lim = Limits(416.67, math.radians(40.0), 400.0, 1500.0)
    rng = np.random.default_rng(7)
    for _ in range(40):
        req = random_request(rng, 3, lim, spread=500.0)
        chosen = plan_fim(req)
        best = plan_exhaustive(req, step_deg=1.0)
        v_c = total_violation(next_positions(req.positions, chosen, lim.step_m), lim)
        v_b = total_violation(next_positions(req.positions, best, lim.step_m), lim)
        assert v_c <= v_b + 1e-6


def _exhaustive_min_violation(req):
    """Least distance violation any 1-degree joint heading set can reach (N <= 3)."""
    h = plan_exhaustive(req, step_deg=1.0)
    return total_violation(next_positions(req.positions, h, req.limits.step_m), req.limits)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 6),
       planner=st.sampled_from(["fim", "straight", "circle", "random"]),
       r_min=st.floats(50, 400), r_max=st.floats(1500, 6000), paper_limits=st.booleans())
def test_constraints_never_violated_over_long_random_runs(seed, n, planner, r_min, r_max,
                                                          paper_limits):
    """Speed and turn limits hold always. Distances: with the paper's loose limits they
    hold at every step from a feasible start; with tight ones, a myopic planner can be
    cornered (no heading set complies), and then (N <= 3) it reaches the least violation
    any joint heading set on the 1-degree grid could."""
    if paper_limits:
        r_min, r_max = 100.0, 20000.0
    lim = Limits(416.67, math.radians(40.0), r_min, r_max)
    rng = np.random.default_rng(seed)
    gap = min(max(2 * r_min, 500.0), r_max / max(n - 1, 1))
    pos = np.array([[i * gap, 0.0] for i in range(n)]) + rng.uniform(-1e4, 1e4, 2)
    head = np.full(n, rng.uniform(-np.pi, np.pi))
    plan = make_planner(planner, None, seed).plan
    est = rng.uniform(-1e4, 1e4, 2)
    for k in range(60):
        req = PlanRequest(pos, head, est, np.eye(2) * 1e-6, 3.0, 10.0, 3.0, lim, seed=seed,
                          step=k, ids=tuple(range(1, n + 1)))
        new = np.asarray(plan(req))
        assert np.all(np.abs(wrap_angle(new - head)) <= lim.max_turn_rad + 1e-12)
        nxt = next_positions(pos, new, lim.step_m)
        np.testing.assert_allclose(np.linalg.norm(nxt - pos, axis=1), lim.step_m, rtol=1e-12)
        v = total_violation(nxt, lim)
        if paper_limits:
            assert v < 1e-6, f"step {k}"
        elif n <= 3 and v > 1e-6:
            assert v <= _exhaustive_min_violation(req) + 1e-6, f"step {k}"
        pos, head = nxt, new
        est = est + rng.normal(0, 50, 2)


def test_least_violating_when_infeasible():
    """Two UAVs on top of each other with r_min 2 km cannot comply: they separate as much as possible."""
    lim = Limits(416.67, math.radians(40.0), 2000.0, 20000.0)
    req = PlanRequest(np.array([[0.0, 0.0], [10.0, 0.0]]), np.array([0.0, 0.0]),
                      np.array([5000.0, 0.0]), np.eye(2) * 1e-6, 3.0, 10.0, 3.0, lim)
    h = plan_fim(req)
    assert abs(wrap_angle(h[0] - h[1])) == pytest.approx(math.radians(80.0), abs=1e-6)


def test_exhaustive_refuses_large_n():
    with pytest.raises(ValueError):
        plan_exhaustive(random_request(np.random.default_rng(0), 4))


def test_planner_scales_to_100_uavs():
    rng = np.random.default_rng(3)
    req = random_request(rng, 100, spread=20000.0)
    h = plan_fim(req)
    assert h.shape == (100,)
    assert np.all(np.abs(wrap_angle(h - req.headings)) <= LIM.max_turn_rad + 1e-12)
    obj = FimObjective(req)
    assert obj.det(h) >= obj.det(req.headings)


@settings(max_examples=40, deadline=None)
@given(st.integers(64, 400), st.floats(500.0, 60000.0), st.floats(50.0, 3000.0),
       st.floats(1000.0, 80000.0), st.integers(0, 2**32 - 1))
def test_close_pairs_finds_every_pair_near_a_limit_in_order(n, span, inner, outer, seed):
    """The k-d tree's pairs: a superset of those closer than inner or farther than outer,
    each once, i < j, in the row-major order of the dense scan (so sums keep their order)."""
    from fusion.planners.constraints import close_pairs

    pts = np.random.default_rng(seed).uniform(0.0, span, (n, 2))
    iu, ju = close_pairs(pts, inner, outer)
    flat = iu * n + ju
    assert np.all(iu < ju) and np.all(np.diff(flat) > 0)
    a, b = np.triu_indices(n, 1)
    d = np.linalg.norm(pts[a] - pts[b], axis=-1)
    need = (a * n + b)[(d < inner) | (d > outer)]
    assert np.isin(need, flat).all()


def lattice_request(n: int):
    """A mid-mission-like request for N UAVs on swarm/scenarios/swarm-1000.toml's layout."""
    from swarm.bench.planning import scale_scenario
    from swarm.kernel.scenario import start_position

    sc = scale_scenario(n)
    pos = np.array([start_position(sc, j) for j in range(1, n + 1)])
    lim = Limits(sc.uavs.step_m, math.radians(sc.uavs.max_turn_deg), sc.uavs.r_min_m,
                 sc.uavs.r_max_m)
    head = np.random.default_rng(5).uniform(-np.pi, np.pi, n)
    P = np.diag([800.0 ** 2, 500.0 ** 2])
    return PlanRequest(pos, head, np.array([9000.0, 12000.0]), np.linalg.inv(P), 3.0, 10.0,
                       3.0, lim, seed=1, step=7, ids=tuple(range(1, n + 1)))


def test_planner_at_1000_uavs_keeps_every_limit_and_prunes_pairs_exactly(monkeypatch):
    """N = 1000 in process: every UAV flies v T, turns at most max_turn, every pair stays
    within [r_min, r_max]; and the pruned pairs change nothing: the dense scan of all
    499 500 pairs plans the very same headings."""
    import fusion.planners.ascent as ascent

    req = lattice_request(1000)
    h = plan_fim(req)
    assert np.all(np.abs(wrap_angle(h - req.headings)) <= req.limits.max_turn_rad + 1e-12)
    w = next_positions(req.positions, h, req.limits.step_m)
    assert np.allclose(np.linalg.norm(w - req.positions, axis=1), req.limits.step_m)
    assert total_violation(w, req.limits) == 0.0
    from fusion.planners.constraints import request_violation

    # better than flying on (least margin intrusion first, then det), as the ascent promises
    v, v0 = request_violation(req, h), request_violation(req, req.headings)
    obj = FimObjective(req)
    assert v < v0 or (v <= v0 and obj.det(h) > obj.det(req.headings))
    monkeypatch.setattr(ascent, "close_pairs", lambda p, inner, outer: np.triu_indices(len(p), 1))
    assert np.array_equal(plan_fim(req), h)


def crowded_request(seed: int, n: int):
    """UAVs packed so that many pairs intrude on the safety margin (the ascent's hard case),
    headings and the estimate at random."""
    from fusion.planners.constraints import request_violation

    req = random_request(np.random.default_rng(seed), n, spread=400.0 * math.sqrt(n))
    assert request_violation(req, req.headings) > 0  # (else the test shows nothing)
    return req


@pytest.mark.parametrize("n", [4, 9, 40, 150])
def test_compiled_parallel_ascent_ends_where_no_single_uav_can_improve(n):
    """The compiled ascent's end, checked by numpy's own per-UAV rule (``ascent_choice``
    over every other UAV, not only the near ones): no UAV would change its candidate."""
    from fusion.planners.ascent import candidates, parallel_ascent
    from fusion.planners.constraints import ascent_choice, turn_window
    from fusion.fim import det_sym

    for seed in range(3):
        req = crowded_request(seed, n)
        obj = FimObjective(req)
        grid = turn_window(req.headings, req.limits.max_turn_rad, 41)
        h = parallel_ascent(req, obj, grid, np.asarray(req.headings))
        C, P, T = candidates(req, grid, req.headings)
        idx = np.array([int(np.flatnonzero(C[j] == h[j])[0]) for j in range(n)])
        chosen = T[np.arange(n), idx]
        for j in range(n):
            base = obj.prior + np.sum(np.delete(chosen, j, axis=0), axis=0)
            k = ascent_choice(P, idx, j, det_sym(base[None, :] + T[j]), req.limits)
            assert k == idx[j], (seed, j, k, idx[j])


@pytest.mark.parametrize("n", [4, 7, 12])
def test_compiled_sequential_ascent_equals_numpys(n):
    """The multi-start reference's compiled ascent takes the very same steps as numpy's."""
    from fusion.planners.ascent import compiled_sequential_ascent, sequential_ascent
    from fusion.planners.constraints import turn_window

    for seed in range(4):
        req = crowded_request(seed, n)
        obj = FimObjective(req)
        grid = turn_window(req.headings, req.limits.max_turn_rad, 81)
        assert np.array_equal(compiled_sequential_ascent(req, obj, grid, req.headings),
                              sequential_ascent(req, obj, grid, req.headings))


class InThisThread:
    """An executor that runs what it is given at once, in the caller's thread."""

    def submit(self, fn):
        from concurrent.futures import Future

        done = Future()
        done.set_result(fn())
        return done


def test_crowded_swarm_extra_starts_beside_the_first_give_the_plan_of_one_after_another(
        monkeypatch):
    """Past 30 UAVs, while the margin is intruded, two more seeded starts run on a second
    thread beside the first ascent: the plan is the very one computed in one thread, the
    same every time, and it keeps every limit the ascent keeps."""
    import fusion.planners.fim_planner as fim_planner
    from fusion.planners.constraints import request_violation

    for seed in range(3):
        req = crowded_request(seed, 150)
        beside = plan_fim(req)
        assert np.array_equal(plan_fim(req), beside)
        with monkeypatch.context() as m:
            m.setattr(fim_planner, "second_thread", InThisThread)
            assert np.array_equal(plan_fim(req), beside)
        assert np.all(np.abs(wrap_angle(beside - req.headings))
                      <= req.limits.max_turn_rad + 1e-12)
        assert request_violation(req, beside) <= request_violation(req, req.headings)
