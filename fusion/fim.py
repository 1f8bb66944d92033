"""Fisher information of RSS measurements (paper eq. 14-15).

For a 2-D source and scalar RSS samples with i.i.d. N(0, sigma^2) noise, one sample taken at
u contributes the rank-one matrix ``g g^T / sigma^2`` with g the Jacobian row of eq. 15.
The planners work on the three distinct entries (xx, xy, yy) of these symmetric 2x2 matrices,
so that thousands of candidate waypoints are scored with plain array arithmetic.
"""

from __future__ import annotations

import numpy as np

from swarm.kernel.channel import rss_gradient


def rank_one_entries(sx, sy, px, py, exponent: float, d0_m: float, sigma_db: float):
    """(xx, xy, yy) of ``g g^T / sigma^2``, each its own array, from source and position
    coordinates (broadcast): the planners' inner loop, so no (..., 2) intermediates."""
    gx, gy = rss_gradient(sx, sy, px, py, exponent, d0_m)
    inv_var = 1.0 / (sigma_db * sigma_db)
    return gx * gx * inv_var, gx * gy * inv_var, gy * gy * inv_var


def rank_one_terms(source, positions, exponent: float, d0_m: float, sigma_db: float):
    """(xx, xy, yy) of ``g g^T / sigma^2`` for every position: shape (..., 3)."""
    s = np.asarray(source, float)
    u = np.asarray(positions, float)
    return np.stack(rank_one_entries(s[..., 0], s[..., 1], u[..., 0], u[..., 1], exponent,
                                     d0_m, sigma_db), axis=-1)


def measurement_information(source, positions, exponent: float, d0_m: float, sigma_db: float):
    """``H^T R^-1 H`` (..., 2, 2) of one step's samples taken at ``positions`` (..., n, 2):
    the sum of their rank-one terms (a leading axis batches missions)."""
    t = np.sum(rank_one_terms(source, np.asarray(positions, float), exponent, d0_m, sigma_db),
               axis=-2)
    return sym_matrix(t)


def accumulate(information, source, positions, exponent: float, d0_m: float, sigma_db: float):
    """Eq. 14: ``I_k = I_{k-1} + H_k^T R_k^-1 H_k`` with H_k evaluated at ``source``."""
    return np.asarray(information, float) + measurement_information(
        source, positions, exponent, d0_m, sigma_db)


def det_sym(terms):
    """Determinant of symmetric 2x2 matrices given as (..., 3) = (xx, xy, yy)."""
    return terms[..., 0] * terms[..., 2] - terms[..., 1] * terms[..., 1]


def sym_terms(matrix) -> np.ndarray:
    """(xx, xy, yy) of symmetric 2x2 matrices (..., 2, 2): shape (..., 3)."""
    m = np.asarray(matrix, float)
    return np.stack([m[..., 0, 0], 0.5 * (m[..., 0, 1] + m[..., 1, 0]), m[..., 1, 1]], axis=-1)


def sym_matrix(terms) -> np.ndarray:
    """(..., 2, 2) symmetric matrices from (..., 3) = (xx, xy, yy)."""
    t = np.asarray(terms, float)
    return np.stack([t[..., 0:2], t[..., 1:3]], axis=-2)


def det_2x2(M) -> np.ndarray:
    M = np.asarray(M, float)
    return M[..., 0, 0] * M[..., 1, 1] - M[..., 0, 1] * M[..., 1, 0]


def inverse_2x2(M) -> np.ndarray:
    """Inverse of (..., 2, 2) matrices in closed form: the same numbers for one matrix or a
    batch (LAPACK per matrix costs more than the arithmetic). Singular -> LinAlgError."""
    M = np.asarray(M, float)
    det = det_2x2(M)
    if not np.all(np.isfinite(det)) or np.any(det == 0.0):
        raise np.linalg.LinAlgError("singular 2x2 matrix")
    adj = np.stack([np.stack([M[..., 1, 1], -M[..., 0, 1]], axis=-1),
                    np.stack([-M[..., 1, 0], M[..., 0, 0]], axis=-1)], axis=-2)
    return adj / det[..., None, None]


def trace_of_inverse(M) -> np.ndarray:
    """trace(M^-1) of (..., 2, 2) matrices: the PCRLB's mean squared error bound."""
    M = np.asarray(M, float)
    return (M[..., 0, 0] + M[..., 1, 1]) / det_2x2(M)


def information_from_covariance(P) -> np.ndarray:
    """``P^-1`` for a 2x2 covariance, the prior information the planners add to (eq. 14)."""
    return inverse_2x2(P)


# -- unknown channel parameters ------------------------------------------------------------
# The parameters are theta = (x, y, [Pt], [lambda]); one sample at u measures
# h = Pt - PL0 - 10 lambda log10(|s - u| / d0), so its gradient is
#   dh/dx, dh/dy: the position terms above (they scale with lambda),
#   dh/dPt = 1,
#   dh/dlambda = -10 log10(|s - u| / d0) = -5 log10(d^2 / d0^2)   (0 inside d0).
# With J = [[A, B], [B^T, C]] the full information (A: position, C: the unknown channel
# parameters), the information about the position when those are unknown is the Schur
# complement A - B C^-1 B^T: the inverse of the position block of J^-1. It is never more
# than A (an unknown Pt or lambda costs information), and equals A when B = 0.

NUISANCE_NAMES = ("pt_dbm", "path_loss_exponent")


def full_gradients(source, positions, exponent: float, d0_m: float, nuisance=()):
    """(..., 2 + len(nuisance)) gradients of h with respect to (x, y, *nuisance)."""
    s = np.asarray(source, float)
    u = np.asarray(positions, float)
    gx, gy = rss_gradient(s[..., 0], s[..., 1], u[..., 0], u[..., 1], exponent, d0_m)
    cols = [gx, gy]
    for name in nuisance:
        if name == "pt_dbm":
            cols.append(np.ones_like(gx))
        elif name == "path_loss_exponent":
            d2 = (s[..., 0] - u[..., 0]) ** 2 + (s[..., 1] - u[..., 1]) ** 2
            cols.append(-5.0 * np.log10(np.maximum(d2, d0_m * d0_m) / (d0_m * d0_m)))
        else:
            raise ValueError(f"unknown channel parameter {name!r}")
    return np.stack(cols, axis=-1)


def full_information(source, positions, exponent: float, d0_m: float, sigma_db: float,
                     nuisance=()):
    """sum_s g_s g_s^T / sigma^2 over the samples at ``positions`` (..., n, 2): (..., k, k)."""
    g = full_gradients(source, positions, exponent, d0_m, nuisance)
    return np.einsum("...ni,...nj->...ij", g, g) / (sigma_db * sigma_db)


def schur_position(J):
    """The information about the position (..., 2, 2) in a full information (..., k, k)
    whose other parameters are unknown: A - B C^-1 B^T."""
    J = np.asarray(J, float)
    if J.shape[-1] == 2:
        return J
    A, B, C = J[..., :2, :2], J[..., :2, 2:], J[..., 2:, 2:]
    return A - B @ np.linalg.solve(C, np.swapaxes(B, -1, -2))


def flat_prior_information(lo: float, hi: float) -> float:
    """1 / variance of a flat prior on [lo, hi] (a Gaussian approximation of it)."""
    return 12.0 / (hi - lo) ** 2


class Pcrlb:
    """The posterior Cramer-Rao bound of the source position along the flown path: the
    information of the samples at the true source and the true channel, plus the prior's
    (the disc, Gaussian-approximated; for the channel parameters the estimator does not
    know, their flat priors), the position's part taken as the Schur complement.
    ``add(truth, positions)`` returns trace(J_position^-1) after that step."""

    def __init__(self, scenario):
        self.ch = scenario.sensor_channel
        self.nuisance = scenario.estimator.nuisance
        r2 = scenario.area.radius_m ** 2
        if not self.nuisance:
            self.J = np.eye(2) * (4.0 / r2)
            return
        m = scenario.estimator
        prior = [4.0 / r2, 4.0 / r2]
        if m.pt_unknown:
            prior.append(flat_prior_information(*m.pt_range_dbm))
        if m.exponent_unknown:
            prior.append(flat_prior_information(*m.exponent_range))
        self.J = np.diag(prior)

    def add(self, truth, positions) -> float:
        ch = self.ch
        if not self.nuisance:  # the known channel: exactly the eq. 14 recursion, as before
            self.J = accumulate(self.J, truth, positions, ch.path_loss_exponent, ch.d0_m,
                                ch.sigma_db)
        else:
            self.J = self.J + full_information(truth, positions, ch.path_loss_exponent,
                                               ch.d0_m, ch.sigma_db, self.nuisance)
        return self.current()

    def current(self) -> float:
        """trace(J_position^-1) now."""
        return float(trace_of_inverse(schur_position(self.J)))
