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
    return ParallelAscent(req, obj, cands, headings).run(rounds)


def close_pairs(points, inner: float, outer: float):
    """The pairs (i < j, in row-major order) of ``points`` (n, 2) that may be closer than
    ``inner`` or farther than ``outer``: a superset, filtered exactly by the caller.

    Distance limits are local: a k-d tree finds the close pairs in O(n log n) instead of
    all n^2 / 2; far pairs only exist when the swarm spans more than ``outer``, and then every
    pair is taken (the swarm's bounding box decides).
    """
    n = len(points)
    lo, hi = points.min(axis=0), points.max(axis=0)
    if n < 64 or float(np.hypot(*(hi - lo))) > outer - 1.0:
        return np.triu_indices(n, 1)
    from scipy.spatial import cKDTree  # (the planner's only use of scipy: not at import)

    pairs = cKDTree(points).query_pairs(inner + 1.0, output_type="ndarray")
    flat = np.unique(pairs.min(axis=1) * n + pairs.max(axis=1))
    return flat // n, flat % n


class ParallelAscent:
    """The state of one ``parallel_ascent``: every UAV's candidates (waypoints ``P``, their
    information terms ``T``), the pairs near a distance limit, the incumbent choice."""

    def __init__(self, req: PlanRequest, obj: FimObjective, cands, headings):
        self.lim, self.obj = req.limits, obj
        n = self.n = len(headings)
        self.ar = np.arange(n)
        self.C, P, self.T = candidates(req, cands, headings)
        self.pa, self.pb = self.near_pairs(P)
        self.Px, self.Py = np.ascontiguousarray(P[..., 0]), np.ascontiguousarray(P[..., 1])
        self.Txx, self.Txy, self.Tyy = (np.ascontiguousarray(self.T[..., e]) for e in range(3))
        m = self.m = self.C.shape[1]
        self.flat_a = (self.pa[:, None] * m + np.arange(m)[None, :]).ravel()
        self.flat_b = (self.pb[:, None] * m + np.arange(m)[None, :]).ravel()
        self.rows = {}  # per near pair: a's candidates vs b's chosen waypoint ("a"), and back
        self.incidence = {}  # side -> near pairs ordered by that end's UAV, each UAV's start
        for side, ends in (("a", self.pa), ("b", self.pb)):
            order = np.argsort(ends, kind="stable")
            self.incidence[side] = order, np.searchsorted(ends[order], np.arange(n + 1))

    def near_pairs(self, P):
        """A pair's distance over all candidate choices stays within its incumbents' distance
        +- both UAVs' largest candidate displacement: pairs that cannot reach a limit (or its
        margin) are left out. Narrow refinement windows leave very few."""
        lim = self.lim
        inc = P[:, 0, :]
        disp = np.max(np.linalg.norm(P - inc[:, None, :], axis=-1), axis=1)
        margin = safety_margin(lim)
        widest = 2.0 * float(np.max(disp))
        iu, ju = close_pairs(inc, lim.r_min_m + margin + widest, lim.r_max_m - margin - widest)
        dn = np.linalg.norm(inc[iu] - inc[ju], axis=-1)
        reach = disp[iu] + disp[ju] + 1e-6
        near = (dn - reach < lim.r_min_m + margin) | (dn + reach > lim.r_max_m - margin)
        return iu[near], ju[near]

    def pairs_of(self, side, moved):
        """Indices of the near pairs whose ``side`` end is one of ``moved``."""
        order, bounds = self.incidence[side]
        return np.concatenate([order[bounds[u]:bounds[u + 1]] for u in moved])

    def violations(self, choice, moved=None):
        """(n, m) violation of every candidate given the others' ``choice``; ``moved``: the
        UAVs whose choice changed since the last call (only their pairs' rows change, and
        only those rows' change is added to the total kept from the last call)."""
        pa, pb, Px, Py, rows, m = self.pa, self.pb, self.Px, self.Py, self.rows, self.m
        if not len(pa):
            return np.zeros(self.C.shape)
        cx, cy = Px[self.ar, choice], Py[self.ar, choice]
        if moved is None or not rows:
            ra = rb = slice(None)
            rows["a"], rows["b"] = np.empty((len(pa), m)), np.empty((len(pa), m))
            self.V = None
        else:
            ra, rb = self.pairs_of("b", moved), self.pairs_of("a", moved)
            old_a, old_b = rows["a"][ra], rows["b"][rb]
        rows["a"][ra] = selection_violation(np.hypot(Px[pa[ra]] - cx[pb[ra]][:, None],
                                                     Py[pa[ra]] - cy[pb[ra]][:, None]), self.lim)
        rows["b"][rb] = selection_violation(np.hypot(Px[pb[rb]] - cx[pa[rb]][:, None],
                                                     Py[pb[rb]] - cy[pa[rb]][:, None]), self.lim)
        size = self.n * m
        if self.V is None:
            # bincount is the fast scatter-add: one UAV is in many pairs
            V = np.bincount(self.flat_a, rows["a"].ravel(), minlength=size)
            V += np.bincount(self.flat_b, rows["b"].ravel(), minlength=size)
            self.V = V.reshape(self.n, m)
        else:
            fa = (pa[ra][:, None] * m + np.arange(m)).ravel()
            fb = (pb[rb][:, None] * m + np.arange(m)).ravel()
            delta = np.zeros(size)
            if len(fa):
                delta += np.bincount(fa, (rows["a"][ra] - old_a).ravel(), minlength=size)
            if len(fb):
                delta += np.bincount(fb, (rows["b"][rb] - old_b).ravel(), minlength=size)
            self.V = self.V + delta.reshape(self.n, m)
        return self.V

    def joint(self, choice):
        """(violation, det) of the joint objective for ``choice``."""
        pa, pb, ar = self.pa, self.pb, self.ar
        cx, cy = self.Px[ar, choice], self.Py[ar, choice]
        v = float(np.sum(selection_violation(np.hypot(cx[pa] - cx[pb], cy[pa] - cy[pb]),
                                             self.lim))) if len(pa) else 0.0
        return v, float(det_sym(self.obj.prior + np.sum(self.T[ar, choice], axis=0)))

    def run(self, rounds: int) -> np.ndarray:
        ar = self.ar
        idx = np.zeros(self.n, dtype=int)
        cur_v, cur_d = self.joint(idx)
        moved = None
        for _ in range(rounds):
            chosen = self.T[ar, idx]
            S = self.obj.prior + np.sum(chosen, axis=0)
            others = S[None, :] - chosen  # each UAV's det with the others' terms fixed
            sxy = others[:, 1, None] + self.Txy
            scores = (others[:, 0, None] + self.Txx) * (others[:, 2, None] + self.Tyy) - sxy * sxy
            V = self.violations(idx, moved)
            if V.any():
                ok = V <= V.min(axis=1, keepdims=True) + VIOLATION_TOL
                best = np.argmax(np.where(ok, scores, -np.inf), axis=1)
            else:  # (no candidate violates anything: the usual case, and the same choice)
                best = np.argmax(scores, axis=1)
            vb, vi = V[ar, best], V[ar, idx]
            sb, si = scores[ar, best], scores[ar, idx]
            improve = (vb < vi - VIOLATION_TOL) | ((vb <= vi + VIOLATION_TOL) & (sb > si))
            if not improve.any():
                break
            gain = (vi - vb) * HARD_WEIGHT + (sb - si)
            idx, cur_v, cur_d, moved = self.move(idx, best, improve, gain, cur_v, cur_d)
        return self.C[ar, idx]

    def move(self, idx, best, improve, gain, cur_v, cur_d):
        """Move the k best improvers together, halving k until the joint objective improves;
        k = 1 always does (an exact single-UAV improvement)."""
        order = np.argsort(-np.where(improve, gain, -np.inf), kind="stable")
        k = int(improve.sum())
        while k >= 1:
            trial = idx.copy()
            trial[order[:k]] = best[order[:k]]
            tv, td = self.joint(trial)
            if k == 1 or tv < cur_v - VIOLATION_TOL or (tv <= cur_v + VIOLATION_TOL and
                                                        td > cur_d):
                moved = order[:k][trial[order[:k]] != idx[order[:k]]]
                return trial, tv, td, moved
            k //= 2
        return idx, cur_v, cur_d, None  # (not reached: k = 1 always moves)
