"""How good a mission was: true error, the filter's claim, NEES and the PCRLB, per step and
over a set of runs (the statistics of ``swarm sim --json``). Pure numpy."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fusion.fim import det_2x2


@dataclass
class MissionResult:
    """Per-step arrays of one run (index i is step i + 1)."""

    seed: int
    truth: np.ndarray
    estimates: np.ndarray  # (K, 2)
    covariances: np.ndarray  # (K, 2, 2)
    errors: np.ndarray  # (K,) |estimate - truth|
    sqrt_trace_p: np.ndarray  # (K,)
    nees: np.ndarray  # (K,)
    pcrlb_trace: np.ndarray  # (K,) trace of the inverse of the information at the truth
    uav_positions: list[dict[int, tuple[float, float]]] = field(default_factory=list)
    clipped: int = 0
    # per step, {parameter: (posterior mean, sd)} of the channel parameters it estimated
    nuisance: list[dict] = field(default_factory=list)

    def trace(self) -> list[dict]:
        """The ``--trace`` records: floats exactly as computed (and, when the
        estimator estimated channel parameters, their posterior mean and sd)."""
        out = [{"step": i + 1,
                "estimate": [float(v) for v in self.estimates[i]],
                "P": [[float(v) for v in row] for row in self.covariances[i]],
                "uavs": {str(j): [float(p[0]), float(p[1])] for j, p in pos.items()}}
               for i, pos in enumerate(self.uav_positions)]
        for rec, nus in zip(out, self.nuisance):
            if nus:
                rec["nuisance"] = {k: [float(v[0]), float(v[1])] for k, v in nus.items()}
        return out


def nees(estimate, covariance, truth):
    """Normalised estimation error squared e^T P^-1 e (2 on average for a consistent filter).

    Closed form for (..., 2) errors and (..., 2, 2) covariances; inf for a singular P."""
    e = np.asarray(estimate, float) - np.asarray(truth, float)
    P = np.asarray(covariance, float)
    det = det_2x2(P)
    quad = (e[..., 0] * e[..., 0] * P[..., 1, 1] + e[..., 1] * e[..., 1] * P[..., 0, 0]
            - e[..., 0] * e[..., 1] * (P[..., 0, 1] + P[..., 1, 0]))
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(det > 0, quad / np.where(det > 0, det, 1.0), np.inf)
    return float(out) if out.ndim == 0 else out


def pcrlb_prior(area) -> np.ndarray:
    """Prior information of a source uniform in the disc, Gaussian-approximated: (R^2/4 I)^-1."""
    return np.eye(2) * (4.0 / area.radius_m ** 2)


def mission_result(seed, truth, estimates, covariances, pcrlb_trace, uav_positions=(),
                   clipped: int = 0, nuisance=()) -> MissionResult:
    """A MissionResult from per-step estimates (K, 2) and covariances (K, 2, 2): the true
    error, the filter's claim sqrt(trace P) and the NEES derived from them."""
    truth = np.asarray(truth, float)
    est = np.asarray(estimates, float)
    cov = np.asarray(covariances, float)
    return MissionResult(
        seed=seed, truth=truth, estimates=est, covariances=cov,
        errors=np.linalg.norm(est - truth[None, :], axis=1),
        sqrt_trace_p=np.sqrt(np.maximum(np.trace(cov, axis1=1, axis2=2), 0.0)),
        nees=np.asarray(nees(est, cov, truth[None, :])),
        pcrlb_trace=np.asarray(pcrlb_trace, float), uav_positions=list(uav_positions),
        clipped=clipped, nuisance=list(nuisance))


def per_step_stats(results: list[MissionResult]) -> list[dict]:
    """The per-step statistics of the JSON summary over a set of runs."""
    err = np.stack([r.errors for r in results])
    stp = np.stack([r.sqrt_trace_p for r in results])
    ne = np.stack([r.nees for r in results])
    pc = np.stack([r.pcrlb_trace for r in results])
    out = []
    for i in range(err.shape[1]):
        e = err[:, i]
        out.append({
            "step": i + 1,
            "median_error_m": float(np.median(e)),
            "p95_error_m": float(np.percentile(e, 95)),
            "rmse_true_m": float(math.sqrt(np.mean(e * e))),
            "sqrt_trace_p_m": float(np.mean(stp[:, i])),
            "pcrlb_m": float(math.sqrt(np.mean(pc[:, i]))),
            "nees": float(np.mean(ne[:, i])),
            "frac_within_100m": float(np.mean(e <= 100.0)),
        })
    return out


def steps_to_converge(errors: np.ndarray, threshold_m: float = 100.0) -> float:
    """First step from which the error stays under the threshold to the end (inf if never)."""
    above = np.flatnonzero(errors > threshold_m)
    if len(above) == 0:
        return 1.0
    if above[-1] == len(errors) - 1:
        return math.inf
    return float(above[-1] + 2)
