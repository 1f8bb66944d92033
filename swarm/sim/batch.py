"""R missions advanced step by step together: the Monte Carlo fast path of ``swarm sim``.

``run_missions(scenario, seeds)`` returns, for each seed, the ``MissionResult`` that
``run_mission`` returns for it, bit for bit: the same sensor draws, the batched grid filters
and fim planner of ``fusion.batch``, the same kinematics (compiled:
``agents.kinematics_compiled``). It covers what the paper's Monte Carlo needs (the default
grid estimator with the fim planner, N <= 3); anything else runs one mission at a time.
"""

from __future__ import annotations

import numpy as np

from agents.kinematics import follow
from agents.kinematics_compiled import CLIPPED, FEASIBLE, UNDECIDED, follow_all
from fusion.batch import BATCH_MAX_UAVS, BatchRequest, GridBatch, plan_fim_batch
from fusion.fim import accumulate, inverse_2x2, trace_of_inverse
from fusion.metrics import MissionResult, mission_result, pcrlb_prior
from fusion.planners.base import Limits, next_positions
from swarm.kernel.channel import draw_source, noise_series, rss_mean


def batch_supported(scenario, estimator: str, planner: str) -> bool:
    """An estimator and a planner that both declare ``batched`` (the arrays here are the
    grid filter's and the det-FIM planner's), the known channel, their default parameters."""
    from fusion.registry import load_estimator, load_planner

    # declared by the class itself: a subclass that changes the plan is not what the arrays
    # here compute, unless it says so again
    return (vars(load_estimator(estimator)).get("batched", False)
            and vars(load_planner(planner)).get("batched", False)
            and scenario.uavs.count <= BATCH_MAX_UAVS and not scenario.estimator.nuisance
            and not scenario.estimator.params and not scenario.planner.params)


def run_missions(scenario, seeds, keep_positions: bool = False,
                 on_step=None) -> list[MissionResult]:
    seeds = [int(s) for s in seeds]
    runs, steps, ch = len(seeds), scenario.run.steps, scenario.sensor_channel
    model = scenario.channel  # what the estimator assumes (the grids, the planner)
    limits = Limits.from_scenario(scenario)
    starts = scenario.start_positions()
    ids = sorted(starts)
    truth = np.stack([draw_source(s, scenario.area) for s in seeds])
    pos = np.array([[starts[j] for j in ids]] * runs, float)  # (R, N, 2)
    head = np.array([[scenario.start_heading(starts[j]) for j in ids]] * runs, float)
    grids = GridBatch(model, scenario.area, runs)
    est = np.zeros((steps, runs, 2))
    cov = np.zeros((steps, runs, 2, 2))
    pcrlb = np.zeros((steps, runs))
    j_true = np.broadcast_to(pcrlb_prior(scenario.area), (runs, 2, 2))
    noise = np.stack([np.stack([noise_series(s, j, steps, ch.sigma_db) for j in ids])
                      for s in seeds])  # (R, N, K)
    positions_log: list[list[dict]] = [[] for _ in range(runs)]
    clipped = np.zeros(runs, dtype=int)
    for i in range(steps):
        k = i + 1
        rss = rss_mean(truth[:, None, :], pos, ch.pt_dbm, ch.pl0_db, ch.d0_m,
                       ch.path_loss_exponent) + noise[:, :, i]
        grids.update(pos, rss)
        est[i], cov[i] = grids.moments()
        j_true = accumulate(j_true, truth[:, None, :], pos, ch.path_loss_exponent, ch.d0_m,
                            ch.sigma_db)
        pcrlb[i] = trace_of_inverse(j_true)
        if keep_positions:
            for r in range(runs):
                positions_log[r].append({j: (float(pos[r, a, 0]), float(pos[r, a, 1]))
                                         for a, j in enumerate(ids)})
        prior = inverse_2x2(cov[i])
        h = plan_fim_batch(BatchRequest(pos, head, est[i], prior, model.path_loss_exponent,
                                        model.d0_m, model.sigma_db, limits))
        clipped += fly(pos, head, np.ascontiguousarray(h), limits)
        if on_step is not None:
            on_step(k)
    return [mission_result(seed, truth[r], est[:, r].copy(), cov[:, r].copy(),
                           pcrlb[:, r].copy(), positions_log[r], int(clipped[r]))
            for r, seed in enumerate(seeds)]


def fly(pos, head, headings, limits: Limits) -> np.ndarray:
    """Every UAV (R, N) flies one step along its planned heading, as ``follow`` flies it
    (positions (R, N, 2) and headings updated in place); (R,) clipped commands per run."""
    wp = next_positions(pos, headings, limits.step_m)
    outcome = np.empty(headings.shape, np.int8)
    follow_all(pos, head, wp, headings, limits.step_m, limits.max_turn_rad, outcome)
    for r, a in np.argwhere(outcome == UNDECIDED):  # (a waypoint at the tolerance: rare)
        new_pos, new_head, problem = follow(
            (float(pos[r, a, 0]), float(pos[r, a, 1])), float(head[r, a]),
            (float(wp[r, a, 0]), float(wp[r, a, 1])), float(headings[r, a]),
            limits.step_m, limits.max_turn_rad)
        pos[r, a], head[r, a] = new_pos, new_head
        outcome[r, a] = CLIPPED if problem is not None else FEASIBLE
    return np.sum(outcome == CLIPPED, axis=1)
