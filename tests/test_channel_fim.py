import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from fusion.fim import accumulate, det_sym, measurement_information, rank_one_terms, sym_terms
from swarm.kernel.channel import noise_db, noise_series, rss_jacobian, rss_mean
from swarm.kernel.scenario import Channel

CH = Channel()
coord = st.floats(-8000, 8000, allow_nan=False)


def h(s, u):
    return rss_mean(s, u, CH.pt_dbm, CH.pl0_db, CH.d0_m, CH.path_loss_exponent)


@settings(max_examples=200, deadline=None)
@given(coord, coord, coord, coord)
def test_jacobian_matches_central_differences(sx, sy, ux, uy):
    s = np.array([sx, sy])
    u = np.array([[ux, uy]])
    if np.linalg.norm(s - u[0]) < 50.0:
        return  # inside/near the d0 clamp the model is not differentiable
    eps = 1e-3
    num = np.array([(h(s + e, u) - h(s - e, u)) / (2 * eps) for e in np.eye(2) * eps]).T
    ana = rss_jacobian(s, u, CH.path_loss_exponent, CH.d0_m)
    np.testing.assert_allclose(ana, num, rtol=1e-5, atol=1e-10)


def test_paper_eq15_closed_form():
    s = np.array([300.0, -400.0])
    u = np.array([[0.0, 0.0], [1000.0, 1000.0]])
    d = s - u
    expect = -10 * 3.0 / np.log(10) * d / np.sum(d * d, axis=1, keepdims=True)
    np.testing.assert_allclose(rss_jacobian(s, u, 3.0, 10.0), expect, rtol=1e-14)


def test_fim_matches_its_definition_expected_score_outer_product():
    """I(s) = E[grad log p(z|s) grad log p(z|s)^T], by Monte Carlo with numerical gradients."""
    rng = np.random.default_rng(1)
    s = np.array([1500.0, -700.0])
    u = np.array([[0.0, 0.0], [2500.0, 300.0], [900.0, -2000.0]])
    sigma = CH.sigma_db
    zs = h(s, u)[None, :] + sigma * rng.standard_normal((20000, 3))

    def loglik(sv):
        r = (zs - h(sv, u)[None, :]) / sigma
        return -0.5 * np.sum(r * r, axis=1)

    eps = 1e-2
    score = np.stack([(loglik(s + e) - loglik(s - e)) / (2 * eps) for e in np.eye(2) * eps], 1)
    mc = score.T @ score / len(zs)
    ana = measurement_information(s, u, CH.path_loss_exponent, CH.d0_m, sigma)
    np.testing.assert_allclose(mc, ana, rtol=0.05)


def test_accumulation_eq14_includes_prior_and_sums_steps():
    prior = np.eye(2) * 1e-7
    s = np.array([0.0, 0.0])
    u1 = np.array([[1000.0, 0.0]])
    u2 = np.array([[0.0, 1000.0], [-800.0, -800.0]])
    i1 = accumulate(prior, s, u1, 3.0, 10.0, 3.0)
    i2 = accumulate(i1, s, u2, 3.0, 10.0, 3.0)
    both = prior + measurement_information(s, np.vstack([u1, u2]), 3.0, 10.0, 3.0)
    np.testing.assert_allclose(i2, both, rtol=1e-12)
    # One UAV, one sample: rank one, det only from the prior -> a single UAV needs the prior.
    assert np.linalg.matrix_rank(i1 - prior) == 1
    assert det_sym(sym_terms(i1)) > 0


def test_rank_one_terms_match_matrix_form():
    s = np.array([10.0, 20.0])
    u = np.array([[500.0, -300.0], [-1200.0, 50.0]])
    t = rank_one_terms(s, u, 3.0, 10.0, 3.0).sum(axis=0)
    m = measurement_information(s, u, 3.0, 10.0, 3.0)
    np.testing.assert_allclose(t, sym_terms(m), rtol=1e-13)


def test_noise_is_a_pure_function_of_seed_id_step():
    a = [noise_db(7, j, k, 3.0) for j in (1, 2) for k in (1, 2, 3)]
    b = [noise_db(7, j, k, 3.0) for j in (1, 2) for k in (1, 2, 3)]
    assert a == b
    assert len(set(a)) == len(a)
    assert noise_db(8, 1, 1, 3.0) != noise_db(7, 1, 1, 3.0)
    pooled = np.concatenate([noise_series(s, j, 4000, 3.0) for s in range(4) for j in (1, 2)])
    assert abs(pooled.mean()) < 0.1 and abs(pooled.std() - 3.0) < 0.1  # 6 standard errors
    draws = noise_series(0, 1, 4000, 3.0)
    # a whole mission's series is the step-by-step draws, bit for bit
    assert [noise_db(0, 1, k, 3.0) for k in (1, 17, 4000)] == [draws[0], draws[16], draws[3999]]
    with pytest.raises(ValueError):
        noise_db(0, 1, 0, 3.0)


@pytest.mark.parametrize("d", [0.0, 1.0, 9.99])
def test_model_clamped_inside_d0(d):
    s = np.array([0.0, 0.0])
    u = np.array([[d, 0.0]])
    assert np.isfinite(h(s, u)).all()
    assert np.all(rss_jacobian(s, u, 3.0, 10.0) == 0.0)
