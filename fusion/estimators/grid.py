"""The grid (point-mass) Bayes filter: the exact posterior of the source on an adaptive grid."""

from __future__ import annotations

import math

import numpy as np

from fusion.estimators.base import Estimator


class GridEstimator(Estimator):
    """Point-mass Bayes filter on an adaptive grid: exact posterior, no linearisation.

    The posterior of the source given all samples so far is evaluated on a ``size`` x ``size``
    grid of cell centres over a box; the prior is uniform on the search disc (the paper's
    assumption). After each update, when the posterior's support (cells within
    ``support_nats`` of the maximum log-density) fills less than half the box along an axis,
    the box shrinks to that support plus one cell and the log-posterior is recomputed exactly
    from the whole sample history on the finer grid (no interpolation error). Rings and
    mirror-image pairs, which make the EKF diverge, are kept until the data resolve them.

    estimate = posterior mean; covariance = posterior covariance plus the cell's own
    variance (dx^2/12, dy^2/12), so it never claims more than the grid can resolve.
    Cells are stored row by row (row j at y = ys[j], column i at x = xs[i]).
    """

    name = "grid"

    @classmethod
    def from_scenario(cls, scenario, seed: int) -> "GridEstimator":
        return cls(scenario.channel, scenario.area)

    def __init__(self, channel, area, size: int = 64, support_nats: float = 30.0,
                 storage=None, add_loglik=None):
        self._ch = channel
        # adds the samples' log-likelihood to the cells: numpy's, or (fusion.batch) the same
        # floats compiled
        self._add_loglik = add_loglik or add_grid_loglik
        self._center = np.asarray(area.center_m, float)
        self._radius = float(area.radius_m)
        self._size = int(size)
        self.support_nats = float(support_nats)
        self._hist_pos: list[np.ndarray] = []
        self._hist_rss: list[np.ndarray] = []
        # ``storage``: rows (logp (size^2,), xs (size,), ys (size,), cell variance (2,)) of a
        # batch of filters (fusion.batch), which updates them all in one array operation.
        n = self._size
        self._logp, self._xs, self._ys, self._cellvar = storage or (
            np.empty(n * n), np.empty(n), np.empty(n), np.empty(2))
        self._moments = None
        r = self._radius
        cx, cy = self._center
        self._build((cx - r, cx + r, cy - r, cy + r))

    # -- grid bookkeeping -------------------------------------------------------------------
    def _lay(self, box) -> np.ndarray:
        """Lay the cells on ``box``; the log-prior per cell (0 in the disc, -inf outside)."""
        x0, x1, y0, y1 = box
        n = self._size
        self._box = box
        self._dx = (x1 - x0) / n
        self._dy = (y1 - y0) / n
        self._xs[:] = x0 + (np.arange(n) + 0.5) * self._dx
        self._ys[:] = y0 + (np.arange(n) + 0.5) * self._dy
        self._cellvar[:] = (self._dx ** 2 / 12.0, self._dy ** 2 / 12.0)
        self._moments = None
        cx, cy = self._center
        d2 = ((self._ys - cy) ** 2)[:, None] + ((self._xs - cx) ** 2)[None, :]
        return np.where(d2.ravel() <= self._radius ** 2, 0.0, -np.inf)

    def _build(self, box) -> None:
        """Lay the grid on ``box`` and evaluate the exact log-posterior on it."""
        self._logp[:] = self._lay(box)
        if self._hist_pos:
            self._add_loglik(self._logp, self._xs, self._ys, np.concatenate(self._hist_pos),
                             np.concatenate(self._hist_rss), self._ch)

    def zoom(self) -> None:
        """Shrink the box onto the posterior's support while it fills under half of it."""
        n = self._size
        for _ in range(64):
            keep = (self._logp > np.max(self._logp) - self.support_nats).reshape(n, n)
            rows = np.flatnonzero(keep.any(axis=1))
            cols = np.flatnonzero(keep.any(axis=0))
            i0, i1 = max(cols[0] - 1, 0), min(cols[-1] + 2, n)
            j0, j1 = max(rows[0] - 1, 0), min(rows[-1] + 2, n)
            if (i1 - i0) * 2 > n and (j1 - j0) * 2 > n:
                return
            x0, _, y0, _ = self._box
            box = (x0 + i0 * self._dx, x0 + i1 * self._dx, y0 + j0 * self._dy,
                   y0 + j1 * self._dy)
            if (i1 - i0) * 2 > n:  # this axis stays as it is
                box = (self._box[0], self._box[1], box[2], box[3])
            if (j1 - j0) * 2 > n:
                box = (box[0], box[1], self._box[2], self._box[3])
            if box[1] - box[0] < 1e-3 or box[3] - box[2] < 1e-3:
                return  # millimetres: finer than any RSS localisation means anything
            self._build(box)

    # -- estimator interface ----------------------------------------------------------------
    def update(self, positions, rss) -> None:
        positions = np.asarray(positions, float).reshape(-1, 2)
        if len(positions) == 0:
            return
        rss = np.asarray(rss, float).reshape(-1)
        self._add_loglik(self._logp, self._xs, self._ys, positions, rss, self._ch)
        self.remember(positions, rss)
        self.zoom()

    def remember(self, positions, rss) -> None:
        """Keep samples already added to the log-posterior, for the rebuilds of later zooms."""
        self._hist_pos.append(np.array(positions, float))
        self._hist_rss.append(np.array(rss, float))
        self._moments = None

    def _mean_cov(self):
        if self._moments is None:  # the estimate, its covariance and the planner share them
            self._moments = grid_moments(self._logp, self._xs, self._ys, self._cellvar)
        return self._moments

    @property
    def estimate(self) -> np.ndarray:
        return self._mean_cov()[0].copy()

    @property
    def covariance(self) -> np.ndarray:
        return self._mean_cov()[1].copy()

    @property
    def box(self) -> tuple[float, float, float, float]:
        return self._box


def add_grid_loglik(logp, xs, ys, positions, rss, channel) -> None:
    """logp (n*n,) += ``grid_loglik`` of samples at ``positions`` (m, 2) on the grid xs, ys."""
    logp += grid_loglik(xs, ys, positions, rss, channel)


def grid_loglik(xs, ys, positions, rss, channel) -> np.ndarray:
    """Log-likelihood ``-0.5 sum_s ((rss_s - mean_s) / sigma)^2`` of samples at every cell.

    xs, ys: (..., n) cell centres of grids (a leading axis batches filters); positions
    (..., m, 2), rss (..., m). Returns (..., n * n), rows of constant y.

    With c = 5 lambda, ``rss - mean = c (log10 d^2 + q)``, q = (rss - Pt + PL0) / c -
    log10 d0^2: per cell and sample that is a clamp, a logarithm, an add and a square (the
    squared distances are sums of an x and a y table). This is what a zoom costs (the whole
    history on the new grid), so the per-cell terms are float32: half the memory traffic
    and a twice faster logarithm, for an error of ~1e-6 of the log-likelihood's range
    (1e-3 nats over 300 samples, i.e. 0.1 % on a posterior weight). Offsets (x - u) are
    taken in float64 first; sums over 64 samples are float32, their total float64.
    """
    c = 5.0 * channel.path_loss_exponent
    d0sq = channel.d0_m * channel.d0_m
    q = (np.asarray(rss, float) - (channel.pt_dbm - channel.pl0_db)) / c - math.log10(d0sq)
    q = q.astype(np.float32)
    n = xs.shape[-1]
    lead = xs.shape[:-1]
    out = None
    for start in range(0, q.shape[-1], 64):  # bounded temporaries for a long history
        pos = positions[..., start:start + 64, :]
        # (..., samples, y, x): the sum over samples adds whole planes
        dx = (xs[..., None, :] - pos[..., :, None, 0]).astype(np.float32)
        dy = (ys[..., None, :] - pos[..., :, None, 1]).astype(np.float32)
        dx *= dx
        dy *= dy
        d2 = dy[..., :, :, None] + dx[..., :, None, :]
        if np.any(np.min(dx, axis=-1) + np.min(dy, axis=-1) < d0sq):
            np.maximum(d2, np.float32(d0sq), out=d2)  # the far-field model: clamped inside d0
        np.log10(d2, out=d2)
        d2 += q[..., start:start + 64, None, None]
        np.multiply(d2, d2, out=d2)
        part = np.sum(d2, axis=-3, dtype=np.float32).reshape(lead + (n * n,))
        out = part.astype(float) if out is None else out + part
    if out is None:
        return np.zeros(lead + (n * n,))
    out *= -0.5 * (c / channel.sigma_db) ** 2
    return out


def grid_moments(logp, xs, ys, cellvar):
    """Posterior mean (..., 2) and covariance (..., 2, 2) of grids' log-densities (..., n*n),
    the cells' own variances ``cellvar`` (..., 2) added to the diagonal.

    Separable sums on the unnormalised weights (marginals, then one cross term), normalised
    at the end: the same numbers to rounding as 4096 x 2 products, a fraction of the memory
    traffic. The same code serves one filter and a batch of them.
    """
    return weighted_moments(np.exp(logp - np.max(logp, axis=-1, keepdims=True)), xs, ys,
                            cellvar)


def weighted_moments(weights, xs, ys, cellvar):
    """``grid_moments`` from the unnormalised weights exp(logp - max) (..., n*n)."""
    n = xs.shape[-1]
    w = weights.reshape(weights.shape[:-1] + (n, n))
    wy = np.sum(w, axis=-1)  # marginal over y: the row sums
    wx = np.sum(w, axis=-2)
    total = np.sum(wy, axis=-1)
    mx = np.sum(wx * xs, axis=-1) / total
    my = np.sum(wy * ys, axis=-1) / total
    cx = xs - mx[..., None]
    cy = ys - my[..., None]
    vxx = np.sum(wx * cx * cx, axis=-1) / total + cellvar[..., 0]
    vyy = np.sum(wy * cy * cy, axis=-1) / total + cellvar[..., 1]
    vxy = np.sum(np.matmul(w, cx[..., :, None])[..., 0] * cy, axis=-1) / total
    mean = np.stack([mx, my], axis=-1)
    cov = np.stack([np.stack([vxx, vxy], axis=-1), np.stack([vxy, vyy], axis=-1)], axis=-2)
    return mean, cov
