"""Exhaustive joint choice of headings (N <= 3): the reference the fim planner is checked
against, and its start when the distance limits bind."""

from __future__ import annotations

import math

import numpy as np

from fusion.fim import sym_terms
from fusion.planners.base import PlanRequest, next_positions
from fusion.planners.constraints import VIOLATION_TOL, selection_violation, turn_window
from fusion.planners.objective import FimObjective

JOINT_MAX_UAVS = 3


def joint_best(req: PlanRequest, cands, terms=None, scores=None) -> np.ndarray:
    """Exhaustive joint choice over per-UAV candidate headings ``cands`` (N, M), N <= 3.

    The score of a combination is det(prior + sum of ``terms``) (FIM) or the sum of the
    separable per-UAV ``scores``; the least-violating combinations win first, so scores are
    only evaluated where the violation is minimal (often a small part of M^N), each
    information entry as its own contiguous array.
    """
    n, count = cands.shape
    lim = req.limits
    wps = [next_positions(np.broadcast_to(req.positions[j], (count, 2)), cands[j],
                          lim.step_m) for j in range(n)]
    viol = np.zeros((count,) * n)
    for a in range(n):
        for b in range(a + 1, n):
            d = np.linalg.norm(wps[a][:, None, :] - wps[b][None, :, :], axis=-1)
            shape = [1] * n
            shape[a] = count
            shape[b] = count
            viol = viol + selection_violation(d, lim).reshape(shape)
    ok = (viol <= np.min(viol) + VIOLATION_TOL).ravel()
    if np.count_nonzero(ok) * 8 < ok.size:  # few least-violating sets: score only those
        flat = np.flatnonzero(ok)
        per_uav = np.unravel_index(flat, (count,) * n)

        def entry(j, arr):
            return arr[per_uav[j]]
    else:  # most of them: broadcasting beats gathering
        flat = None

        def entry(j, arr):
            shape = [1] * n
            shape[j] = count
            return arr.reshape(shape)

    if terms is not None:
        prior = sym_terms(req.prior_information)
        total = [prior[e] + entry(0, terms[0][:, e]) for e in range(3)]
        for j in range(1, n):
            total = [total[e] + entry(j, terms[j][:, e]) for e in range(3)]
        score = total[0] * total[2] - total[1] * total[1]
    else:
        score = 0.0 + entry(0, scores[0])
        for j in range(1, n):
            score = score + entry(j, scores[j])
    if flat is not None:
        best = flat[int(np.argmax(score))]
    else:
        best = int(np.argmax(np.where(ok, np.broadcast_to(score, viol.shape).ravel(), -np.inf)))
    idx = np.unravel_index(best, (count,) * n)
    return np.array([cands[j][idx[j]] for j in range(n)])


def joint_grid_best(req: PlanRequest, objective: FimObjective, count: int) -> np.ndarray:
    """Joint det-FIM optimum over ``count`` evenly spaced headings per UAV."""
    n = len(req.positions)
    cands = turn_window(req.headings, req.limits.max_turn_rad, count)
    terms = [objective.terms(np.broadcast_to(req.positions[j], (count, 2)), cands[j])
             for j in range(n)]
    return joint_best(req, cands, terms=terms)


def exhaustive_count(max_turn_rad: float, step_deg: float = 1.0) -> int:
    """Headings per UAV on the exhaustive joint grid: the turn window ``step_deg`` apart."""
    return int(round(2 * math.degrees(max_turn_rad) / step_deg)) + 1


def plan_exhaustive(req: PlanRequest, step_deg: float = 1.0) -> np.ndarray:
    """The det-FIM optimum on the joint grid of headings ``step_deg`` apart (reference)."""
    n = len(req.positions)
    if n > JOINT_MAX_UAVS:
        raise ValueError(f"exhaustive planning is limited to N <= {JOINT_MAX_UAVS} UAVs")
    return joint_grid_best(req, FimObjective(req), exhaustive_count(req.limits.max_turn_rad,
                                                                    step_deg))
