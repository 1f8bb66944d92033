"""Benchmarks of the numerics: the planner against the exhaustive and multi-start
references (log-det and time), batched Monte Carlo against the plain loop, and fim against
the clairvoyant bound."""

from __future__ import annotations

import os
import time

import numpy as np

from fusion.planners.builtin import FimPlanner
from swarm.bench.core import Target, benchmark, result, timeit


class RequestRecorder(FimPlanner):
    """The fim planner, keeping every request it was given after step 5 (a plug-in: the
    benchmark captures real mid-mission problems through the same door a user's planner
    comes in)."""

    captured: list = []

    def plan(self, request):
        if request.step > 5:
            RequestRecorder.captured.append(request)
        return super().plan(request)


def planner_requests(n: int, count: int, seed: int = 0):
    """Planning problems as they occur mid-mission: the requests of a real ``sim`` run of N
    UAVs (steps 6 to 6 + count), captured at the planner: on the paper scenario, or past 100
    UAVs on ``scale_scenario``."""
    from swarm.kernel.scenario import with_overrides
    from swarm.sim.mission import run_mission

    RequestRecorder.captured = []
    run_mission(with_overrides(scale_scenario(n), uavs=n, steps=6 + count, seed=seed), "grid",
                f"{__name__}:RequestRecorder", keep_positions=False)
    return RequestRecorder.captured[:count]


def scale_scenario(n: int):
    """The paper's scenario up to 100 UAVs; to 1000 the one of swarm/scenarios/swarm-1000.toml
    (a square lattice, and an r_max the swarm fits in: see the file); past that a near-square
    lattice and the least r_max it fits in (79.9 km at N = 3000)."""
    from swarm.kernel.lattice import least_r_max
    from swarm.kernel.scenario import Scenario, from_dict

    if n <= 100:
        return Scenario()
    if n <= 1000:
        return from_dict({"uavs": {"count": n, "lattice_columns": 32, "r_max_m": 60000.0}})
    wide_open = from_dict({"uavs": {"count": n, "r_max_m": 2e7}}).uavs  # (the widest r_max)
    r_max = least_r_max(wide_open, 0)
    return from_dict({"uavs": {"count": n, "r_max_m": r_max}})


# issue #20: log-det within 0.5 % / 1 % of the multi-start reference; its time a ratio to
# that reference's, measured in the same run (10 / 150 ms a plan on the docs' machine were
# ~0.2x; an absolute time does not travel between machines)
QUALITY_TARGETS = {100: Target(">=", 0.995, " (N=100)"), 1000: Target(">=", 0.99, " (N=1000)")}
TIME_TARGETS = {n: Target("<=", 0.3, f"x the multi-start reference's time (N={n})")
                for n in (100, 1000)}


@benchmark("planner")
def bench_planner(quick: bool):
    from fusion.planners.constraints import request_violation
    from fusion.planners.fim_planner import plan_fim, plan_fim_reference
    from fusion.planners.joint import plan_exhaustive
    from fusion.planners.objective import FimObjective

    rows = []
    count = 3 if quick else 10
    for n in (1, 3, 10, 30, 100) + (() if quick else (1000,)):
        reqs = planner_requests(n, count)
        t_fim = np.median([timeit(lambda r=r: plan_fim(r), 1 if quick else 3) for r in reqs])
        if n <= 3:
            t_ex = np.median([timeit(lambda r=r: plan_exhaustive(r), 1) for r in reqs])
            ratios = [FimObjective(r).det(plan_fim(r)) / FimObjective(r).det(plan_exhaustive(r))
                      for r in reqs]
            worst = float(min(ratios))
            rows.append(result(f"planner_fim_vs_exhaustive_det_N{n}", worst, "ratio (worst)",
                               baseline=1.0, ratio=worst, target=Target(">=", 0.999)))
            rows.append(result(f"planner_fim_speedup_vs_exhaustive_N{n}", float(t_ex / t_fim),
                               "x", baseline=float(t_ex * 1e3), ratio=float(t_ex / t_fim),
                               target=Target(">=", 1000, "x (N=3)") if n == 3 else "",
                               fim_ms=float(t_fim * 1e3), exhaustive_ms=float(t_ex * 1e3)))
        t_ref = None
        if n >= 10:
            t = time.perf_counter()
            refs = [plan_fim_reference(r, starts=2 if quick else 4) for r in reqs]
            t_ref = (time.perf_counter() - t) / len(reqs)
            plans = [plan_fim(r) for r in reqs]
            ratios = [FimObjective(r).det(h) / FimObjective(r).det(ref)
                      for r, h, ref in zip(reqs, plans, refs)]
            # violation comes first: a reference that intrudes less on the safety margin is
            # better whatever its det (then the det ratio compares unlike plans: said so)
            excess = [request_violation(r, h) - request_violation(r, ref)
                      for r, h, ref in zip(reqs, plans, refs)]
            worst = float(min(ratios))
            rows.append(result(f"planner_fim_vs_multistart_det_N{n}", worst, "ratio (worst)",
                               baseline=1.0, ratio=worst,
                               target=QUALITY_TARGETS.get(n, ""),
                               median_ratio=float(np.median(ratios)),
                               reference_ms=t_ref * 1e3,
                               reference_violates_less=int(sum(e > 1e-6 for e in excess)),
                               worst_violation_excess_m=float(max(excess))))
        if n == 3:
            # the batched planner (compiled) with one run vs the single-run one (numpy)
            t_b1 = np.median([timeit(lambda r=r: plan_batch_of_one(r), 1 if quick else 3)
                              for r in reqs])
            rows.append(result("planner_batch_of_one_vs_single_N3", float(t_b1 / t_fim), "x",
                               baseline=float(t_fim * 1e3), ratio=float(t_b1 / t_fim),
                               target="(the live fusion plans with the single-run code)",
                               batch_ms=float(t_b1 * 1e3)))
        rows.append(result(f"planner_fim_time_N{n}", float(t_fim * 1e3), "ms/step",
                           baseline=None if t_ref is None else t_ref * 1e3,
                           ratio=None if t_ref is None else float(t_fim / t_ref),
                           target=TIME_TARGETS.get(n, "")))
    return rows


def plan_batch_of_one(r):
    from fusion.batch import BatchRequest, plan_fim_batch

    return plan_fim_batch(BatchRequest(r.positions[None], r.headings[None], r.estimate[None],
                                       r.prior_information[None], r.exponent, r.d0_m,
                                       r.sigma_db, r.limits))[0]


MONTECARLO_TARGET = Target(">=", 20, "x the plain loop, same statistics")


@benchmark("montecarlo")
def bench_montecarlo(quick: bool):
    """``swarm sim --runs 100 --steps 100`` (N = 3, grid + fim; quick: 20 runs) against the
    plain loop, one mission after another in this process, on the same seeds; statistics
    compared. Five repetitions (quick: one), each two loop missions, the Monte Carlo, two
    more: a repetition's ratio is its loop missions' median over the Monte Carlo's time per
    mission (a busy machine's slow spells land on both sides), the row's the median of the
    repetitions'. The kernels are compiled (or loaded) first, as a first ``swarm sim`` would
    have done."""
    from fusion.metrics import per_step_stats
    from swarm.kernel.scenario import Scenario, with_overrides
    from swarm.sim.batch import run_missions
    from swarm.sim.mission import run_mission
    from swarm.sim.montecarlo import monte_carlo

    runs, reps = (20, 1) if quick else (100, 5)
    sc = with_overrides(Scenario(), uavs=3, steps=100, seed=0)
    run_missions(with_overrides(sc, steps=3), [0, 1])  # compile or load the kernels
    seeds = iter(range(runs))
    loop, fast, ratios, loop_times, fast_times = [], None, [], [], []

    def plain(n):
        times = []
        for seed in [next(seeds) for _ in range(n)]:
            t = time.perf_counter()
            loop.append(run_mission(sc, "grid", "fim", seed, keep_positions=False))
            times.append(time.perf_counter() - t)
        return times

    for _ in range(reps):
        mine = plain(2)
        t = time.perf_counter()
        fast = monte_carlo(sc, "grid", "fim", runs)
        fast_times.append((time.perf_counter() - t) / runs)
        mine += plain(2)
        loop_times += mine
        ratios.append(float(np.median(mine)) / fast_times[-1])
    same = per_step_stats([fast[r.seed] for r in loop]) == per_step_stats(loop)
    t_loop, t_fast = float(np.median(loop_times)), float(np.median(fast_times))
    return [result("montecarlo_speedup_N3", t_fast * runs, "s", baseline=t_loop * runs,
                   ratio=float(np.median(ratios)), target=MONTECARLO_TARGET, also=bool(same),
                   runs=runs, steps=100, repetitions=reps, loop_runs=len(loop),
                   loop_ms_per_run=t_loop * 1e3, fast_ms_per_run=t_fast * 1e3,
                   ratios=ratios, same_statistics=bool(same), workers=os.cpu_count())]


@benchmark("emitters")
def bench_emitters(quick: bool):
    """The planner against its bound: fim's median steps until the error stays under 100 m,
    against ``clairvoyant`` (fim given the true source: it uses the truth, a bound, not a
    planner), N = 1..3, on the paper's channel and with Pt unknown (the prior's centre 6 dB
    off); 200 runs (quick: 40), seeds 0.., 60 steps."""
    from fusion.metrics import steps_to_converge
    from swarm.kernel.scenario import EstimatorModel, Scenario, with_overrides
    from swarm.sim.montecarlo import monte_carlo

    runs = 40 if quick else 200
    cases = {"paper": Scenario(),
             "pt_unknown": Scenario(estimator=EstimatorModel(pt="unknown",
                                                             pt_range_dbm=(4.0, 44.0)))}
    rows = []
    for label, base in cases.items():
        for n in (1, 2, 3):
            sc = with_overrides(base, uavs=n, steps=60, seed=0)
            steps = {}
            for planner in ("fim", "clairvoyant"):
                t = time.perf_counter()
                res = monte_carlo(sc, "grid", planner, runs)
                steps[planner] = (float(np.median([steps_to_converge(r.errors) for r in res])),
                                  time.perf_counter() - t)
            (fim, t_fim), (clair, t_clair) = steps["fim"], steps["clairvoyant"]
            rows.append(result(f"fim_vs_clairvoyant_steps_{label}_N{n}", fim, "steps",
                               baseline=clair, ratio=fim / clair,
                               target=Target("<=", 1.3, "x clairvoyant (which uses the truth)"),
                               runs=runs, fim_wall_s=t_fim,
                               clairvoyant_wall_s=t_clair))
    return rows
