"""The paper's EKF (eq. 9-10) on filterpy's ExtendedKalmanFilter."""

from __future__ import annotations

import numpy as np

from fusion.estimators.base import Estimator, initial_covariance
from swarm.kernel.channel import draw_guess, rss_jacobian, rss_mean


class EkfEstimator(Estimator):
    """The paper's EKF (eq. 9-10) on filterpy's ExtendedKalmanFilter.

    State x = source (2, 1); F = I, Q = 0 (static source). z and h(x) are passed as columns
    (n, 1) with R = sigma^2 I_n: filterpy then accepts a different n at every step, whereas a
    1-D z would silently broadcast x into a (2, n) matrix.
    """

    name = "ekf"

    @classmethod
    def from_scenario(cls, scenario, seed: int) -> "EkfEstimator":
        """Started at the seeded random guess in the disc, P0 covering the disc."""
        return cls(scenario.channel, draw_guess(seed, scenario.area),
                   initial_covariance(scenario.area))

    def __init__(self, channel, x0, P0):
        from filterpy.kalman import ExtendedKalmanFilter  # scipy: only when asked for

        self._ch = channel
        kf = ExtendedKalmanFilter(dim_x=2, dim_z=1)
        kf.x = np.asarray(x0, float).reshape(2, 1).copy()
        kf.P = np.asarray(P0, float).copy()
        kf.F = np.eye(2)
        kf.Q = np.zeros((2, 2))
        self._kf = kf

    def _hx(self, x, positions):
        ch = self._ch
        return rss_mean(x[:, 0], positions, ch.pt_dbm, ch.pl0_db, ch.d0_m,
                        ch.path_loss_exponent).reshape(-1, 1)

    def _jacobian(self, x, positions):
        return rss_jacobian(x[:, 0], positions, self._ch.path_loss_exponent, self._ch.d0_m)

    def update(self, positions, rss) -> None:
        positions = np.asarray(positions, float).reshape(-1, 2)
        if len(positions) == 0:
            return
        z = np.asarray(rss, float).reshape(-1, 1)
        R = np.eye(len(z)) * self._ch.sigma_db ** 2
        self._kf.update(z, HJacobian=self._jacobian, Hx=self._hx, R=R,
                        args=(positions,), hx_args=(positions,))

    @property
    def estimate(self) -> np.ndarray:
        return self._kf.x[:, 0].copy()

    @property
    def covariance(self) -> np.ndarray:
        return self._kf.P.copy()


class NuisanceEkfEstimator(EkfEstimator):
    """The EKF on [x, y, Pt] and [x, y, Pt, lambda] (whichever [estimator] says is unknown):
    h = Pt - PL0 - 5 lambda log10(d^2 / d0^2), the Jacobian's extra columns 1 and
    -5 log10(d^2 / d0^2). The unknowns start at the middle of their flat prior's range with
    its variance ((hi - lo)^2 / 12), uncorrelated with the position."""

    def __init__(self, channel, x0, P0, model):
        from filterpy.kalman import ExtendedKalmanFilter

        from fusion.fim import full_gradients

        self._ch = channel
        self._full_gradients = full_gradients
        self.names = model.nuisance
        start, var = list(x0), [P0[0, 0], P0[1, 1]]
        for name, (lo, hi) in (("pt_dbm", model.pt_range_dbm),
                               ("path_loss_exponent", model.exponent_range)):
            if name in self.names:
                start.append(0.5 * (lo + hi))
                var.append((hi - lo) ** 2 / 12.0)
        k = len(start)
        kf = ExtendedKalmanFilter(dim_x=k, dim_z=1)
        kf.x = np.asarray(start, float).reshape(k, 1)
        kf.P = np.diag(var)
        kf.P[:2, :2] = np.asarray(P0, float)
        kf.F = np.eye(k)
        kf.Q = np.zeros((k, k))
        self._kf = kf

    def _params(self, x):
        ch = self._ch
        i = 2
        pt = lam = None
        if "pt_dbm" in self.names:
            pt, i = float(x[i, 0]), i + 1
        if "path_loss_exponent" in self.names:
            lam = float(x[i, 0])
        return (ch.pt_dbm if pt is None else pt,
                ch.path_loss_exponent if lam is None else lam)

    def _hx(self, x, positions):
        pt, lam = self._params(x)
        ch = self._ch
        return rss_mean(x[:2, 0], positions, pt, ch.pl0_db, ch.d0_m, lam).reshape(-1, 1)

    def _jacobian(self, x, positions):
        _, lam = self._params(x)
        return self._full_gradients(x[:2, 0], positions, lam, self._ch.d0_m, self.names)

    @property
    def estimate(self) -> np.ndarray:
        return self._kf.x[:2, 0].copy()

    @property
    def covariance(self) -> np.ndarray:
        return self._kf.P[:2, :2].copy()

    def joint(self):
        return (["x", "y", *self.names], self._kf.x[:, 0].copy(), self._kf.P.copy())

    def nuisance(self) -> dict[str, tuple[float, float]]:
        x, P = self._kf.x[:, 0], self._kf.P
        return {name: (float(x[2 + i]), float(np.sqrt(max(P[2 + i, 2 + i], 0.0))))
                for i, name in enumerate(self.names)}
