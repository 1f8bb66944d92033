"""``plan_fim`` of every run in one compiled call: ``fusion.batch``'s planner where
``batch_kernels.exact()`` holds (its candidates are numpy's floats on this machine).

Run by run, the stages of ``fusion.batch.plan_fim_batch`` with its floats: the coarse joint
grid (9 headings a UAV), the exhaustive one-degree joint grid when the coarse choice intrudes
on a distance limit's margin (its violation > 0: the same test as ``margin_violation``'s, the
same pair distances), the coordinate ascent on the fine turn window, and its refinements on
21 headings clipped to the turn window. Turn windows are the request's headings plus numpy's
``linspace`` offsets, given here; the clip is ``np.clip``'s (min(max(x, lo), hi), the bound
when equal). No array crosses into Python between stages.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fusion.batch_kernels import (ascent_step, best_combination, combination_violation,
                                  fill_terms, least_violation, pair_violations)


@njit(inline="always")
def joint_stage(pos, est, prior, heads, offsets, consts, lims, tol, work, out):
    """The best combination on the windows heads + offsets (N, M), least violating first:
    its headings into ``out`` (N,); returns its violation."""
    C, px, py, txx, txy, tyy = work
    n, m = C.shape
    for j in range(n):
        for k in range(m):
            C[j, k] = heads[j] + offsets[k]
    fill_terms(pos, est, C, consts, px, py, txx, txy, tyy)
    V = pair_violations(px, py, *lims)
    idx = np.zeros(n, np.int64)
    best_combination(V, txx, txy, tyy, prior, n, m, least_violation(V, n, m) + tol, idx)
    for j in range(n):
        out[j] = C[j, idx[j]]
    return combination_violation(V, n, idx[0], idx[min(1, n - 1)], idx[min(2, n - 1)])


@njit(inline="always")
def ascent_stage(pos, est, prior, incumbent, base, offsets, bounds, consts, lims, tol, sweeps,
                 work, out):
    """Coordinate ascent from ``incumbent`` (N,) over it and base + offsets (clipped to
    ``bounds`` = (lo, hi) per UAV when given): the chosen headings into ``out``."""
    C, px, py, txx, txy, tyy = work
    n, m = C.shape
    lo, hi = bounds
    for j in range(n):
        C[j, 0] = incumbent[j]
        for k in range(m - 1):
            h = base[j] + offsets[k]
            if lo.size:
                h = h if h > lo[j] else lo[j]  # np.clip: max, then min
                h = h if h < hi[j] else hi[j]
            C[j, k + 1] = h
    fill_terms(pos, est, C, consts, px, py, txx, txy, tyy)
    idx = np.zeros(n, np.int64)
    viol, score = np.empty(m), np.empty(m)
    for _ in range(sweeps):
        changed = False
        for j in range(n):
            changed |= ascent_step(px, py, txx, txy, tyy, prior, idx, j, viol, score, lims,
                                   tol)
        if not changed:
            break
    for j in range(n):
        out[j] = C[j, idx[j]]


@njit(inline="always")
def buffers(n, m):
    """Candidates' headings, waypoints and terms of one run: six (N, M) arrays."""
    return (np.empty((n, m)), np.empty((n, m)), np.empty((n, m)), np.empty((n, m)),
            np.empty((n, m)), np.empty((n, m)))


@njit(cache=True, nogil=True)
def plan_runs(positions, headings, estimate, prior, consts, phi, windows, refines, lims,
              tol, sweeps):
    """(R, N) headings: ``plan_fim_batch`` of positions (R, N, 2), headings (R, N), estimates
    (R, 2), priors' terms (R, 3). ``windows`` = (coarse, exhaustive, fine) offsets across
    the turn window, ``refines`` (rounds, 21) the refinements' offsets; ``lims`` the
    violation's constants, ``consts`` the candidates' (``fill_terms``)."""
    runs, n = headings.shape
    coarse, exhaustive, fine = windows
    work = (buffers(n, coarse.size), buffers(n, exhaustive.size), buffers(n, fine.size + 1),
            buffers(n, refines.shape[1] + 1))
    out = np.empty((runs, n))
    start, h = np.empty(n), np.empty(n)
    none = (np.empty(0), np.empty(0))
    for r in range(runs):
        pos, est, pri, heads = positions[r], estimate[r], prior[r], headings[r]
        if joint_stage(pos, est, pri, heads, coarse, consts, lims, tol, work[0], start) > 0:
            joint_stage(pos, est, pri, heads, exhaustive, consts, lims, tol, work[1], start)
        ascent_stage(pos, est, pri, start, heads, fine, none, consts, lims, tol, sweeps,
                     work[2], h)
        bounds = (heads - phi, heads + phi)
        for w in range(refines.shape[0]):
            ascent_stage(pos, est, pri, h.copy(), h.copy(), refines[w], bounds, consts, lims,
                         tol, sweeps, work[3], h)
        out[r] = h
    return out
