"""Compiled coordinate ascent (numba): the planner's inner loops past three UAVs.

Both take candidates (n, m) (waypoints ``Px``, ``Py``, information terms ``Txx``, ``Txy``,
``Tyy``; column 0 the incumbent), keep the least-violation rule of ``constraints``
(violation first, then det, the incumbent winning ties) and sum a UAV's violation over its
near neighbours only (CSR ``start``, ``nbr``: the pairs that cannot come near a distance
limit contribute exact zeros).

- ``parallel_rounds``: every UAV moves at once (the live planner's ascent, ``ascent``'s
  ``parallel_ascent``);
- ``sweep_until_still``: one UAV at a time, as ``ascent.sequential_ascent`` (the multi-start
  reference's ascent at sizes where numpy's would take minutes).

Compiled once per installed tree (``cache=True`` keeps the machine code beside this file);
``warm_up`` lets a fusion compile or load it before its first step.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def candidate_violation(px, py, qx, qy, r_min, r_max, margin, hard):
    """``selection_violation`` of one pair at waypoints (px, py) and (qx, qy)."""
    dx, dy = px - qx, py - qy
    d = np.sqrt(dx * dx + dy * dy)
    return (hard * (max(0.0, r_min - d) + max(0.0, d - r_max))
            + max(0.0, r_min + margin - d) + max(0.0, d - (r_max - margin)))


@njit(cache=True, nogil=True)
def chosen_information(Txx, Txy, Tyy, prior, idx):
    """(xx, xy, yy) of the prior plus every UAV's chosen candidate's information term."""
    sxx, sxy, syy = prior[0], prior[1], prior[2]
    for i in range(len(idx)):
        sxx += Txx[i, idx[i]]
        sxy += Txy[i, idx[i]]
        syy += Tyy[i, idx[i]]
    return sxx, sxy, syy


@njit(cache=True, nogil=True)
def sweep_until_still(Px, Py, Txx, Txy, Tyy, prior, start, nbr, idx, r_min, r_max, margin,
                      hard, tol, sweeps):
    """Sweeps of coordinate ascent over candidates (n, m) from the choice ``idx`` (n,),
    changed in place, until a sweep changes nothing or ``sweeps`` are done. ``prior`` (3,)
    the prior information's (xx, xy, yy); UAV j's near neighbours are
    ``nbr[start[j]:start[j + 1]]``."""
    n, m = Px.shape
    viol = np.empty(m)
    score = np.empty(m)
    for _ in range(sweeps):
        sxx, sxy, syy = chosen_information(Txx, Txy, Tyy, prior, idx)
        changed = False
        for j in range(n):
            c = idx[j]
            bxx, bxy, byy = sxx - Txx[j, c], sxy - Txy[j, c], syy - Tyy[j, c]
            least = np.inf
            for k in range(m):
                exy = bxy + Txy[j, k]
                score[k] = (bxx + Txx[j, k]) * (byy + Tyy[j, k]) - exy * exy
                v = 0.0
                for e in range(start[j], start[j + 1]):
                    i = nbr[e]
                    v += candidate_violation(Px[j, k], Py[j, k], Px[i, idx[i]], Py[i, idx[i]],
                                             r_min, r_max, margin, hard)
                viol[k] = v
                least = min(least, v)
            best = -1
            for k in range(m):  # the first best-scoring of the least violating
                if viol[k] <= least + tol and (best < 0 or score[k] > score[best]):
                    best = k
            if best != c and (viol[best] < viol[c] - tol or
                              (viol[best] <= viol[c] + tol and score[best] > score[c])):
                sxx += Txx[j, best] - Txx[j, c]
                sxy += Txy[j, best] - Txy[j, c]
                syy += Tyy[j, best] - Tyy[j, c]
                idx[j] = best
                changed = True
        if not changed:
            break
    return idx


@njit(cache=True, nogil=True)
def joint_objective(Px, Py, Txx, Txy, Tyy, prior, pa, pb, idx, r_min, r_max, margin, hard):
    """(violation over the near pairs ``pa``, ``pb``, det) of the choice ``idx``."""
    v = 0.0
    for e in range(len(pa)):
        a, b = pa[e], pb[e]
        v += candidate_violation(Px[a, idx[a]], Py[a, idx[a]], Px[b, idx[b]], Py[b, idx[b]],
                                 r_min, r_max, margin, hard)
    sxx, sxy, syy = chosen_information(Txx, Txy, Tyy, prior, idx)
    return v, sxx * syy - sxy * sxy


@njit(cache=True, nogil=True)
def add_violation_of(V, Px, Py, start, nbr, j, qx, qy, sign, r_min, r_max, margin, hard):
    """Add ``sign`` times the violation against UAV j at (qx, qy) to its neighbours' rows."""
    m = V.shape[1]
    for e in range(start[j], start[j + 1]):
        i = nbr[e]
        for k in range(m):
            V[i, k] += sign * candidate_violation(Px[i, k], Py[i, k], qx, qy, r_min, r_max,
                                                  margin, hard)


@njit(cache=True, nogil=True)
def best_responses(Txx, Txy, Tyy, prior, V, idx, tol, hard):
    """Every UAV's best candidate given the others' ``idx``, whether it improves on the
    incumbent, and by how much (violation weighted ``hard``, then det)."""
    n, m = Txx.shape
    sxx, sxy, syy = chosen_information(Txx, Txy, Tyy, prior, idx)
    best = np.empty(n, np.int64)
    improve = np.zeros(n, np.bool_)
    gain = np.full(n, -np.inf)
    for i in range(n):
        c = idx[i]
        oxx, oxy, oyy = sxx - Txx[i, c], sxy - Txy[i, c], syy - Tyy[i, c]
        least = np.inf
        for k in range(m):
            least = min(least, V[i, k])
        b, sb, si = -1, -np.inf, 0.0
        for k in range(m):
            exy = oxy + Txy[i, k]
            s = (oxx + Txx[i, k]) * (oyy + Tyy[i, k]) - exy * exy
            if k == c:
                si = s
            if V[i, k] <= least + tol and (b < 0 or s > sb):
                b, sb = k, s
        best[i] = b
        vb, vi = V[i, b], V[i, c]
        if vb < vi - tol or (vb <= vi + tol and sb > si):
            improve[i] = True
            gain[i] = (vi - vb) * hard + (sb - si)
    return best, improve, gain


@njit(cache=True, nogil=True)
def parallel_rounds(Px, Py, Txx, Txy, Tyy, prior, pa, pb, start, nbr, rounds, r_min, r_max,
                    margin, hard, tol):
    """Coordinate ascent where every UAV moves at once, from the incumbents (column 0).

    Each round every UAV finds its best candidate given the others; the improvers move
    together if that improves the joint objective (violation first, then det), else the
    best half of them by gain, quarter, ... down to the single best, whose move alone is an
    exact improvement. Returns the chosen column of every UAV."""
    n, m = Px.shape
    idx = np.zeros(n, np.int64)
    V = np.zeros((n, m))
    for j in range(n):
        add_violation_of(V, Px, Py, start, nbr, j, Px[j, 0], Py[j, 0], 1.0, r_min, r_max,
                         margin, hard)
    cur_v, cur_d = joint_objective(Px, Py, Txx, Txy, Tyy, prior, pa, pb, idx, r_min, r_max,
                                   margin, hard)
    for _ in range(rounds):
        best, improve, gain = best_responses(Txx, Txy, Tyy, prior, V, idx, tol, hard)
        k = int(np.sum(improve))
        if k == 0:
            break
        order = np.argsort(-gain, kind="mergesort")  # (stable: ties by index)
        while True:
            trial = idx.copy()
            for t in range(k):
                trial[order[t]] = best[order[t]]
            tv, td = joint_objective(Px, Py, Txx, Txy, Tyy, prior, pa, pb, trial, r_min,
                                     r_max, margin, hard)
            if k == 1 or tv < cur_v - tol or (tv <= cur_v + tol and td > cur_d):
                break
            k //= 2
        for t in range(k):
            j = order[t]
            if trial[j] != idx[j]:
                add_violation_of(V, Px, Py, start, nbr, j, Px[j, idx[j]], Py[j, idx[j]],
                                 -1.0, r_min, r_max, margin, hard)
                add_violation_of(V, Px, Py, start, nbr, j, Px[j, trial[j]], Py[j, trial[j]],
                                 1.0, r_min, r_max, margin, hard)
        idx, cur_v, cur_d = trial, tv, td
    return idx


def warm_up() -> None:
    """Compile (or load the cached machine code of) both ascents on a two-UAV problem."""
    z, pair = np.zeros((2, 2)), np.array([0], dtype=np.int64)
    start, nbr = np.array([0, 1, 2], dtype=np.int64), np.array([1, 0], dtype=np.int64)
    parallel_rounds(z, z, z, z, z, np.ones(3), pair, pair + 1, start, nbr, 1, 0.0, 1.0, 0.0,
                    1.0, 1e-6)
    sweep_until_still(z, z, z, z, z, np.ones(3), start, nbr, np.zeros(2, dtype=np.int64), 0.0,
                      1.0, 0.0, 1.0, 1e-6, 1)
