"""The fim planner when channel parameters are unknown: maximise the determinant of the
position's Schur complement of the full information, over a short straight look-ahead.

With J = J_prior + sum g g^T / sigma^2 over (x, y, *nuisance) (g the full gradient at a
waypoint, at the current estimate), the objective is det(A - B C^-1 B^T) = det(J) / det(C).

Why a look-ahead: the one-step version of this objective is myopic in a way the known
channel's is not. A sample far from the source measures Pt almost alone (its position
gradient ~ 1/d vanishes, its Pt gradient stays 1), and while the posterior still couples Pt
with the range, that sample buys position information through the coupling: one step at a
time, flying away can score best. Measured (``python -m swarm.mctable --suite emitters``,
Pt unknown, N = 1): one-step, 8 of 200 runs still beyond 100 m at step 60, some 20 km out.
Scoring each UAV's candidate heading by the information of LOOKAHEAD_STEPS waypoints flown
straight along it (the first is the one commanded) sees that closing in pays more.

The search is ``plan_fim``'s (joint coarse grid for N <= 3, 1-degree coordinate ascent,
three refinements to 0.001 degree) under the same least-violation rule on the next
waypoints; each candidate's look-ahead information is a k x k matrix (k <= 4), so a score is
one small determinant.
"""

from __future__ import annotations

import itertools

import numpy as np

from fusion.fim import full_gradients
from fusion.planners.base import PlanRequest
from fusion.planners.constraints import (ascent_choice, pick_least_violating,
                                         request_violation, selection_violation, turn_window)
from fusion.planners.joint import JOINT_MAX_UAVS

LOOKAHEAD_STEPS = 5  # 3: 97.5 % within 100 m at step 60 (N = 1); 5: 99 %; 10: 98.5 %


class SchurObjective:
    def __init__(self, req: PlanRequest, lookahead: int = LOOKAHEAD_STEPS):
        self.req = req
        self.lookahead = lookahead
        self.J0 = np.asarray(req.prior_full, float)
        self.inv_var = 1.0 / (req.sigma_db * req.sigma_db)

    def information(self, positions, headings):
        """(..., k, k) information of the look-ahead waypoints flown straight along
        ``headings`` from ``positions`` (..., 2), and (..., 2) the first waypoint."""
        req = self.req
        h = np.asarray(headings, float)[..., None]
        t = np.arange(1, self.lookahead + 1) * req.limits.step_m
        u = np.asarray(positions, float)[..., None, :] + np.stack(
            [t * np.cos(h), t * np.sin(h)], axis=-1)  # (..., H, 2)
        g = full_gradients(req.estimate, u, req.exponent, req.d0_m, req.nuisance)
        return self.inv_var * np.einsum("...ti,...tj->...ij", g, g), u[..., 0, :]

    def value(self, J) -> np.ndarray:
        """det of the Schur complement of (..., k, k) informations."""
        return np.linalg.det(J) / np.linalg.det(J[..., 2:, 2:])


def _joint_start(req: PlanRequest, obj: SchurObjective, count: int = 9) -> np.ndarray:
    """The best combination of ``count`` headings per UAV (N <= 3), least violation first."""
    n = len(req.positions)
    cands = turn_window(req.headings, req.limits.max_turn_rad, count)
    info, wp = obj.information(np.broadcast_to(req.positions[:, None, :], (n, count, 2)), cands)
    combos = np.array(list(itertools.product(range(count), repeat=n)))  # (count^n, n)
    J = obj.J0 + info[np.arange(n)[None, :], combos].sum(axis=1)
    score = obj.value(J)
    viol = np.zeros(len(combos))
    for a in range(n):
        for b in range(a + 1, n):
            d = np.linalg.norm(wp[a, combos[:, a]] - wp[b, combos[:, b]], axis=-1)
            viol += selection_violation(d, req.limits)
    best = int(pick_least_violating(viol, score))
    return cands[np.arange(n), combos[best]]


def _ascent(req: PlanRequest, obj: SchurObjective, cands, headings, sweeps: int = 50):
    """Coordinate ascent over candidates (n, m) from ``headings``, incumbent first."""
    lim = req.limits
    n = len(headings)
    ar = np.arange(n)
    C = np.concatenate([np.asarray(headings, float)[:, None], cands], axis=1)
    info, P = obj.information(np.broadcast_to(req.positions[:, None, :], C.shape + (2,)), C)
    idx = np.zeros(n, dtype=int)
    for _ in range(sweeps):
        changed = False
        for j in range(n):
            others = [i for i in range(n) if i != j]
            J0 = obj.J0 + (info[others, idx[others]].sum(axis=0) if others else 0.0)
            score = obj.value(J0[None] + info[j])
            k = ascent_choice(P, idx, j, score, lim)
            if k != idx[j]:
                idx[j] = k
                changed = True
        if not changed:
            break
    return C[ar, idx]


def plan_fim_nuisance(req: PlanRequest, grid_count: int = 81, refine: int = 3,
                      lookahead: int = LOOKAHEAD_STEPS) -> np.ndarray:
    n = len(req.positions)
    obj = SchurObjective(req, lookahead)
    phi = req.limits.max_turn_rad
    start = _joint_start(req, obj) if n <= JOINT_MAX_UAVS else np.array(req.headings, float)
    if n <= JOINT_MAX_UAVS and request_violation(req, start) > 0:
        start = _joint_start(req, obj, count=int(round(2 * np.degrees(phi))) // 4 + 1)
    h = _ascent(req, obj, turn_window(req.headings, phi, grid_count), start)
    width = 2 * phi / (grid_count - 1)
    lo, hi = np.asarray(req.headings) - phi, np.asarray(req.headings) + phi
    for _ in range(refine):
        local = h[:, None] + np.linspace(-width, width, 21)[None, :]
        h = _ascent(req, obj, np.clip(local, lo[:, None], hi[:, None]), h)
        width /= 10.0
    return h
