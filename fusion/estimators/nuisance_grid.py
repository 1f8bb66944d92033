"""The grid filter when the transmit power Pt and/or the path-loss exponent lambda are unknown.

A sample z_s taken at u_s, for a source at cell x, predicts z_s = Pt - PL0 - lambda g_s(x) + eta
with g_s(x) = 5 log10(|x - u_s|^2 / d0^2). Write w_s = h_s + lambda g_s(x), h_s = z_s + PL0 -
c (c a fixed reference, the middle of Pt's range, for conditioning): the residual is
w_s - (Pt - c). Per cell only three running sums are kept, G1 = sum g_s, G2 = sum g_s^2,
GH = sum g_s h_s (with the scalars n, H1 = sum h_s, H2 = sum h_s^2), and for any lambda

    sum w = H1 + lambda G1,   sum w^2 = H2 + 2 lambda GH + lambda^2 G2,

so a sample costs the same as for the known channel (one logarithm per cell), whatever the
number of lambda values.

- Pt known: log L(x, lambda) = -(sum w^2 - 2 a sum w + n a^2) / (2 sigma^2), a = Pt - c.
- Pt unknown, flat prior on [lo, hi]: Pt integrates in closed form. With m = sum w / n and
  S = sum w^2 - n m^2 (the residuals' spread around their mean),
      log L(x, lambda) = -S / (2 sigma^2) + log(Phi((hi' - m) / s) - Phi((lo' - m) / s))
  with s = sigma / sqrt(n) and [lo', hi'] the range minus c (terms of n alone dropped).
  Given (x, lambda), Pt is N(m + c, s^2) truncated to [lo, hi]: its posterior mean and sd
  are mixtures of truncated-normal moments.
- lambda unknown: a flat prior on ``exponent_range``, marginalised on a grid of
  ``LAMBDAS`` values (log-sum-exp per cell) that zooms onto lambda's support as the data
  narrow it and widens when it moves (the sums give any lambda in closed form, so this
  costs no work per sample).
Only the (lambda, cell) pairs within ``SUPPORT_NATS`` of the best carry weight; the Phi
terms and the moments are computed for those alone (the others' weight is below e^-40).
The position posterior is the marginal over the nuisance parameters; ``joint()`` gives the
mean and covariance of (x, y, Pt, lambda), which the planner needs (its inverse is the full
prior information whose Schur complement is the position's).
"""

from __future__ import annotations

import math

import numpy as np

from fusion.estimators.grid import GridEstimator

LAMBDAS = 41  # lambda values marginalised over (the window that holds its support)
SUPPORT_NATS = 40.0  # (lambda, cell) pairs this far below the best weigh nothing
SQRT2PI = math.sqrt(2.0 * math.pi)


def _log_ndtr():
    from scipy.special import log_ndtr  # only when a channel parameter is unknown

    return log_ndtr


def log_diff_ndtr(a, b):
    """log(Phi(b) - Phi(a)) for a < b, stable in both tails."""
    log_ndtr = _log_ndtr()
    a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
    upper = a > 0  # both in the upper tail: use the mirror image, where Phi is not ~1
    lo = np.where(upper, -b, a)
    hi = np.where(upper, -a, b)
    lb, la = log_ndtr(hi), log_ndtr(lo)
    with np.errstate(divide="ignore", invalid="ignore"):
        return lb + np.log1p(-np.exp(np.minimum(la - lb, 0.0)))


def truncated_moments(mu, s, lo, hi):
    """Mean and second moment of N(mu, s^2) truncated to [lo, hi] (arrays)."""
    a, b = (lo - mu) / s, (hi - mu) / s
    logz = log_diff_ndtr(a, b)
    pa = np.exp(-0.5 * a * a - logz) / SQRT2PI  # phi(a) / Z
    pb = np.exp(-0.5 * b * b - logz) / SQRT2PI
    mean = mu + s * (pa - pb)
    var = s * s * (1.0 + a * pa - b * pb - (pa - pb) ** 2)
    return mean, np.maximum(var, 0.0) + mean * mean


class NuisanceGridEstimator(GridEstimator):
    """The grid filter (``grid``) with [estimator] pt and/or exponent "unknown"."""

    name = "grid"

    def __init__(self, channel, area, model, size: int = 64, lambdas: int = LAMBDAS):
        self.model = model
        self.lambdas = lambdas
        self.pt_unknown = model.pt_unknown
        lo, hi = model.pt_range_dbm
        self.c = 0.5 * (lo + hi) if self.pt_unknown else channel.pt_dbm
        self.pt_lo, self.pt_hi = lo - self.c, hi - self.c
        self.lam_range = tuple(model.exponent_range)
        if model.exponent_unknown:
            self.lams = np.linspace(*self.lam_range, self.lambdas)
        else:
            self.lams = np.array([channel.path_loss_exponent])
        self._joint = None
        self._ch_pl0 = channel.pl0_db
        n = size * size
        self.G1, self.G2, self.GH = np.zeros(n), np.zeros(n), np.zeros(n)
        self.count, self.H1, self.H2 = 0, 0.0, 0.0
        self._loglam = None  # (L, n) log-likelihood per lambda of the current grid
        super().__init__(channel, area, size)

    # -- sums -------------------------------------------------------------------------------
    def _sums(self, positions, rss):
        """(G1, G2, GH) increments (n,) and (count, H1, H2) for samples, on this grid."""
        ch = self._ch
        d0sq = ch.d0_m * ch.d0_m
        h = np.asarray(rss, float) + ch.pl0_db - self.c
        G1 = np.zeros(self._size * self._size)
        G2, GH = np.zeros_like(G1), np.zeros_like(G1)
        for start in range(0, len(h), 32):  # bounded temporaries for a long history
            pos = positions[start:start + 32]
            dx = (self._xs[None, :] - pos[:, None, 0]) ** 2
            dy = (self._ys[None, :] - pos[:, None, 1]) ** 2
            d2 = dy[:, :, None] + dx[:, None, :]
            g = 5.0 * np.log10(np.maximum(d2, d0sq) / d0sq).reshape(len(pos), -1)
            G1 += g.sum(axis=0)
            G2 += (g * g).sum(axis=0)
            GH += (g * h[start:start + 32, None]).sum(axis=0)
        return G1, G2, GH, len(h), float(h.sum()), float((h * h).sum())

    def _add(self, positions, rss) -> None:
        g1, g2, gh, n, h1, h2 = self._sums(positions, rss)
        self.G1 += g1
        self.G2 += g2
        self.GH += gh
        self.count += n
        self.H1 += h1
        self.H2 += h2

    def _loglik(self, lams) -> np.ndarray:
        """log L(x, lambda) for every cell and every lambda of ``lams``: (L, n), -inf where
        it is more than SUPPORT_NATS below the best."""
        n = self.count
        lam = np.asarray(lams)[:, None]
        if n == 0:
            return np.zeros((len(lam), self.G1.size))
        inv2v = 0.5 / (self._ch.sigma_db ** 2)
        sw = self.H1 + lam * self.G1
        sw2 = self.H2 + 2.0 * lam * self.GH + lam * lam * self.G2
        if not self.pt_unknown:
            return -inv2v * sw2  # the residual is w - (Pt - c), and c = Pt
        m = sw / n
        gauss = -inv2v * np.maximum(sw2 - sw * m, 0.0)
        inside = gauss + self._prior[None, :]  # (the cells outside the disc weigh nothing)
        s = self._ch.sigma_db / math.sqrt(n)
        ll = np.full(gauss.shape, -np.inf)
        mask = inside >= np.max(inside) - SUPPORT_NATS
        for _ in range(3):  # the Phi term only lowers: widen until no better pair is left out
            ll[mask] = gauss[mask] + log_diff_ndtr((self.pt_lo - m[mask]) / s,
                                                   (self.pt_hi - m[mask]) / s)
            best = np.max(ll[mask] + np.broadcast_to(self._prior, ll.shape)[mask])
            more = (inside >= best - SUPPORT_NATS) & ~mask
            if not more.any():
                break
            mask |= more
        return ll

    def _refresh(self) -> None:
        """The log-posterior from the sums: per lambda (on a window that holds lambda's
        support), then marginalised over lambda."""
        for _ in range(12):
            ll = self._loglik(self.lams)
            if len(self.lams) == 1 or not self._rezoom_lambda(ll):
                break
        self._loglam = ll
        top = np.max(ll, axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            marg = top + np.log(np.sum(np.exp(ll - top), axis=0))
        marg = np.where(np.isfinite(top), marg, -np.inf)
        self._logp[:] = self._prior + marg
        self._moments = None
        self._joint = None

    def _rezoom_lambda(self, ll) -> bool:
        """Move lambda's window onto its support; True when it moved (compute again)."""
        w = ll + self._prior[None, :]
        per_lam = np.max(w, axis=1)
        keep = np.flatnonzero(per_lam > np.max(per_lam) - SUPPORT_NATS)
        lo_i, hi_i = keep[0], keep[-1]
        lams, (lo, hi) = self.lams, self.lam_range
        step = lams[1] - lams[0]
        if (lo_i == 0 and lams[0] > lo + 1e-12) or (hi_i == len(lams) - 1 and
                                                     lams[-1] < hi - 1e-12):
            width = lams[-1] - lams[0]  # the support runs into the window's edge: widen
            new = (max(lo, lams[0] - width), min(hi, lams[-1] + width))
        elif (hi_i - lo_i + 1) * 4 < len(lams) and step > 1e-4:
            new = (lams[max(lo_i - 1, 0)], lams[min(hi_i + 1, len(lams) - 1)])
        else:
            return False
        self.lams = np.linspace(new[0], new[1], self.lambdas)
        return True

    # -- the grid ---------------------------------------------------------------------------
    def _build(self, box) -> None:
        self._prior = self._lay(box)
        if len(self.lams) > 1:
            self.lams = np.linspace(*self.lam_range, self.lambdas)  # the new cells: all of it
        self.G1[:], self.G2[:], self.GH[:] = 0.0, 0.0, 0.0
        self.count, self.H1, self.H2 = 0, 0.0, 0.0
        if self._hist_pos:
            self._add(np.concatenate(self._hist_pos), np.concatenate(self._hist_rss))
        self._refresh()

    def update(self, positions, rss) -> None:
        positions = np.asarray(positions, float).reshape(-1, 2)
        if len(positions) == 0:
            return
        rss = np.asarray(rss, float).reshape(-1)
        self._add(positions, rss)
        self.remember(positions, rss)
        self._refresh()
        self.zoom()

    # -- what it knows of the nuisance parameters -------------------------------------------
    def _weights(self):
        """p(lambda, cell) on the pairs that carry weight: (indices, weights), normalised."""
        ll = self._loglam + self._prior[None, :]
        idx = np.nonzero(ll > np.max(ll) - SUPPORT_NATS)
        w = np.exp(ll[idx] - np.max(ll))
        return idx, w / np.sum(w)

    def joint(self):
        """(names, mean (k,), covariance (k, k)) of (x, y, [Pt], [lambda]) (kept until the
        next update: the planner, the engine and the estimate all ask)."""
        if self._joint is None:
            self._joint = self._compute_joint()
        names, mean, cov = self._joint
        return list(names), mean.copy(), cov.copy()

    def _compute_joint(self):
        (li, ci), w = self._weights()
        n = self._size
        cols = [self._xs[ci % n], self._ys[ci // n]]
        names = ["x", "y"]
        second_pt = None
        if self.pt_unknown:
            sw = self.H1 + self.lams[li] * self.G1[ci]
            mean_pt, second = truncated_moments(sw / max(self.count, 1),
                                                self._ch.sigma_db / math.sqrt(max(self.count, 1)),
                                                self.pt_lo, self.pt_hi)
            c = self.c
            cols.append(mean_pt + c)
            second_pt = second + 2.0 * c * mean_pt + c * c
            names.append("pt_dbm")
        if len(self.lams) > 1:
            cols.append(self.lams[li])
            names.append("path_loss_exponent")
        mean = np.array([np.sum(w * c) for c in cols])
        cov = np.empty((len(cols), len(cols)))
        for i, a in enumerate(cols):
            for j, b in enumerate(cols[: i + 1]):
                if self.pt_unknown and i == j == 2:
                    e = np.sum(w * second_pt)  # Pt's own spread given the cell counts too
                else:
                    e = np.sum(w * a * b)
                cov[i, j] = cov[j, i] = e - mean[i] * mean[j]
        pos_mean, pos_cov = self._mean_cov()  # the position block as the filter reports it
        mean[:2] = pos_mean
        cov[:2, :2] = pos_cov
        if len(self.lams) > 1:  # the lambda grid's own resolution
            k = names.index("path_loss_exponent")
            cov[k, k] += (self.lams[1] - self.lams[0]) ** 2 / 12.0
        return names, mean, cov

    def nuisance(self) -> dict[str, tuple[float, float]]:
        names, mean, cov = self.joint()
        return {name: (float(mean[i]), float(math.sqrt(max(cov[i, i], 0.0))))
                for i, name in enumerate(names) if i >= 2}
