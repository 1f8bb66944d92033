"""The fusion engine of R independent missions at once: grid filters and the fim planner
over runs (the Monte Carlo fast path), their inner loops compiled.

Every operation is the one the single-run code applies, the same floats in the same order,
so each run's estimates and headings are bit for bit those of ``GridEstimator`` and
``plan_fim`` (tests/test_batch.py checks it): the grids' likelihood, weights and zoom test
(``estimators.grid_compiled``) and the planner's candidates, joint choice and coordinate
ascent (``batch_kernels``) are numba loops over runs that repeat numpy's arithmetic. Where
their floats rest on the C library (log10, exp, cos, sin) a check at first use decides, and
numpy runs instead on a machine where they differ. A zoom rebuilds its grid through the
single-run code (with the compiled likelihood); the exhaustive joint grid of the runs whose
distance limits bind is the joint choice on a finer grid. The planner part covers N <= 3
(``plan_fim``'s joint-start regime); larger swarms take the one-run-at-a-time path.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from fusion import batch_kernels, batch_plan
from fusion.estimators import grid_compiled
from fusion.estimators.grid import GridEstimator, grid_loglik, grid_moments, weighted_moments
from fusion.fim import rank_one_entries, sym_terms
from fusion.planners.base import Limits, PlanRequest
from fusion.planners.constraints import (HARD_WEIGHT, VIOLATION_TOL, margin_violation,
                                         safety_margin, turn_window)
from fusion.planners.joint import exhaustive_count
from swarm.kernel.channel import LN10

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
        # the compiled kernels where they give numpy's floats on this machine (checked once)
        self.compiled = grid_compiled.exact()
        add = grid_compiled.add_grid_loglik_compiled if self.compiled else None
        self.filters = [GridEstimator(channel, area, size, storage=(
            self.logp[r], self.xs[r], self.ys[r], self.cellvar[r]), add_loglik=add)
            for r in range(runs)]

    def update(self, positions, rss) -> None:
        """One step's samples of every run: positions (R, m, 2), rss (R, m)."""
        if self.compiled:
            grid_compiled.add_grid_loglik_runs(self.logp, self.xs, self.ys, positions, rss,
                                               self._ch)
        else:
            for a in range(0, len(self.filters), self.BLOCK):
                b = a + self.BLOCK
                self.logp[a:b] += grid_loglik(self.xs[a:b], self.ys[a:b], positions[a:b],
                                              rss[a:b], self._ch)
        for f, p, z in zip(self.filters, positions, rss):
            f.remember(p, z)
        # A filter zooms when its support fills less than half its box along an axis: check
        # all at once, let the (few) that do rebuild through the single-run code.
        for r in np.flatnonzero(self.zooming()):
            self.filters[r].zoom()

    def zooming(self) -> np.ndarray:
        """(R,) the filters whose ``zoom`` would do anything."""
        n, support = self._n, self.filters[0].support_nats
        if self.compiled:
            return grid_compiled.zooming_runs(self.logp, n, support)
        keep = (self.logp > np.max(self.logp, axis=1, keepdims=True) - support)
        keep = keep.reshape(len(self.filters), n, n)
        return _may_zoom(keep.any(axis=2), n) | _may_zoom(keep.any(axis=1), n)

    def moments(self):
        """(R, 2) estimates and (R, 2, 2) covariances, exactly as each filter reports them."""
        if self.compiled:
            return weighted_moments(grid_compiled.posterior_weights(self.logp), self.xs,
                                    self.ys, self.cellvar)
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

    def rows(self, rows) -> "BatchRequest":
        """The request of some runs only."""
        return BatchRequest(self.positions[rows], self.headings[rows], self.estimate[rows],
                            self.prior_information[rows], self.exponent, self.d0_m,
                            self.sigma_db, self.limits)

    def one(self, r: int) -> PlanRequest:
        return PlanRequest(positions=self.positions[r], headings=self.headings[r],
                           estimate=self.estimate[r],
                           prior_information=self.prior_information[r],
                           exponent=self.exponent, d0_m=self.d0_m, sigma_db=self.sigma_db,
                           limits=self.limits)

    def candidate_constants(self) -> tuple:
        """(v T, -10 lambda / ln 10, d0^2, 1 / sigma^2): ``rank_one_entries``' constants, as
        it computes them."""
        return (self.limits.step_m, -10.0 * self.exponent / LN10, self.d0_m * self.d0_m,
                1.0 / (self.sigma_db * self.sigma_db))

    def candidates(self, headings):
        """Waypoints and FIM terms of candidate headings (R, N, M), entry by entry:
        (x, y), (xx, xy, yy), each (R, N, M) (``next_positions`` and ``rank_one_terms``'
        floats)."""
        step = self.limits.step_m
        if batch_kernels.exact():
            return batch_kernels.candidate_terms(self.positions, np.ascontiguousarray(headings),
                                                 self.estimate, *self.candidate_constants())
        px = self.positions[:, :, None, 0] + step * np.cos(headings)
        py = self.positions[:, :, None, 1] + step * np.sin(headings)
        t = rank_one_entries(self.estimate[:, None, None, 0], self.estimate[:, None, None, 1],
                             px, py, self.exponent, self.d0_m, self.sigma_db)
        return (px, py), t


def _limits(limits: Limits) -> tuple:
    """(r_min, r_max, r_min + margin, r_max - margin, HARD_WEIGHT): ``selection_violation``'s
    constants, as it computes them."""
    margin = safety_margin(limits)
    return (limits.r_min_m, limits.r_max_m, limits.r_min_m + margin, limits.r_max_m - margin,
            HARD_WEIGHT)


def _chosen(cands, idx) -> np.ndarray:
    """The headings (R, N) at chosen indices (R, N) of candidates (R, N, M)."""
    return np.take_along_axis(cands, idx[:, :, None], axis=2)[:, :, 0]


def _joint_grid_best(req: BatchRequest, count: int) -> np.ndarray:
    """``planners.joint.joint_grid_best`` for every run: (R, N) headings."""
    cands = turn_window(req.headings, req.limits.max_turn_rad, count)
    (px, py), (txx, txy, tyy) = req.candidates(cands)
    idx = batch_kernels.joint_choice(px, py, txx, txy, tyy, req.prior, *_limits(req.limits),
                                     VIOLATION_TOL)
    return _chosen(cands, idx)


def _sequential_ascent(req: BatchRequest, cands, headings, sweeps: int = 50) -> np.ndarray:
    """``planners.ascent.sequential_ascent`` for every run (a run stops at the sweep that
    changes nothing, as the single-run code does)."""
    C = np.concatenate([headings[:, :, None], cands], axis=2)
    (px, py), (txx, txy, tyy) = req.candidates(C)
    idx = batch_kernels.sequential_ascent(px, py, txx, txy, tyy, req.prior,
                                          *_limits(req.limits), VIOLATION_TOL, sweeps)
    return _chosen(C, idx)


@lru_cache(maxsize=16)
def _windows(phi: float, grid_count: int, refine: int):
    """The turn windows' offsets as ``turn_window`` and the refinements lay them: (coarse 9,
    exhaustive, fine ``grid_count``) and (refine, 21), each width a tenth of the last."""
    width = 2 * phi / (grid_count - 1)
    rounds = []
    for _ in range(refine):
        rounds.append(np.linspace(-width, width, 21))
        width /= 10.0
    return ((np.linspace(-phi, phi, 9), np.linspace(-phi, phi, exhaustive_count(phi)),
             np.linspace(-phi, phi, grid_count)), np.array(rounds).reshape(refine, 21))


def plan_fim_batch(req: BatchRequest, grid_count: int = 81, refine: int = 3) -> np.ndarray:
    """``plan_fim`` for every run (N <= 3): (R, N) headings, bit for bit; in one compiled call
    (``batch_plan``) where the compiled candidates are numpy's floats."""
    runs, n = req.headings.shape
    if n > BATCH_MAX_UAVS:
        raise ValueError(f"the batched planner covers N <= {BATCH_MAX_UAVS} UAVs")
    phi = req.limits.max_turn_rad
    if batch_kernels.exact():
        windows, rounds = _windows(phi, grid_count, refine)
        return batch_plan.plan_runs(req.positions, np.ascontiguousarray(req.headings),
                                    req.estimate, req.prior, req.candidate_constants(), phi,
                                    windows, rounds, _limits(req.limits), VIOLATION_TOL, 50)
    start = _joint_grid_best(req, 9)
    bind = np.flatnonzero(margin_violation(req.positions, start, req.limits) > 0)
    if len(bind):  # distance limits bind: plan_exhaustive's fine joint grid, for those runs
        start[bind] = _joint_grid_best(req.rows(bind), exhaustive_count(phi))
    h = _sequential_ascent(req, turn_window(req.headings, phi, grid_count), start)
    lo, hi = req.headings - phi, req.headings + phi
    width = 2 * phi / (grid_count - 1)
    for _ in range(refine):
        local = h[:, :, None] + np.linspace(-width, width, 21)
        h = _sequential_ascent(req, np.clip(local, lo[:, :, None], hi[:, :, None]), h)
        width /= 10.0
    return h
