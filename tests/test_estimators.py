import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from fusion.estimators.base import initial_covariance
from fusion.estimators.ekf import EkfEstimator
from fusion.estimators.grid import GridEstimator
from fusion.metrics import nees
from swarm.kernel.channel import rss_jacobian, rss_mean
from swarm.kernel.scenario import Area, Channel

CH = Channel()


def _h(x, u):
    return rss_mean(x[:, 0], u, CH.pt_dbm, CH.pl0_db, CH.d0_m, CH.path_loss_exponent).reshape(-1, 1)


def _H(x, u):
    return rss_jacobian(x[:, 0], u, CH.path_loss_exponent, CH.d0_m)


def test_ekf_step_equals_filterpy_called_directly_and_paper_eq9():
    rng = np.random.default_rng(3)
    x0 = np.array([1200.0, -500.0])
    P0 = initial_covariance(Area())
    ours = EkfEstimator(CH, x0, P0)
    ref = ExtendedKalmanFilter(dim_x=2, dim_z=1)
    ref.x = x0.reshape(2, 1).copy()
    ref.P = P0.copy()
    x_hand, P_hand = x0.copy(), P0.copy()
    for n in (3, 1, 2, 3):  # the number of samples changes from step to step
        u = rng.uniform(-5000, 5000, (n, 2))
        z = rng.normal(-60, 5, n)
        ours.update(u, z)
        R = np.eye(n) * CH.sigma_db ** 2
        ref.update(z.reshape(-1, 1), _H, _h, R=R, args=(u,), hx_args=(u,))
        np.testing.assert_array_equal(ours.estimate, ref.x[:, 0])
        np.testing.assert_array_equal(ours.covariance, ref.P)
        # Paper eq. 9a-c (filterpy uses the Joseph form of 9c: equal up to rounding).
        H = rss_jacobian(x_hand, u, CH.path_loss_exponent, CH.d0_m)
        K = P_hand @ H.T @ np.linalg.inv(H @ P_hand @ H.T + R)
        x_hand = x_hand + K @ (z - rss_mean(x_hand, u, CH.pt_dbm, CH.pl0_db, CH.d0_m, 3.0))
        P_hand = (np.eye(2) - K @ H) @ P_hand
        np.testing.assert_allclose(ours.estimate, x_hand, rtol=1e-9, atol=1e-6)
        np.testing.assert_allclose(ours.covariance, P_hand, rtol=1e-6, atol=1e-6)
        assert ours.estimate.shape == (2,)


def test_ekf_ignores_empty_step():
    e = EkfEstimator(CH, [0.0, 0.0], np.eye(2))
    e.update(np.zeros((0, 2)), np.zeros(0))
    assert e.estimate.tolist() == [0.0, 0.0]


def _brute_posterior(points, u, z):
    pred = rss_mean(points[:, None, :], u[None], CH.pt_dbm, CH.pl0_db, CH.d0_m, 3.0)
    logp = -0.5 * np.sum(((z[None] - pred) / CH.sigma_db) ** 2, axis=1)
    w = np.exp(logp - logp.max())
    return w / w.sum()


def test_grid_posterior_mean_matches_brute_force_fine_grid():
    rng = np.random.default_rng(5)
    area = Area(radius_m=2000.0)
    truth = np.array([300.0, -200.0])
    est = GridEstimator(CH, area, size=64)
    allu, allz = [], []
    for _ in range(15):
        u = rng.uniform(-2500, 2500, (3, 2))
        z = rss_mean(truth, u, CH.pt_dbm, CH.pl0_db, CH.d0_m, 3.0) + rng.normal(0, 3, 3)
        est.update(u, z)
        allu.append(u)
        allz.append(z)
    u = np.concatenate(allu)
    z = np.concatenate(allz)
    xs = np.linspace(-2000, 2000, 801)
    gx, gy = np.meshgrid(xs, xs)
    pts = np.stack([gx.ravel(), gy.ravel()], 1)
    pts = pts[np.sum(pts ** 2, 1) <= 2000 ** 2]
    w = _brute_posterior(pts, u, z)
    mean = w @ pts
    sd = np.sqrt(np.trace((pts - mean).T @ ((pts - mean) * w[:, None])))
    assert np.linalg.norm(est.estimate - mean) < max(0.05 * sd, 5.0)
    assert abs(np.sqrt(np.trace(est.covariance)) - sd) < 0.2 * sd + 5.0
    assert est.box[1] - est.box[0] < 4000  # it zoomed in


def test_grid_keeps_the_ring_of_a_single_sample():
    """One sample from one UAV is a ring: the mean is near the UAV, the spread is large."""
    est = GridEstimator(CH, Area())
    truth = np.array([3000.0, 0.0])
    u = np.array([[0.0, 0.0]])
    est.update(u, rss_mean(truth, u, CH.pt_dbm, CH.pl0_db, CH.d0_m, 3.0))
    assert np.linalg.norm(est.estimate) < 1000
    assert np.sqrt(np.trace(est.covariance)) > 2000


def test_nees_of_exact_estimate_is_zero():
    assert nees([1.0, 2.0], np.eye(2), [1.0, 2.0]) == 0.0
