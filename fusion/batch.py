"""The fusion engine of R independent missions at once: grid filters and the fim planner as
array programs over runs (the Monte Carlo fast path).

Every operation is the one the single-run code applies, elementwise, with an extra leading
run axis, so each run's estimates and headings are bit for bit those of ``GridEstimator``
and ``plan_fim`` (tests/test_batch.py checks it). What is data dependent and rare (a grid
zoom, the fine joint grid when distance limits bind) runs through the single-run code for
the runs that need it. The planner part covers N <= 3 (``plan_fim``'s joint-start regime);
larger swarms take the one-run-at-a-time path.
"""

from __future__ import annotations

import numpy as np

from fusion.estimators.grid import GridEstimator, grid_loglik, grid_moments
from fusion.fim import rank_one_entries, sym_terms
from fusion.planners.base import Limits, PlanRequest
from fusion.planners.constraints import (VIOLATION_TOL, margin_violation, pick_least_violating,
                                         selection_violation, turn_window)
from fusion.planners.joint import plan_exhaustive

BATCH_MAX_UAVS = 3


class GridBatch:
    """R grid filters whose log-posteriors are the rows of one array."""

    BLOCK = 16  # runs per array operation: temporaries stay in cache

    def __init__(self, channel, area, runs: int, size: int = 64):
        self._ch = channel
        self._n = size
        self.logp = np.empty((runs, size * size))
        self.xs = np.empty((runs, size))
        self.ys = np.empty((runs, size))
        self.cellvar = np.empty((runs, 2))
        self.filters = [GridEstimator(channel, area, size, storage=(
            self.logp[r], self.xs[r], self.ys[r], self.cellvar[r])) for r in range(runs)]

    def update(self, positions, rss) -> None:
        """One step's samples of every run: positions (R, m, 2), rss (R, m)."""
        n, runs = self._n, len(self.filters)
        xs, ys = self.xs, self.ys
        for a in range(0, runs, self.BLOCK):
            b = a + self.BLOCK
            self.logp[a:b] += grid_loglik(xs[a:b], ys[a:b], positions[a:b], rss[a:b], self._ch)
        for f, p, z in zip(self.filters, positions, rss):
            f.remember(p, z)
        # A filter zooms when its support fills less than half its box along an axis: check
        # all at once, let the (few) that do rebuild through the single-run code.
        support = self.filters[0].support_nats
        keep = (self.logp > np.max(self.logp, axis=1, keepdims=True) - support)
        keep = keep.reshape(runs, n, n)
        for r in np.flatnonzero(_may_zoom(keep.any(axis=2), n) | _may_zoom(keep.any(axis=1), n)):
            self.filters[r].zoom()

    def moments(self):
        """(R, 2) estimates and (R, 2, 2) covariances, exactly as each filter reports them."""
        return grid_moments(self.logp, self.xs, self.ys, self.cellvar)


def _may_zoom(mask, n: int) -> np.ndarray:
    """Runs whose support, padded by one cell as ``GridEstimator.zoom`` pads it, spans at
    most half the grid along this axis: the runs whose ``zoom`` would do anything."""
    any_ = mask.any(axis=1)
    first = np.argmax(mask, axis=1)
    last = n - 1 - np.argmax(mask[:, ::-1], axis=1)
    span = np.minimum(last + 2, n) - np.maximum(first - 1, 0)
    return any_ & (span * 2 <= n)


# -- the fim planner over runs (N <= 3) -----------------------------------------------------
class BatchRequest:
    """``PlanRequest`` with a leading run axis: positions (R, N, 2), headings (R, N),
    estimate (R, 2), prior_information (R, 2, 2)."""

    def __init__(self, positions, headings, estimate, prior_information, exponent, d0_m,
                 sigma_db, limits: Limits):
        self.positions, self.headings = positions, headings
        self.estimate, self.prior_information = estimate, prior_information
        self.exponent, self.d0_m, self.sigma_db, self.limits = exponent, d0_m, sigma_db, limits
        self.prior = sym_terms(prior_information)

    def one(self, r: int) -> PlanRequest:
        return PlanRequest(positions=self.positions[r], headings=self.headings[r],
                           estimate=self.estimate[r],
                           prior_information=self.prior_information[r],
                           exponent=self.exponent, d0_m=self.d0_m, sigma_db=self.sigma_db,
                           limits=self.limits)

    def candidates(self, headings):
        """Waypoints and FIM terms of candidate headings (R, N, M), entry by entry:
        (x, y), (xx, xy, yy), each (R, N, M) (``next_positions`` and ``rank_one_terms``'
        floats)."""
        step = self.limits.step_m
        px = self.positions[:, :, None, 0] + step * np.cos(headings)
        py = self.positions[:, :, None, 1] + step * np.sin(headings)
        t = rank_one_entries(self.estimate[:, None, None, 0], self.estimate[:, None, None, 1],
                             px, py, self.exponent, self.d0_m, self.sigma_db)
        return (px, py), t


def _joint_grid_best(req: BatchRequest, count: int) -> np.ndarray:
    """``planners.joint.joint_grid_best`` for every run: (R, N) headings (each information entry
    as its own contiguous array, the same operations per combination)."""
    runs, n = req.headings.shape
    cands = turn_window(req.headings, req.limits.max_turn_rad, count)
    (px, py), T = req.candidates(cands)

    def along(j, arr):
        shape = [runs] + [1] * n
        shape[1 + j] = count
        return arr.reshape(shape)

    total = [req.prior[:, e].reshape((runs,) + (1,) * n) for e in range(3)]
    for j in range(n):
        total = [total[e] + along(j, T[e][:, j]) for e in range(3)]
    score = total[0] * total[2] - total[1] * total[1]
    viol = np.zeros((runs,) + (count,) * n)
    for a in range(n):
        for b in range(a + 1, n):
            ex = px[:, a, :, None] - px[:, b, None, :]
            ey = py[:, a, :, None] - py[:, b, None, :]
            d = np.sqrt(ex * ex + ey * ey)  # np.linalg.norm's floats
            shape = [runs] + [1] * n
            shape[1 + a] = count
            shape[1 + b] = count
            viol = viol + selection_violation(d, req.limits).reshape(shape)
    score = np.broadcast_to(score, viol.shape)
    flat = pick_least_violating(viol.reshape(runs, -1), score.reshape(runs, -1))
    idx = np.unravel_index(flat, (count,) * n)
    return np.stack([cands[np.arange(runs), j, idx[j]] for j in range(n)], axis=1)


def _sequential_ascent(req: BatchRequest, cands, headings, sweeps: int = 50) -> np.ndarray:
    """``planners.ascent.sequential_ascent`` for every run. A run whose sweep changed nothing is
    at a fixed point, where the single-run code stops: later sweeps leave it out."""
    lim = req.limits
    runs, n = headings.shape
    C = np.concatenate([headings[:, :, None], cands], axis=2)
    (Px, Py), (Txx, Txy, Tyy) = req.candidates(C)
    idx = np.zeros((runs, n), dtype=int)
    others = [np.array([o for o in range(n) if o != j], dtype=int) for j in range(n)]
    act = np.arange(runs)
    for _ in range(sweeps):
        if not len(act):
            break
        ia = idx[act]
        axx, axy, ayy, ax, ay = Txx[act], Txy[act], Tyy[act], Px[act], Py[act]
        pxx, pxy, pyy = req.prior[act, 0], req.prior[act, 1], req.prior[act, 2]
        ra = np.arange(len(act))
        changed = np.zeros(len(act), bool)
        for j in range(n):
            o = others[j]
            at = (ra[:, None], o[None, :], ia[:, o])  # the others' chosen candidates
            bxx = (pxx + np.sum(axx[at], axis=1))[:, None]
            bxy = (pxy + np.sum(axy[at], axis=1))[:, None]
            byy = (pyy + np.sum(ayy[at], axis=1))[:, None]
            sxy = bxy + axy[:, j]
            score = (bxx + axx[:, j]) * (byy + ayy[:, j]) - sxy * sxy
            viol = None  # summed over the others in order, as np.sum does for a few terms
            for q in o:
                cq = ia[:, q]
                v = selection_violation(np.hypot(ax[:, j] - ax[ra, q, cq][:, None],
                                                 ay[:, j] - ay[ra, q, cq][:, None]), lim)
                viol = v if viol is None else viol + v
            if viol is None:
                viol = np.zeros(score.shape)
            k = pick_least_violating(viol, score)
            i = ia[:, j]
            vk, vi, sk, si = viol[ra, k], viol[ra, i], score[ra, k], score[ra, i]
            move = (k != i) & ((vk < vi - VIOLATION_TOL) |
                               ((vk <= vi + VIOLATION_TOL) & (sk > si)))
            ia[move, j] = k[move]
            changed |= move
        idx[act] = ia
        act = act[changed]
    rr = np.arange(runs)[:, None]
    return C[rr, np.arange(n)[None, :], idx]


def plan_fim_batch(req: BatchRequest, grid_count: int = 81, refine: int = 3) -> np.ndarray:
    """``plan_fim`` for every run (N <= 3): (R, N) headings, bit for bit."""
    runs, n = req.headings.shape
    if n > BATCH_MAX_UAVS:
        raise ValueError(f"the batched planner covers N <= {BATCH_MAX_UAVS} UAVs")
    phi = req.limits.max_turn_rad
    start = _joint_grid_best(req, 9)
    for r in np.flatnonzero(margin_violation(req.positions, start, req.limits) > 0):
        start[r] = plan_exhaustive(req.one(r))  # distance limits bind: the fine joint grid
    h = _sequential_ascent(req, turn_window(req.headings, phi, grid_count), start)
    lo, hi = req.headings - phi, req.headings + phi
    width = 2 * phi / (grid_count - 1)
    for _ in range(refine):
        local = h[:, :, None] + np.linspace(-width, width, 21)
        h = _sequential_ascent(req, np.clip(local, lo[:, :, None], hi[:, :, None]), h)
        width /= 10.0
    return h
