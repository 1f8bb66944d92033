"""The batched fim planner's inner loops compiled (numba): the joint choice of headings and
the sequential coordinate ascent of ``fusion.batch``, run by run, in the floats of the numpy
code they replace (``planners.joint.joint_best``, ``planners.ascent.sequential_ascent`` and
their array versions in ``fusion.batch``).

Every candidate arrives as arrays (R, N, M): its waypoint (x, y) and its information terms
(xx, xy, yy), computed by numpy as before; ``prior`` (R, 3) is the prior information's
terms. The floats, as numpy forms them:

- a pair's distance sqrt(dx^2 + dy^2) (joint choice: ``np.linalg.norm``) or hypot(dx, dy)
  (ascent: ``np.hypot``, the C library's, called here too where the distance matters);
- its ``selection_violation`` HARD (max(0, lo - d) + max(0, d - hi)) + (max(0, lo' - d) +
  max(0, d - hi')), (lo', hi') the limits moved in by the safety margin (numpy leaves out the
  r_max terms when no pair is near r_max: they are exact zeros then, the same floats);
- violations summed over pairs in order (0, 1), (0, 2), (1, 2) from zero, or over the other
  UAVs in index order from the first;
- det = (xx) (yy) - xy^2 of the prior plus the UAVs' terms added in UAV order (the joint
  choice), or of the prior plus the sum of the others' terms, plus the UAV's (the ascent);
- the first best score among the candidates whose violation is within ``tol`` of the least.

``candidate_terms`` computes those arrays themselves (waypoints through the C library's cos
and sin, numpy's below AVX-512, then ``fim.rank_one_entries``' arithmetic); ``exact()``
checks at first use that it gives numpy's bits on this machine.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numba import njit


@njit(inline="always")
def violation(d, lo, hi, lo_in, hi_in, hard):
    """``constraints.selection_violation`` of one distance: limits (lo, hi), the margin's
    (lo_in, hi_in) = (lo + margin, hi - margin)."""
    return (hard * (max(0.0, lo - d) + max(0.0, d - hi))
            + (max(0.0, lo_in - d) + max(0.0, d - hi_in)))


@njit(inline="always")
def better(score, best, best_score):
    """``np.argmax``'s rule scanning in order: a later candidate wins only when it scores
    more, or is the first NaN (a NaN is never beaten)."""
    if best < 0:
        return True
    if math.isnan(best_score):
        return False
    return score > best_score or math.isnan(score)


@njit(cache=True, nogil=True)
def pair_violations(px, py, lo, hi, lo_in, hi_in, hard):
    """(pairs, M, M) violation of every pair of UAVs (in order (0, 1), (0, 2), (1, 2)) over
    their candidates, one run: px, py (N, M)."""
    n, m = px.shape
    out = np.empty((n * (n - 1) // 2, m, m))
    p = 0
    for a in range(n):
        for b in range(a + 1, n):
            for i in range(m):
                for k in range(m):
                    ex, ey = px[a, i] - px[b, k], py[a, i] - py[b, k]
                    out[p, i, k] = violation(math.sqrt(ex * ex + ey * ey), lo, hi, lo_in,
                                             hi_in, hard)
            p += 1
    return out


@njit(inline="always")
def combination_violation(V, n, i0, i1, i2):
    """The violation of candidates (i0, i1, i2) of N <= 3 UAVs, pairs summed in order."""
    if n == 3:
        return (V[0, i0, i1] + V[1, i0, i2]) + V[2, i1, i2]
    if n == 2:
        return V[0, i0, i1]
    return 0.0


@njit(inline="always")
def least_violation(V, n, m):
    """The least violation over every combination of candidates."""
    m1, m2 = (m if n > 1 else 1), (m if n > 2 else 1)
    least = np.inf
    for i0 in range(m):
        for i1 in range(m1):
            for i2 in range(m2):
                least = min(least, combination_violation(V, n, i0, i1, i2))
    return least


@njit(inline="always")
def best_combination(V, txx, txy, tyy, prior, n, m, ceiling, out):
    """out (N,) = the first best-scoring combination whose violation is at most ``ceiling``
    (the terms summed as prior + UAV 0's + UAV 1's + UAV 2's, in that order)."""
    m1, m2 = (m if n > 1 else 1), (m if n > 2 else 1)
    best, best_score = -1, 0.0
    for i0 in range(m):
        axx, axy, ayy = prior[0] + txx[0, i0], prior[1] + txy[0, i0], prior[2] + tyy[0, i0]
        for i1 in range(m1):
            bxx, bxy, byy = axx, axy, ayy
            if n > 1:
                bxx, bxy, byy = bxx + txx[1, i1], bxy + txy[1, i1], byy + tyy[1, i1]
            for i2 in range(m2):
                if not combination_violation(V, n, i0, i1, i2) <= ceiling:
                    continue
                sxx, sxy, syy = bxx, bxy, byy
                if n > 2:
                    sxx, sxy, syy = sxx + txx[2, i2], sxy + txy[2, i2], syy + tyy[2, i2]
                s = sxx * syy - sxy * sxy
                if better(s, best, best_score):
                    best, best_score = (i0 * m1 + i1) * m2 + i2, s
                    out[0] = i0
                    if n > 1:
                        out[1] = i1
                    if n > 2:
                        out[2] = i2


@njit(cache=True, nogil=True)
def joint_choice(px, py, txx, txy, tyy, prior, lo, hi, lo_in, hi_in, hard, tol):
    """Every run's best combination of candidates among the least violating: (R, N) indices
    (``joint.joint_best`` with FIM terms; ``fusion.batch``'s coarse joint grid), N <= 3."""
    runs, n, m = px.shape
    out = np.zeros((runs, n), np.int64)
    for r in range(runs):
        V = pair_violations(px[r], py[r], lo, hi, lo_in, hi_in, hard)
        least = least_violation(V, n, m)
        best_combination(V, txx[r], txy[r], tyy[r], prior[r], n, m, least + tol, out[r])
    return out


@njit(inline="always")
def others_information(t, idx, j, n):
    """The sum of the other UAVs' chosen terms, in index order (``np.sum`` of n - 1 <= 2
    values), 0 when there are none."""
    s = 0.0
    first = True
    for o in range(n):
        if o != j:
            s = t[o, idx[o]] if first else s + t[o, idx[o]]
            first = False
    return s


@njit(inline="always")
def hypot_violation(dx, dy, lo, hi, lo_in, hi_in, hard):
    """``violation`` of the distance hypot(dx, dy): where the distance is clearly between
    the margin's limits every term is an exact zero, so 0 without the library call."""
    d2 = dx * dx + dy * dy
    if lo_in * lo_in * (1.0 + 1e-9) < d2 < hi_in * hi_in * (1.0 - 1e-9):
        return 0.0
    return violation(math.hypot(dx, dy), lo, hi, lo_in, hi_in, hard)


@njit(inline="always")
def candidate_violation(px, py, idx, j, k, n, lo, hi, lo_in, hi_in, hard):
    """UAV j's candidate k against the others' chosen waypoints, summed in index order."""
    v = 0.0
    for o in range(n):
        if o != j:
            v += hypot_violation(px[j, k] - px[o, idx[o]], py[j, k] - py[o, idx[o]], lo, hi,
                                 lo_in, hi_in, hard)
    return v


@njit(inline="always")
def ascent_step(px, py, txx, txy, tyy, prior, idx, j, viol, score, lims, tol):
    """UAV j's choice in a sweep (``constraints.ascent_choice``): True when it moved."""
    n, m = px.shape
    lo, hi, lo_in, hi_in, hard = lims
    bxx = prior[0] + others_information(txx, idx, j, n)
    bxy = prior[1] + others_information(txy, idx, j, n)
    byy = prior[2] + others_information(tyy, idx, j, n)
    least = np.inf
    for k in range(m):
        sxy = bxy + txy[j, k]
        score[k] = (bxx + txx[j, k]) * (byy + tyy[j, k]) - sxy * sxy
        viol[k] = candidate_violation(px, py, idx, j, k, n, lo, hi, lo_in, hi_in, hard)
        least = min(least, viol[k])
    best, best_score = -1, 0.0
    for k in range(m):
        if viol[k] <= least + tol and better(score[k], best, best_score):
            best, best_score = k, score[k]
    i = idx[j]
    if best != i and (viol[best] < viol[i] - tol or
                      (viol[best] <= viol[i] + tol and score[best] > score[i])):
        idx[j] = best
        return True
    return False


@njit(cache=True, nogil=True)
def sequential_ascent(px, py, txx, txy, tyy, prior, lo, hi, lo_in, hi_in, hard, tol,
                      sweeps):
    """Every run's coordinate ascent from candidate 0 (the incumbents), UAV after UAV, until
    a sweep changes nothing or ``sweeps`` are done: (R, N) chosen indices."""
    runs, n, m = px.shape
    out = np.zeros((runs, n), np.int64)
    viol, score = np.empty(m), np.empty(m)
    lims = (lo, hi, lo_in, hi_in, hard)
    for r in range(runs):
        idx = out[r]
        for _ in range(sweeps):
            changed = False
            for j in range(n):
                changed |= ascent_step(px[r], py[r], txx[r], txy[r], tyy[r], prior[r], idx, j,
                                       viol, score, lims, tol)
            if not changed:
                break
    return out


@njit(inline="always")
def fill_terms(positions, estimate, headings, consts, px, py, txx, txy, tyy):
    """One run's candidates (N, M): waypoints (x, y) from positions (N, 2) and information
    terms (xx, xy, yy) at the estimate (2,): ``next_positions`` and
    ``fim.rank_one_entries``, element by element in their floats (consts: step v T,
    c = -10 lambda / ln 10, d0^2, 1 / sigma^2)."""
    step_m, c, d0sq, inv_var = consts
    n, m = headings.shape
    for j in range(n):
        for k in range(m):
            h = headings[j, k]
            x = positions[j, 0] + step_m * math.cos(h)
            y = positions[j, 1] + step_m * math.sin(h)
            dx, dy = estimate[0] - x, estimate[1] - y
            d2 = dx * dx + dy * dy
            gx, gy = 0.0, 0.0
            if not d2 < d0sq:
                gx, gy = c * dx / d2, c * dy / d2
            px[j, k], py[j, k] = x, y
            txx[j, k] = gx * gx * inv_var
            txy[j, k] = gx * gy * inv_var
            tyy[j, k] = gy * gy * inv_var


@njit(cache=True, nogil=True)
def candidate_terms(positions, headings, estimate, step_m, c, d0sq, inv_var):
    """``fill_terms`` for every run: candidate headings (R, N, M) from positions (R, N, 2)
    at estimates (R, 2); ((x, y), (xx, xy, yy)), each (R, N, M)."""
    px, py = np.empty(headings.shape), np.empty(headings.shape)
    txx, txy, tyy = np.empty(headings.shape), np.empty(headings.shape), np.empty(headings.shape)
    for r in range(headings.shape[0]):
        fill_terms(positions[r], estimate[r], headings[r], (step_m, c, d0sq, inv_var), px[r],
                   py[r], txx[r], txy[r], tyy[r])
    return (px, py), (txx, txy, tyy)


@lru_cache(maxsize=1)
def exact() -> bool:
    """``candidate_terms`` gives numpy's floats on this machine (random candidates, headings
    far from zero, some waypoints inside d0 of the estimate)."""
    from fusion.fim import rank_one_entries
    from swarm.kernel.channel import LN10

    rng = np.random.default_rng(11)
    pos = rng.uniform(-8000.0, 8000.0, (8, 3, 2))
    heads = rng.uniform(-300.0, 300.0, (8, 3, 2730))  # 65 520 headings
    est = rng.uniform(-8000.0, 8000.0, (8, 2))
    est[0] = pos[0, 0] + 416.0 * np.array([np.cos(heads[0, 0, 0]), np.sin(heads[0, 0, 0])])
    px = pos[:, :, None, 0] + 416.0 * np.cos(heads)
    py = pos[:, :, None, 1] + 416.0 * np.sin(heads)
    want = (px, py, *rank_one_entries(est[:, None, None, 0], est[:, None, None, 1], px, py,
                                      3.0, 10.0, 3.0))
    (gx, gy), t = candidate_terms(pos, heads, est, 416.0, -10.0 * 3.0 / LN10, 100.0,
                                  1.0 / 9.0)
    return all(np.array_equal(a.view(np.int64), b.view(np.int64))
               for a, b in zip(want, (gx, gy, *t)))
