"""The grid filter's log-likelihood and posterior weights compiled (numba), bit for bit the
numpy code of ``fusion.estimators.grid``: the Monte Carlo path (``fusion.batch``) updates and
rebuilds its grids with these.

``grid_loglik``'s floats, per cell and sample: the offsets x - u in float64 rounded to
float32 and squared, the two squares added, clamped at d0^2, log10, plus q, squared; summed
in float32 over up to 64 samples in sample order (numpy reduces a non-contiguous axis by
adding whole planes one after the other), each such sum added in float64, times a constant,
added to the log-posterior. ``add_loglik`` does those operations in that order, cell by
cell, and leaves out the rows whose log-posterior is -inf throughout (outside the disc: -inf
plus any finite number is -inf). Always clamping is the same floats as numpy's clamping only when
some cell may need it: without it every d^2 is already at least d0^2.

Two operations are not numpy's own: float32 log10 and float64 exp, which numpy leaves to
the C library on x86-64 below AVX-512; ``fusion.clib`` repeats glibc's operation by
operation, as loops the compiler vectorises where the library call is not
(``posterior_weights`` is exp(logp - max)). Another C library or numpy's AVX-512 loops give
other bits: ``exact()`` checks at first use that these kernels reproduce numpy on this
machine, and the batch uses numpy where they do not.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numba import njit

from fusion.clib import exp_main, exp_path, log10f, log10f_array, log10f_from_one

CHUNK = 64  # samples per float32 sum, as grid_loglik


@njit(inline="always")
def square_offsets(cells, points, out):
    """out (m, n): float32 squares of float32(cell - point), grid_loglik's dx^2 (or dy^2)."""
    for s in range(points.size):
        for i in range(cells.size):
            a = np.float32(cells[i] - points[s])
            out[s, i] = a * a


@njit(inline="always")
def finite_rows(logp, n):
    """[first, last + 1) of the rows of a grid (n*n,) that hold a cell above -inf."""
    lo, hi = 0, n
    while lo < hi and np.max(logp[lo * n:(lo + 1) * n]) == -np.inf:
        lo += 1
    while hi > lo and np.max(logp[(hi - 1) * n:hi * n]) == -np.inf:
        hi -= 1
    return lo, hi


def row_sums(log):
    """``sums(part, dx2, dy2, q, s0, s1, j, d0sq)``: part (n,) = the float32 sum, in sample
    order from the first (numpy's sum starts from it: 0 + t = t), of the terms
    (log(max(dy2 + dx2, d0sq)) + q)^2 of samples s0..s1-1 (s1 > s0) along row j; two samples
    a pass, half the loads and stores of ``part``. Made for each log10f, so that its loops
    are straight-line code the compiler vectorises."""
    @njit(inline="always")
    def term(dx2, dy2, q, d0sq):
        t = log(max(dy2 + dx2, d0sq)) + q
        return t * t

    @njit(inline="always")
    def sums(part, dx2, dy2, q, s0, s1, j, d0sq):
        s = s0
        if s1 - s0 >= 2:
            ra, rb, da, db, qa, qb = dx2[s], dx2[s + 1], dy2[s, j], dy2[s + 1, j], q[s], q[s + 1]
            for i in range(part.size):
                part[i] = term(ra[i], da, qa, d0sq) + term(rb[i], db, qb, d0sq)
            s += 2
        else:
            ra, da, qa = dx2[s], dy2[s, j], q[s]
            for i in range(part.size):
                part[i] = term(ra[i], da, qa, d0sq)
            s += 1
        while s + 1 < s1:
            ra, rb, da, db, qa, qb = dx2[s], dx2[s + 1], dy2[s, j], dy2[s + 1, j], q[s], q[s + 1]
            for i in range(part.size):
                part[i] = (part[i] + term(ra[i], da, qa, d0sq)) + term(rb[i], db, qb, d0sq)
            s += 2
        if s < s1:
            ra, da, qa = dx2[s], dy2[s, j], q[s]
            for i in range(part.size):
                part[i] += term(ra[i], da, qa, d0sq)
    return sums


row_sums_from_one = row_sums(log10f_from_one)  # every clamped d^2 at least 1 (d0 >= 1 m)
row_sums_any = row_sums(log10f)


@njit(inline="always")
def chunk_sums(part, dx2, dy2, q, s0, s1, j, d0sq, from_one):
    """``row_sums`` with the log10f for the clamp: the shorter one when d0sq >= 1."""
    if from_one:
        row_sums_from_one(part, dx2, dy2, q, s0, s1, j, d0sq)
    else:
        row_sums_any(part, dx2, dy2, q, s0, s1, j, d0sq)


@njit(cache=True, nogil=True)
def add_loglik(logp, xs, ys, px, py, q, d0sq, scale):
    """logp (n*n,) += grid_loglik of the samples at (px, py) (m,) with offsets q (m,)
    (float32), d0sq = float32(d0^2), scale = -0.5 (5 lambda / sigma)^2, on the grid of cell
    centres xs, ys (n,) (rows of constant y); rows all -inf left as they are."""
    n, m = xs.size, q.size
    if m == 0:
        return
    dx2 = np.empty((m, n), np.float32)
    dy2 = np.empty((m, n), np.float32)
    square_offsets(xs, px, dx2)
    square_offsets(ys, py, dy2)
    part = np.empty(n, np.float32)
    total = np.empty(n)
    lo, hi = finite_rows(logp, n)
    from_one = d0sq >= 1.0
    for j in range(lo, hi):
        chunk_sums(part, dx2, dy2, q, 0, min(CHUNK, m), j, d0sq, from_one)
        if m <= CHUNK:  # one float32 sum: the float64 total is it (0 + x = x)
            for i in range(n):
                logp[j * n + i] += np.float64(part[i]) * scale
            continue
        for i in range(n):
            total[i] = np.float64(part[i])
        for c0 in range(CHUNK, m, CHUNK):
            chunk_sums(part, dx2, dy2, q, c0, min(c0 + CHUNK, m), j, d0sq, from_one)
            for i in range(n):
                total[i] += np.float64(part[i])
        for i in range(n):
            logp[j * n + i] += total[i] * scale


@njit(cache=True, nogil=True)
def add_loglik_runs(logp, xs, ys, px, py, q, d0sq, scale):
    """``add_loglik`` for every run: logp (R, n*n), xs, ys (R, n), px, py, q (R, m)."""
    for r in range(logp.shape[0]):
        add_loglik(logp[r], xs[r], ys[r], px[r], py[r], q[r], d0sq, scale)


@njit(cache=True, nogil=True)
def posterior_weights(logp):
    """exp(logp - max(logp)) along the last axis: (R, n*n), as grid_moments' weights:
    ``clib.exp_main`` over every cell (a vectorised loop), then the few cells outside its
    range again (1 + d for the best cell and its ties, the library's exp below -512)."""
    runs, cells = logp.shape
    out = np.empty_like(logp)
    for r in range(runs):
        top = np.max(logp[r])
        for c in range(cells):
            out[r, c] = exp_main(logp[r, c] - top)
        for c in range(cells):
            d = logp[r, c] - top
            path = exp_path(d)
            if path == 1:
                out[r, c] = 1.0 + d
            elif path == 2:
                out[r, c] = math.exp(d)
    return out


@njit(inline="always")
def may_zoom(mask, n):
    """The support ``mask`` (n,) of one axis, padded by a cell as ``GridEstimator.zoom`` pads
    it, spans at most half the axis (there is a support)."""
    first, last = -1, -1
    for i in range(n):
        if mask[i]:
            last = i
            if first < 0:
                first = i
    return first >= 0 and (min(last + 2, n) - max(first - 1, 0)) * 2 <= n


@njit(cache=True, nogil=True)
def zooming_runs(logp, n, support):
    """(R,) the grids (R, n*n) whose ``zoom`` would do anything: whose cells within
    ``support`` nats of their best span at most half the grid along an axis."""
    out = np.zeros(logp.shape[0], np.bool_)
    rows, cols = np.empty(n, np.bool_), np.empty(n, np.bool_)
    for r in range(logp.shape[0]):
        floor = np.max(logp[r]) - support
        cols[:] = False
        for j in range(n):
            row = logp[r, j * n:(j + 1) * n]
            seen = False
            for i in range(n):  # (no branch: the compiler vectorises it)
                kept = row[i] > floor
                cols[i] |= kept
                seen |= kept
            rows[j] = seen
        out[r] = may_zoom(rows, n) or may_zoom(cols, n)
    return out


def loglik_constants(rss, channel):
    """(q (..., m) float32, float32(d0^2), scale): grid_loglik's per-sample offsets
    q = (rss - Pt + PL0) / (5 lambda) - log10 d0^2 and its factor -0.5 (5 lambda / sigma)^2,
    in its floats."""
    c = 5.0 * channel.path_loss_exponent
    d0sq = channel.d0_m * channel.d0_m
    q = (np.asarray(rss, float) - (channel.pt_dbm - channel.pl0_db)) / c - math.log10(d0sq)
    return q.astype(np.float32), np.float32(d0sq), -0.5 * (c / channel.sigma_db) ** 2


def probe_floats() -> np.ndarray:
    """Float32 values across every binade a clamped d^2 can take and every logf table
    interval, with random mantissas: where a different log10f would show."""
    rng = np.random.default_rng(20260101)
    lo, hi = np.float32(1e-4).view(np.uint32), np.float32(1e30).view(np.uint32)
    return rng.integers(lo, hi, 1 << 16, dtype=np.uint32).view(np.float32)


@lru_cache(maxsize=1)
def exact() -> bool:
    """These kernels give numpy's bits on this machine: log10f and the weights' exp on
    probe values, and a grid's log-likelihood (clamped samples, two sample chunks)."""
    x = probe_floats()
    got = np.empty_like(x)
    for from_one in (False, True):
        v = x[x >= 1.0] if from_one else x
        log10f_array(v, got[:v.size], from_one)
        if not np.array_equal(got[:v.size].view(np.uint32), np.log10(v).view(np.uint32)):
            return False
    rng = np.random.default_rng(7)
    d = np.concatenate([[0.0], -np.geomspace(1e-300, 800.0, 4096),
                        rng.uniform(-800.0, 0.0, 1 << 16)])[None, :]  # (exp's whole range)
    want = np.exp(d - np.max(d, axis=-1, keepdims=True))
    if not np.array_equal(posterior_weights(d).view(np.int64), want.view(np.int64)):
        return False
    xs, ys, pos, rss, ch, want = probe_grid()
    logp = np.zeros(want.size)
    add_loglik(logp, xs, ys, pos[:, 0].copy(), pos[:, 1].copy(), *loglik_constants(rss, ch))
    return bool(np.array_equal(logp.view(np.int64), want.view(np.int64)))


def probe_grid():
    """(xs, ys, positions, rss, channel, numpy's log-likelihood of them (n*n,)): a 64 x 64
    grid, 100 samples (two float32 chunks), one on a cell centre (clamped)."""
    from fusion.estimators.grid import grid_loglik
    from swarm.kernel.scenario import Channel

    rng = np.random.default_rng(7)
    ch = Channel()
    xs, ys = np.linspace(-3000.0, 3000.0, 64), np.linspace(-2000.0, 4000.0, 64)
    pos = np.concatenate([rng.uniform(-5000.0, 5000.0, (99, 2)), [[xs[3], ys[5]]]])
    rss = rng.uniform(-90.0, -20.0, 100)
    return xs, ys, pos, rss, ch, np.zeros(64 * 64) + grid_loglik(xs, ys, pos, rss, ch)


def add_grid_loglik_compiled(logp, xs, ys, positions, rss, channel) -> None:
    """``grid.add_grid_loglik`` compiled: the same floats (see the module doc)."""
    pos = np.asarray(positions, float).reshape(-1, 2)
    add_loglik(logp, xs, ys, np.ascontiguousarray(pos[:, 0]), np.ascontiguousarray(pos[:, 1]),
               *loglik_constants(rss, channel))


def add_grid_loglik_runs(logp, xs, ys, positions, rss, channel) -> None:
    """``add_grid_loglik_compiled`` for every run: logp (R, n*n), xs, ys (R, n), positions
    (R, m, 2), rss (R, m)."""
    pos = np.asarray(positions, float)
    add_loglik_runs(logp, xs, ys, np.ascontiguousarray(pos[..., 0]),
                    np.ascontiguousarray(pos[..., 1]), *loglik_constants(rss, channel))
