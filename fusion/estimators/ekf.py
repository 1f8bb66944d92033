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
