"""The paper's planner (eq. 16-17): maximise det(J + sum_j g_j g_j^T / sigma^2) over all
headings jointly.

Joint coarse grid start (N <= 3; the full 1-degree joint grid when the distance limits bind),
coordinate ascent on a 1-degree grid, then a local refinement to 0.001 degree. For N > 3 the
least-violating set is the one coordinate ascent reaches, not a proven optimum; a few seeded
extra starts guard against a poor local optimum up to N = 30, and past that while the plan
still intrudes on the safety margin.
"""

from __future__ import annotations

import numpy as np

from fusion.planners.ascent import (compiled_sequential_ascent, parallel_ascent,
                                    sequential_ascent)
from fusion.planners.base import PlanRequest
from fusion.planners.constraints import VIOLATION_TOL, request_violation, turn_window
from fusion.planners.joint import JOINT_MAX_UAVS, joint_grid_best, plan_exhaustive
from fusion.planners.objective import FimObjective
from swarm.kernel.channel import STREAM_PLANNER

MULTISTARTS = 3  # extra seeded starts of the coordinate ascent for 3 < N <= MULTISTART_MAX_N
MULTISTART_MAX_N = 30
CROWDED_STARTS, CROWDED_GRID = 2, 41  # past it: extra starts while the margin is intruded


def plan_fim(req: PlanRequest, grid_count: int = 81, refine: int = 3) -> np.ndarray:
    """Joint det-FIM maximisation (eq. 17) that scales to hundreds of UAVs.

    Start: the joint optimum on a coarse 9-heading grid for N <= 3, else the current
    headings. Then coordinate ascent (each UAV in turn takes its best heading given the
    others: det(A + g g^T) is cheap for every candidate) on a ``grid_count`` grid, then
    ``refine`` rounds of local ascent on grids 10x finer each time.
    """
    n = len(req.positions)
    obj = FimObjective(req)
    phi = req.limits.max_turn_rad
    if n <= JOINT_MAX_UAVS:
        start = joint_grid_best(req, obj, 9)
        if request_violation(req, start) > 0:
            # Distance limits bind: the least-violating set needs the fine joint grid
            # (rare, and still ~20 ms for N = 3).
            start = plan_exhaustive(req)
    else:
        start = np.array(req.headings, float)
    # N <= 3: sequential coordinate ascent; more: all UAVs improve at once (compiled).
    ascend = ((lambda c, h0: sequential_ascent(req, obj, c, h0)) if n <= JOINT_MAX_UAVS else
              (lambda c, h0: parallel_ascent(req, obj, c, h0)))
    grid = turn_window(req.headings, phi, grid_count)
    rng = np.random.default_rng([req.seed, STREAM_PLANNER, req.step, 1])
    if n > MULTISTART_MAX_N:
        h = crowded_ascent(req, obj, ascend, grid, start, rng)
    else:
        h = ascend(grid, start)
    if JOINT_MAX_UAVS < n <= MULTISTART_MAX_N:
        # Coordinate ascent can stall in a poor local optimum: a few more seeded starts.
        for _ in range(MULTISTARTS):
            h = better_of(req, obj, h, ascend(grid, np.asarray(req.headings)
                                              + rng.uniform(-phi, phi, n)))
    return refine_headings(req, ascend, h, 2 * phi / (grid_count - 1), refine)


def crowded_ascent(req: PlanRequest, obj: FimObjective, ascend, grid, start, rng):
    """The ascent from ``start`` and, while its plan intrudes on the safety margin, the
    better of it and two more seeded starts on a coarser grid.

    Margin intrusion comes first and its landscape is rugged (pair by pair, local): the
    ascent from the current headings often stops above what a random start reaches (2 of 10
    problems captured at N = 1000), while the det alone is smooth. The extra starts run on a
    second thread beside the first ascent (the compiled ascent releases the GIL), whether
    they are needed or not, and count only when they are: the same plan as one after the
    other (their starts are drawn first), in about the time of the longer thread."""
    phi = req.limits.max_turn_rad
    starts = [np.asarray(req.headings) + rng.uniform(-phi, phi, len(start))
              for _ in range(CROWDED_STARTS)]
    coarse = turn_window(req.headings, phi, CROWDED_GRID)
    others = second_thread().submit(lambda: [ascend(coarse, s) for s in starts])
    h = ascend(grid, start)
    others = others.result()
    if request_violation(req, h) > VIOLATION_TOL:
        for other in others:
            h = better_of(req, obj, h, other)
    return h


_SECOND = []  # the planner's one worker thread, once a plan needed it


def second_thread():
    """A one-thread executor, made on first use: never in a process that only imported the
    planner (the zygote, which forks UAVs only while it has one thread)."""
    if not _SECOND:
        from concurrent.futures import ThreadPoolExecutor

        _SECOND.append(ThreadPoolExecutor(1, thread_name_prefix="planner"))
    return _SECOND[0]


def refine_headings(req: PlanRequest, ascend, h, width: float, rounds: int) -> np.ndarray:
    """``rounds`` of local ascent on 21-heading windows, 10x narrower each round, inside the
    turn window."""
    phi = req.limits.max_turn_rad
    lo = np.asarray(req.headings) - phi
    hi = np.asarray(req.headings) + phi
    for _ in range(rounds):
        local = h[:, None] + np.linspace(-width, width, 21)[None, :]
        h = ascend(np.clip(local, lo[:, None], hi[:, None]), h)
        width /= 10.0
    return h


def better_of(req: PlanRequest, obj: FimObjective, best, cand) -> np.ndarray:
    """The better of two heading sets: less margin violation, then larger det."""
    vb, vc = request_violation(req, best), request_violation(req, cand)
    if vc < vb - VIOLATION_TOL or (vc <= vb + VIOLATION_TOL and obj.det(cand) > obj.det(best)):
        return cand
    return best


def plan_fim_reference(req: PlanRequest, starts: int = 8, seed: int = 0) -> np.ndarray:
    """Slow reference for large N: sequential coordinate ascent from several random starts
    (plus ``plan_fim``'s answer), best det wins. Used by the benchmark, not by missions."""
    obj = FimObjective(req)
    phi = req.limits.max_turn_rad
    rng = np.random.default_rng(seed)

    def ascend(c, h0):  # (the same ascent, compiled past three UAVs: minutes at N = 1000)
        return (sequential_ascent if len(c) <= JOINT_MAX_UAVS else
                compiled_sequential_ascent)(req, obj, c, h0)

    best = plan_fim(req)
    grid = turn_window(req.headings, phi, 81)
    for _ in range(starts):
        h0 = np.asarray(req.headings) + rng.uniform(-phi, phi, len(req.headings))
        best = better_of(req, obj, best, refine_headings(req, ascend, ascend(grid, h0),
                                                         2 * phi / 80, 3))
    return best
