"""Coordinate ascent on the det-FIM objective: one UAV at a time (small swarms, in numpy) or
every UAV at once (large swarms, compiled: ``fusion.planners.sweeps``). Both take candidate
headings (N, M) and a start (N,), and keep the least-violation rule of ``constraints``
(violation first, then det, the incumbent winning ties).

``fusion.batch`` runs the same sequential ascent over runs for the Monte Carlo, compiled
(``fusion.batch_kernels``); tests/test_batch.py keeps the two equal. Compiled, the batch of
one run plans the same headings ~10x faster than this numpy version (0.5 vs 4.9 ms for N = 3
on a loaded 2-core machine: ``swarm bench --only planner``, row
planner_batch_of_one_vs_single_N3); the live fusion still plans with this one (using the
batch there is left open).
"""

from __future__ import annotations

import numpy as np

from fusion.fim import det_sym, rank_one_terms
from fusion.planners.base import PlanRequest, next_positions
from fusion.planners.constraints import (HARD_WEIGHT, VIOLATION_TOL, ascent_choice,
                                         close_pairs, safety_margin)
from fusion.planners.objective import FimObjective


def candidates(req: PlanRequest, cands, headings):
    """Candidate headings with the incumbent as column 0, their waypoints and FIM terms:
    (n, m), (n, m, 2), (n, m, 3)."""
    C = np.concatenate([np.asarray(headings, float)[:, None], cands], axis=1)
    P = next_positions(req.positions[:, None, :], C, req.limits.step_m)
    T = rank_one_terms(req.estimate, P, req.exponent, req.d0_m, req.sigma_db)
    return C, P, T


def sequential_ascent(req: PlanRequest, obj: FimObjective, cands, headings,
                      sweeps: int = 50) -> np.ndarray:
    """Coordinate ascent, one UAV at a time, on the det-FIM objective.

    The same choice rule as ``CoordinateSelector.ascend``, with every candidate's position
    and information term computed once per call instead of once per coordinate update.
    """
    lim = req.limits
    n = len(headings)
    ar = np.arange(n)
    C, P, T = candidates(req, cands, headings)
    idx = np.zeros(n, dtype=int)
    for _ in range(sweeps):
        changed = False
        for j in range(n):
            chosen = T[ar, idx]
            base = obj.prior + np.sum(np.delete(chosen, j, axis=0), axis=0)
            score = det_sym(base[None, :] + T[j])
            k = ascent_choice(P, idx, j, score, lim)
            if k != idx[j]:
                idx[j] = k
                changed = True
        if not changed:
            break
    return C[ar, idx]


def parallel_ascent(req: PlanRequest, obj: FimObjective, cands, headings,
                    rounds: int = 200) -> np.ndarray:
    """Coordinate ascent where every UAV moves at once, for large swarms (compiled:
    ``fusion.planners.sweeps.parallel_rounds``). Each round every UAV finds its best
    candidate given the others; if moving all improvers together improves the joint
    objective (violation first, then det) they all move, otherwise the best half, quarter,
    ... down to the single best improver, whose move alone is an exact improvement."""
    from fusion.planners.sweeps import parallel_rounds  # (numba: only past three UAVs)

    C, arrays, (pa, pb), limits = compiled_problem(req, obj, cands, headings)
    idx = parallel_rounds(*arrays, pa, pb, *neighbours(len(C), pa, pb), int(rounds), *limits,
                          VIOLATION_TOL)
    return C[np.arange(len(C)), idx]


def compiled_sequential_ascent(req: PlanRequest, obj: FimObjective, cands, headings,
                               sweeps: int = 50) -> np.ndarray:
    """``sequential_ascent`` compiled (``fusion.planners.sweeps.sweep_until_still``), the
    violation summed over near neighbours: the multi-start reference at large N."""
    from fusion.planners.sweeps import sweep_until_still

    C, arrays, (pa, pb), limits = compiled_problem(req, obj, cands, headings)
    idx = sweep_until_still(*arrays, *neighbours(len(C), pa, pb), np.zeros(len(C), np.int64),
                            *limits, VIOLATION_TOL, sweeps)
    return C[np.arange(len(C)), idx]


def compiled_problem(req: PlanRequest, obj: FimObjective, cands, headings):
    """What the compiled ascents take: the candidate headings (n, m), the arrays (waypoints'
    x and y, the terms' xx, xy, yy, each (n, m) and contiguous, the prior's (3,)), the near
    pairs and the limits (r_min, r_max, margin, hard weight)."""
    lim = req.limits
    C, P, T = candidates(req, cands, headings)
    arrays = (*(np.ascontiguousarray(P[..., e]) for e in range(2)),
              *(np.ascontiguousarray(T[..., e]) for e in range(3)),
              np.asarray(obj.prior, float))
    pa, pb = near_pairs(P, lim)
    limits = tuple(map(float, (lim.r_min_m, lim.r_max_m, safety_margin(lim), HARD_WEIGHT)))
    return C, arrays, (pa.astype(np.int64), pb.astype(np.int64)), limits


def neighbours(n: int, pa, pb):
    """Every UAV's near neighbours in CSR form (start (n + 1,), nbr), in pair order."""
    ends, others = np.concatenate([pa, pb]), np.concatenate([pb, pa])
    order = np.argsort(ends, kind="stable")
    return np.searchsorted(ends[order], np.arange(n + 1)).astype(np.int64), others[order]


def near_pairs(P, lim):
    """The pairs (i < j) whose distance can come near a distance limit (or its margin) over
    all candidate waypoints P (n, m, 2), column 0 the incumbents': a pair's distance stays
    within its incumbents' distance +- both UAVs' largest candidate displacement."""
    inc = P[:, 0, :]
    disp = np.max(np.linalg.norm(P - inc[:, None, :], axis=-1), axis=1)
    margin = safety_margin(lim)
    widest = 2.0 * float(np.max(disp))
    iu, ju = close_pairs(inc, lim.r_min_m + margin + widest, lim.r_max_m - margin - widest)
    dn = np.linalg.norm(inc[iu] - inc[ju], axis=-1)
    reach = disp[iu] + disp[ju] + 1e-6
    near = (dn - reach < lim.r_min_m + margin) | (dn + reach > lim.r_max_m - margin)
    return iu[near], ju[near]
