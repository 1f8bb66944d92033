"""Coordinate ascent on the det-FIM objective: one UAV at a time (small swarms) or every UAV
at once (large swarms). Both take candidate headings (N, M) and a start (N,), and keep the
least-violation rule of ``constraints`` (violation first, then det, the incumbent winning
ties).

``fusion.batch`` runs the same sequential ascent with a leading run axis for the Monte Carlo;
the live fusion keeps this single-run version because the batched code with R = 1 costs more
per plan (1.07-1.43x for N = 3 over runs, e.g. 1.7 vs 1.3 ms: ``swarm bench --only
planner``, row planner_batch_of_one_vs_single_N3); tests/test_batch.py keeps the two equal.
"""

from __future__ import annotations

import numpy as np

from fusion.fim import det_sym, rank_one_terms
from fusion.planners.base import PlanRequest, next_positions
from fusion.planners.constraints import (HARD_WEIGHT, VIOLATION_TOL, ascent_choice,
                                         safety_margin, selection_violation)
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
    """Coordinate ascent where every UAV moves at once, for large swarms.

    Each round, every UAV finds its best candidate given the others (one det per candidate:
    (N, M) in a few array operations). If moving all improvers together improves the joint
    objective (violation first, then det) they all move; otherwise the best half, quarter, ...
    down to the single best improver, whose move alone is an exact improvement. Only pairs
    that can come near a distance limit within one step are checked for violations.
    """
    lim = req.limits
    n = len(headings)
    ar = np.arange(n)
    C, P, T = candidates(req, cands, headings)
    idx = np.zeros(n, dtype=int)
    # A pair's distance over all candidate choices stays within its incumbents' distance
    # +- both UAVs' largest candidate displacement: pairs that cannot reach a limit (or its
    # margin) are left out. Narrow refinement windows leave very few.
    inc = P[:, 0, :]
    d_inc = np.linalg.norm(inc[:, None, :] - inc[None, :, :], axis=-1)
    disp = np.max(np.linalg.norm(P - inc[:, None, :], axis=-1), axis=1)
    margin = safety_margin(lim)
    iu, ju = np.triu_indices(n, 1)
    dn = d_inc[iu, ju]
    reach = disp[iu] + disp[ju] + 1e-6
    near = (dn - reach < lim.r_min_m + margin) | (dn + reach > lim.r_max_m - margin)
    pa, pb = iu[near], ju[near]

    Px, Py = np.ascontiguousarray(P[..., 0]), np.ascontiguousarray(P[..., 1])
    Txx, Txy, Tyy = (np.ascontiguousarray(T[..., e]) for e in range(3))
    m = C.shape[1]
    flat_a = (pa[:, None] * m + np.arange(m)[None, :]).ravel()
    flat_b = (pb[:, None] * m + np.arange(m)[None, :]).ravel()

    rows = {}  # per near pair: a's candidates vs b's chosen waypoint ("a"), and vice versa

    incidence = {}  # side -> near pairs ordered by that end's UAV, and where each UAV's start
    for side, ends in (("a", pa), ("b", pb)):
        order = np.argsort(ends, kind="stable")
        incidence[side] = order, np.searchsorted(ends[order], np.arange(n + 1))

    def pairs_of(side, moved):
        """Indices of the near pairs whose ``side`` end is one of ``moved``."""
        order, bounds = incidence[side]
        return np.concatenate([order[bounds[u]:bounds[u + 1]] for u in moved])

    def violations(choice, moved=None):
        """(n, m) violation of every candidate given the others' ``choice``; ``moved``: the
        UAVs whose choice changed since the last call (only their pairs' rows change)."""
        if not len(pa):
            return np.zeros(C.shape)
        cx, cy = Px[ar, choice], Py[ar, choice]
        if moved is None or not rows:
            ra = rb = slice(None)
            rows["a"], rows["b"] = np.empty((len(pa), m)), np.empty((len(pa), m))
        else:
            ra, rb = pairs_of("b", moved), pairs_of("a", moved)
        rows["a"][ra] = selection_violation(np.hypot(Px[pa[ra]] - cx[pb[ra]][:, None],
                                                     Py[pa[ra]] - cy[pb[ra]][:, None]), lim)
        rows["b"][rb] = selection_violation(np.hypot(Px[pb[rb]] - cx[pa[rb]][:, None],
                                                     Py[pb[rb]] - cy[pa[rb]][:, None]), lim)
        # bincount is the fast scatter-add: one UAV is in many pairs
        V = np.bincount(flat_a, rows["a"].ravel(), minlength=n * m)
        V += np.bincount(flat_b, rows["b"].ravel(), minlength=n * m)
        return V.reshape(n, m)

    def joint(choice):
        cx, cy = Px[ar, choice], Py[ar, choice]
        v = float(np.sum(selection_violation(np.hypot(cx[pa] - cx[pb], cy[pa] - cy[pb]),
                                             lim))) if len(pa) else 0.0
        return v, float(det_sym(obj.prior + np.sum(T[ar, choice], axis=0)))

    cur_v, cur_d = joint(idx)
    moved = None
    for _ in range(rounds):
        chosen = T[ar, idx]
        S = obj.prior + np.sum(chosen, axis=0)
        others = S[None, :] - chosen  # each UAV's det with the others' terms fixed
        sxy = others[:, 1, None] + Txy
        scores = (others[:, 0, None] + Txx) * (others[:, 2, None] + Tyy) - sxy * sxy
        V = violations(idx, moved)
        ok = V <= V.min(axis=1, keepdims=True) + VIOLATION_TOL
        best = np.argmax(np.where(ok, scores, -np.inf), axis=1)
        vb, vi = V[ar, best], V[ar, idx]
        sb, si = scores[ar, best], scores[ar, idx]
        improve = (vb < vi - VIOLATION_TOL) | ((vb <= vi + VIOLATION_TOL) & (sb > si))
        if not improve.any():
            break
        # Move the k best improvers together, halving k until the joint objective improves;
        # k = 1 always does (an exact single-UAV improvement).
        gain = (vi - vb) * HARD_WEIGHT + (sb - si)
        order = np.argsort(-np.where(improve, gain, -np.inf), kind="stable")
        k = int(improve.sum())
        while k >= 1:
            trial = idx.copy()
            trial[order[:k]] = best[order[:k]]
            tv, td = joint(trial)
            if k == 1 or tv < cur_v - VIOLATION_TOL or (tv <= cur_v + VIOLATION_TOL and
                                                        td > cur_d):
                moved = order[:k][trial[order[:k]] != idx[order[:k]]]
                idx, cur_v, cur_d = trial, tv, td
                break
            k //= 2
    return C[ar, idx]
