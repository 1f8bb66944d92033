"""Real emitters: unknown Pt and lambda, a mismatched channel, and the clairvoyant bound."""

import json
import math
import subprocess
import uuid
from pathlib import Path

import numpy as np
import pytest

from fusion.estimators.ekf import NuisanceEkfEstimator
from fusion.estimators.nuisance_grid import NuisanceGridEstimator
from fusion.fim import Pcrlb, full_gradients, full_information, schur_position
from fusion.planners.base import Limits, PlanRequest
from fusion.planners.builtin import ClairvoyantPlanner, FimPlanner
from helpers import SWARM, swarm_json, wait_gone
from logs.reader import read_recording
from swarm.kernel.channel import rss_mean
from swarm.kernel.scenario import Area, Channel, EstimatorModel, Scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "swarm" / "scenarios"
CH = Channel()


def _cli(*args):
    return subprocess.run([*SWARM, *args], capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("body,name", [
    ('[estimator]\npt = "maybe"\n', "pt"),
    ('[estimator]\nexponent = "unknown"\nexponent_range = [4.0, 3.0]\n', "exponent_range"),
    ('[estimator]\npt = "unknown"\npt_range_dbm = [10.0, 500.0]\n', "pt_range_dbm"),
    ('[truth]\npt_dbm = "loud"\n', "pt_dbm"),
    ('[truth]\ncolour = 3\n', "colour"),
    ('[truth]\npath_loss_exponent = -1.0\n', "path_loss_exponent"),
])
def test_bad_estimator_and_truth_keys_exit_2_naming_the_key(tmp_path, body, name):
    f = tmp_path / "bad.toml"
    f.write_text(body)
    p = _cli("sim", "--scenario", str(f), "--steps", "2", "--quiet")
    assert p.returncode == 2, p.stderr
    lines = [x for x in p.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and name in lines[0], p.stderr
    assert "Traceback" not in p.stderr


def test_the_paper_stays_the_default():
    s = Scenario()
    assert s.estimator.nuisance == () and not s.mismatched
    assert s.sensor_channel == s.channel


def _h(theta, u):
    """RSS as a function of (x, y, Pt, lambda), for the numerical Jacobian."""
    return rss_mean(theta[:2], u, theta[2], CH.pl0_db, CH.d0_m, theta[3])


def test_full_gradients_match_a_numerical_jacobian():
    rng = np.random.default_rng(3)
    src = np.array([420.0, -310.0])
    u = rng.uniform(-2500, 2500, (6, 2))
    theta = np.array([*src, 27.0, 3.2])
    g = full_gradients(src, u, 3.2, CH.d0_m, ("pt_dbm", "path_loss_exponent"))
    num = np.empty_like(g)
    for k in range(4):
        e = np.zeros(4)
        e[k] = 1e-5 * max(1.0, abs(theta[k]))
        num[:, k] = (_h(theta + e, u) - _h(theta - e, u)) / (2 * e[k])
    assert np.max(np.abs(g - num) / (np.abs(num) + 1e-6)) < 1e-6


def test_schur_complement_is_the_inverse_of_the_position_block_and_costs_information():
    rng = np.random.default_rng(4)
    src = np.array([100.0, 900.0])
    u = rng.uniform(-2500, 2500, (9, 2))
    for nuis in (("pt_dbm",), ("path_loss_exponent",), ("pt_dbm", "path_loss_exponent")):
        J = full_information(src, u, 3.0, CH.d0_m, CH.sigma_db, nuis)
        S = schur_position(J)
        np.testing.assert_allclose(S, np.linalg.inv(np.linalg.inv(J)[:2, :2]), rtol=1e-8)
        A = J[:2, :2]
        assert np.all(np.linalg.eigvalsh(A - S) >= -1e-12)  # never more than the known case
        assert np.linalg.det(S) < np.linalg.det(A)


def test_pcrlb_with_pt_unknown_is_above_the_known_bound():
    rng = np.random.default_rng(1)
    known, unknown = Scenario(), Scenario(estimator=EstimatorModel(pt="unknown"))
    a, b = Pcrlb(known), Pcrlb(unknown)
    truth = np.array([500.0, 500.0])
    for _ in range(10):
        u = rng.uniform(-2000, 2000, (3, 2))
        ka, kb = a.add(truth, u), b.add(truth, u)
    assert kb > ka


def _samples(seed, n, truth, pt=30.0, lam=3.0):
    rng = np.random.default_rng(seed)
    u = rng.uniform(-2500, 2500, (n, 2))
    z = rss_mean(truth, u, pt, CH.pl0_db, CH.d0_m, lam) + rng.normal(0, CH.sigma_db, n)
    return u, z


def _cells(est):
    x0, x1, y0, y1 = est.box
    n = 24
    xs = x0 + (np.arange(n) + 0.5) * (x1 - x0) / n
    ys = y0 + (np.arange(n) + 0.5) * (y1 - y0) / n
    gx, gy = np.meshgrid(xs, ys)
    return np.stack([gx.ravel(), gy.ravel()], 1)


def _brute(cells, u, z, area, pts, lams):
    """The position posterior and the Pt/lambda moments by plain numerical integration."""
    inside = np.sum((cells - np.asarray(area.center_m)) ** 2, 1) <= area.radius_m ** 2
    P, L = np.meshgrid(pts, lams, indexing="ij")
    logl = np.full((len(cells), len(pts), len(lams)), -np.inf)
    for c in np.flatnonzero(inside):
        pred = rss_mean(cells[c], u[:, None, None], P[None], CH.pl0_db, CH.d0_m, L[None])
        logl[c] = -0.5 * np.sum(((z[:, None, None] - pred) / CH.sigma_db) ** 2, axis=0)
    w = np.exp(logl - np.max(logl))
    w /= w.sum()
    wc = w.sum(axis=(1, 2))
    mean = wc @ cells
    pt_m = np.sum(w * P[None])
    pt_sd = np.sqrt(np.sum(w * P[None] ** 2) - pt_m ** 2)
    lam_m = np.sum(w * L[None])
    lam_sd = np.sqrt(np.sum(w * L[None] ** 2) - lam_m ** 2)
    return mean, (pt_m, pt_sd), (lam_m, lam_sd)


def test_grid_pt_marginalisation_matches_numerical_integration():
    area = Area(radius_m=2000.0)
    model = EstimatorModel(pt="unknown", pt_range_dbm=(10.0, 50.0))
    est = NuisanceGridEstimator(CH, area, model, size=24)
    truth = np.array([700.0, -400.0])
    u, z = _samples(11, 12, truth, pt=36.0)
    est.update(u, z)
    cells = _cells(est)
    mean, (pm, psd), _ = _brute(cells, u, z, area, np.linspace(10, 50, 4001), [3.0])
    np.testing.assert_allclose(est.estimate, mean, atol=1e-3 * area.radius_m)
    got = est.nuisance()["pt_dbm"]
    assert abs(got[0] - pm) < 1e-3 and abs(got[1] - psd) < 1e-3, (got, pm, psd)
    assert abs(got[0] - 36.0) < 4 * got[1]


def test_grid_lambda_marginalisation_matches_numerical_integration():
    area = Area(radius_m=2000.0)
    model = EstimatorModel(pt="unknown", pt_range_dbm=(10.0, 50.0), exponent="unknown",
                           exponent_range=(2.0, 4.5))
    est = NuisanceGridEstimator(CH, area, model, size=24)
    truth = np.array([-300.0, 800.0])
    u, z = _samples(12, 15, truth, pt=30.0, lam=3.4)
    est.update(u, z)
    cells = _cells(est)
    mean, (pm, psd), (lm, lsd) = _brute(cells, u, z, area, np.linspace(10, 50, 401),
                                        np.linspace(2.0, 4.5, 251))
    got = est.nuisance()
    # lambda on 41 values (plus their resolution) against 251: close, not bit-equal
    assert np.linalg.norm(est.estimate - mean) < 0.01 * area.radius_m
    assert abs(got["path_loss_exponent"][0] - lm) < 0.02
    assert abs(got["path_loss_exponent"][1] - lsd) < 0.1 * lsd + 0.01
    assert abs(got["pt_dbm"][0] - pm) < 0.2 and abs(got["pt_dbm"][1] - psd) < 0.1 * psd + 0.05


@pytest.mark.parametrize("pt,exponent,names", [
    ("unknown", "known", ["x", "y", "pt_dbm"]),
    ("unknown", "unknown", ["x", "y", "pt_dbm", "path_loss_exponent"]),
])
def test_ekf_variants_estimate_the_channel_on_filterpy(pt, exponent, names):
    model = EstimatorModel(pt=pt, pt_range_dbm=(20.0, 40.0), exponent=exponent)
    est = NuisanceEkfEstimator(CH, np.array([400.0, 300.0]), np.eye(2) * 800.0 ** 2, model)
    truth = np.array([500.0, 200.0])
    rng = np.random.default_rng(2)
    for _ in range(80):
        u = truth + rng.uniform(-900, 900, (3, 2))
        z = rss_mean(truth, u, 33.0, CH.pl0_db, CH.d0_m, 3.0) + rng.normal(0, 3, 3)
        est.update(u, z)
    got_names, mean, cov = est.joint()
    assert got_names == names and cov.shape == (len(names), len(names))
    assert np.linalg.norm(est.estimate - truth) < 100
    pt_m, pt_sd = est.nuisance()["pt_dbm"]
    assert abs(pt_m - 33.0) < max(4 * pt_sd, 1.0)


def test_clairvoyant_is_fim_given_the_true_source():
    s = Scenario()
    from swarm.kernel.channel import draw_source

    truth = draw_source(5, s.area)
    pos = np.array([[0.0, 0.0], [300.0, 0.0]])
    hd = np.zeros(2)
    wrong = np.array([-1500.0, 1500.0])
    lim = Limits(416.67, math.radians(40.0), 100.0, 20000.0)
    req = PlanRequest(pos, hd, wrong, np.eye(2) * 1e-6, 3.0, 10.0, 3.0, lim, seed=5, step=2,
                      ids=(1, 2))
    clair = ClairvoyantPlanner(scenario=s, seed=5)
    fim = FimPlanner(scenario=s, seed=5)
    import dataclasses

    assert clair.uses_truth and not getattr(fim, "uses_truth", False)
    np.testing.assert_array_equal(clair.plan(req),
                                  fim.plan(dataclasses.replace(req, estimate=truth)))
    assert not np.array_equal(clair.plan(req), fim.plan(req))


def test_sim_reports_the_channel_posterior_and_its_coverage():
    out = swarm_json("sim", "--scenario", str(SCENARIOS / "pt-lambda-unknown.toml"),
                     "--steps", "30", "--uavs", "3", "--seed", "4", "--trace", "--quiet")
    last = out["trace"][-1]["nuisance"]
    assert set(last) == {"pt_dbm", "path_loss_exponent"}
    pt_m, pt_sd = last["pt_dbm"]
    assert pt_sd > 0 and abs(pt_m - 30.0) < 5 * pt_sd + 0.5


def test_run_measures_with_truth_and_fuses_with_the_estimator_model(tmp_path):
    """``swarm run`` on a mismatched channel with lambda estimated: the UAVs measure with
    [truth], the fusion knows only [estimator]; run == sim, the estimates carry the channel
    posterior, rerun is identical and the report plots it."""
    scen = str(SCENARIOS / "mismatch-lambda-unknown.toml")
    run_id = f"t-emit-{uuid.uuid4().hex[:8]}"
    try:
        run = swarm_json("run", "--scenario", scen, "--uavs", "2", "--steps", "10", "--seed",
                         "3", "--out", str(tmp_path), "--run-id", run_id, "--trace", "--quiet")
    finally:
        assert wait_gone(run_id) == []
    sim = swarm_json("sim", "--scenario", scen, "--uavs", "2", "--steps", "10", "--seed", "3",
                     "--trace", "--quiet")
    assert run["trace"] == sim["trace"]
    assert "path_loss_exponent" in run["trace"][-1]["nuisance"]
    rec = read_recording(run["mcap"])
    estimates = [json.loads(m.data) for m in rec.by_topic("/fusion/estimate")]
    assert estimates[-1]["nuisance"]["path_loss_exponent"][1] > 0
    p = _cli("rerun", run["mcap"], "--json")
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["identical"]
    # the sensors measured with lambda = 3.4, not the estimator's 3.0
    from swarm.kernel.scenario import load

    s = load(scen)
    assert s.sensor_channel.path_loss_exponent == 3.4 and s.channel.path_loss_exponent == 3.0
    from matplotlib.image import imread

    h, w = imread(run["report"][0]).shape[:2]
    assert h / w > 1.1  # the third row: the Pt and lambda posteriors (known: 10 x 13 inches)


def test_known_channel_estimate_has_no_channel_posterior(tmp_path):
    out = swarm_json("sim", "--steps", "3", "--trace", "--quiet")
    assert "nuisance" not in out["trace"][-1]
