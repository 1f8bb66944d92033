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
