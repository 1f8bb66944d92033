"""The fim planner when channel parameters are unknown: maximise the determinant of the
position's Schur complement of the full information.

With J = J_prior + sum_j g_j g_j^T / sigma^2 over (x, y, *nuisance) (g_j the full gradient
at UAV j's next waypoint, at the current estimate), the objective is
det(A - B C^-1 B^T) = det(J) / det(C). For one UAV's candidates with the others fixed
(J0 = the rest), the matrix determinant lemma gives it per candidate in two quadratic forms:

    det(J0 + g g^T / s^2) / det(C0 + c c^T / s^2)
        = det(J0) / det(C0) * (1 + g^T J0^-1 g / s^2) / (1 + c^T C0^-1 c / s^2)

(c the nuisance part of g), so coordinate ascent costs O(k^2) per candidate. The joint
coarse start (N <= 3) evaluates the full determinant of every combination. The search is
``plan_fim``'s (joint coarse grid, 1-degree coordinate ascent, three refinements to
0.001 degree) under the same least-violation rule; it is its own loop rather than a
variant of ``ascent.sequential_ascent`` because that one is the 2x2 hot path of the
default mission, kept as lean as it is.
"""

from __future__ import annotations

import itertools

import numpy as np

from fusion.fim import full_gradients
from fusion.planners.base import PlanRequest, next_positions
from fusion.planners.constraints import (VIOLATION_TOL, pick_least_violating,
                                         request_violation, selection_violation, turn_window)
from fusion.planners.joint import JOINT_MAX_UAVS


class SchurObjective:
    def __init__(self, req: PlanRequest):
        self.req = req
        self.J0 = np.asarray(req.prior_full, float)
        self.inv_var = 1.0 / (req.sigma_db * req.sigma_db)

    def grads(self, positions, headings):
        """Full gradients (..., k) at the waypoints reached flying ``headings``."""
        req = self.req
        wp = next_positions(positions, headings, req.limits.step_m)
        return full_gradients(req.estimate, wp, req.exponent, req.d0_m, req.nuisance)

    def value(self, J) -> np.ndarray:
        """det of the Schur complement of (..., k, k) informations."""
        return np.linalg.det(J) / np.linalg.det(J[..., 2:, 2:])

    def det(self, headings) -> float:
        g = self.grads(self.req.positions, headings)
        return float(self.value(self.J0 + self.inv_var * g.T @ g))


def _joint_start(req: PlanRequest, obj: SchurObjective, count: int = 9) -> np.ndarray:
    """The best combination of ``count`` headings per UAV (N <= 3), least violation first."""
    n = len(req.positions)
    cands = turn_window(req.headings, req.limits.max_turn_rad, count)
    G = np.stack([obj.grads(np.broadcast_to(req.positions[j], (count, 2)), cands[j])
                  for j in range(n)])  # (n, count, k)
    combos = np.array(list(itertools.product(range(count), repeat=n)))  # (count^n, n)
    g = G[np.arange(n)[None, :], combos]  # (count^n, n, k)
    J = obj.J0 + obj.inv_var * np.einsum("cni,cnj->cij", g, g)
    score = obj.value(J)
    wp = np.stack([next_positions(np.broadcast_to(req.positions[j], (count, 2)), cands[j],
                                  req.limits.step_m) for j in range(n)])  # (n, count, 2)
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
    P = next_positions(req.positions[:, None, :], C, lim.step_m)
    G = full_gradients(req.estimate, P, req.exponent, req.d0_m, req.nuisance)  # (n, m, k)
    outer = obj.inv_var * np.einsum("nmi,nmj->nmij", G, G)
    idx = np.zeros(n, dtype=int)
    for _ in range(sweeps):
        changed = False
        for j in range(n):
            others = [i for i in range(n) if i != j]
            J0 = obj.J0 + (outer[others, idx[others]].sum(axis=0) if others else 0.0)
            g = G[j]
            q1 = np.einsum("mi,mi->m", g, np.linalg.solve(J0, g.T).T) * obj.inv_var
            c = g[:, 2:]
            q2 = np.einsum("mi,mi->m", c, np.linalg.solve(J0[2:, 2:], c.T).T) * obj.inv_var
            score = (1.0 + q1) / (1.0 + q2)
            if n > 1:
                op = P[others, idx[others]]
                d = np.hypot(P[j][:, None, 0] - op[None, :, 0], P[j][:, None, 1] - op[None, :, 1])
                viol = np.sum(selection_violation(d, lim), axis=1)
            else:
                viol = np.zeros(len(score))
            k = int(pick_least_violating(viol, score))
            i = idx[j]
            if k != i and (viol[k] < viol[i] - VIOLATION_TOL or
                           (viol[k] <= viol[i] + VIOLATION_TOL and score[k] > score[i])):
                idx[j] = k
                changed = True
        if not changed:
            break
    return C[ar, idx]


def plan_fim_nuisance(req: PlanRequest, grid_count: int = 81, refine: int = 3) -> np.ndarray:
    n = len(req.positions)
    obj = SchurObjective(req)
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
