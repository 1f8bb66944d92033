"""The grid filter's log-likelihood with numpy's own log10 between two compiled passes: bit
for bit ``fusion.estimators.grid.grid_loglik`` on any machine, for the live fusion of a large
swarm where ``grid_compiled``'s kernels do not give numpy's floats.

``grid_compiled`` repeats glibc's float32 log10 inside its loops; a numpy with AVX-512 has a
log10 of its own (measured on such a machine: 35 638 of 65 536 probe floats differ), and
there the fusion fell back to numpy's whole ``grid_loglik``, which walks its (64, n, n)
temporaries six times. Here one compiled pass writes the clamped squared distances of 64
samples, ``np.log10`` takes them in place (numpy's own operation on the same floats), and a
second compiled pass adds q, squares and sums them over the samples in numpy's order (plane
after plane, float32, each chunk's sum added in float64). Measured at 1000 samples on a
64 x 64 grid, AVX-512: 2.1 ms against numpy's 5.2 ms, the same bits.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numba import njit

from fusion.estimators.grid_compiled import CHUNK, finite_rows, loglik_constants, probe_grid


@njit(cache=True, nogil=True)
def clamped_squares(out, xs, ys, px, py, d0sq, lo, hi):
    """out (m, hi - lo, n) float32: max(float32(y_j - v)^2 + float32(x_i - u)^2, d0sq) of
    the samples at (px, py) (m,), rows lo..hi-1 (grid_loglik's d2, clamped; without any cell
    inside d0 the clamp changes nothing)."""
    n = xs.size
    dx2 = np.empty(n, np.float32)
    for s in range(px.size):
        for i in range(n):
            a = np.float32(xs[i] - px[s])
            dx2[i] = a * a
        for j in range(lo, hi):
            b = np.float32(ys[j] - py[s])
            dy2 = b * b
            for i in range(n):
                out[s, j - lo, i] = max(dy2 + dx2[i], d0sq)


@njit(cache=True, nogil=True)
def add_chunk(total, logs, q, first):
    """total (rows, n) float64 (+)= the float32 sum over samples, in their order, of
    (logs[s] + q[s])^2: one chunk's part (set when ``first``)."""
    rows, n = total.shape
    part = np.empty(n, np.float32)
    for r in range(rows):
        for i in range(n):
            t = logs[0, r, i] + q[0]
            part[i] = t * t
        for s in range(1, q.size):
            qs = q[s]
            for i in range(n):
                t = logs[s, r, i] + qs
                part[i] += t * t
        for i in range(n):
            total[r, i] = np.float64(part[i]) if first else total[r, i] + np.float64(part[i])


def add_grid_loglik_hybrid(logp, xs, ys, positions, rss, channel) -> None:
    """``grid.add_grid_loglik``: logp (n*n,) += the log-likelihood of samples at
    ``positions`` (m, 2) with ``rss`` (m,) on the grid xs, ys, in numpy's floats."""
    q, d0sq, scale = loglik_constants(rss, channel)
    pos = np.asarray(positions, float).reshape(-1, 2)
    n, m = xs.size, q.size
    lo, hi = finite_rows(logp, n)
    if m == 0 or lo == hi:
        return
    px, py = np.ascontiguousarray(pos[:, 0]), np.ascontiguousarray(pos[:, 1])
    total = np.empty((hi - lo, n))
    logs = np.empty((min(CHUNK, m), hi - lo, n), np.float32)
    for c0 in range(0, m, CHUNK):
        c1 = min(c0 + CHUNK, m)
        chunk = logs[:c1 - c0]
        clamped_squares(chunk, xs, ys, px[c0:c1], py[c0:c1], d0sq, lo, hi)
        np.log10(chunk, out=chunk)
        add_chunk(total, chunk, q[c0:c1], c0 == 0)
    total *= scale
    logp[lo * n:hi * n] += total.ravel()


@lru_cache(maxsize=1)
def exact() -> bool:
    """This machine gives numpy's bits here too (``grid_compiled.probe_grid``)."""
    xs, ys, pos, rss, ch, want = probe_grid()
    got = np.zeros(want.size)
    add_grid_loglik_hybrid(got, xs, ys, pos, rss, ch)
    return bool(np.array_equal(got.view(np.int64), want.view(np.int64)))
