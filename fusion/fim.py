"""Fisher information of RSS measurements (paper eq. 14-15).

For a 2-D source and scalar RSS samples with i.i.d. N(0, sigma^2) noise, one sample taken at
u contributes the rank-one matrix ``g g^T / sigma^2`` with g the Jacobian row of eq. 15.
The planners work on the three distinct entries (xx, xy, yy) of these symmetric 2x2 matrices,
so that thousands of candidate waypoints are scored with plain array arithmetic.
"""

from __future__ import annotations

import numpy as np

from swarm.channel import rss_jacobian


def rank_one_terms(source, positions, exponent: float, d0_m: float, sigma_db: float):
    """(xx, xy, yy) of ``g g^T / sigma^2`` for every position: shape (..., 3)."""
    g = rss_jacobian(source, positions, exponent, d0_m)
    gx, gy = g[..., 0], g[..., 1]
    inv_var = 1.0 / (sigma_db * sigma_db)
    return np.stack([gx * gx, gx * gy, gy * gy], axis=-1) * inv_var


def measurement_information(source, positions, exponent: float, d0_m: float, sigma_db: float):
    """``H^T R^-1 H`` (2, 2) of one step's samples taken at ``positions`` (n, 2)."""
    H = rss_jacobian(source, np.atleast_2d(positions), exponent, d0_m)
    return H.T @ H / (sigma_db * sigma_db)


def accumulate(information, source, positions, exponent: float, d0_m: float, sigma_db: float):
    """Eq. 14: ``I_k = I_{k-1} + H_k^T R_k^-1 H_k`` with H_k evaluated at ``source``."""
    return np.asarray(information, float) + measurement_information(
        source, positions, exponent, d0_m, sigma_db)


def det_sym(terms):
    """Determinant of symmetric 2x2 matrices given as (..., 3) = (xx, xy, yy)."""
    return terms[..., 0] * terms[..., 2] - terms[..., 1] * terms[..., 1]


def sym_terms(matrix) -> np.ndarray:
    """(xx, xy, yy) of a symmetric 2x2 matrix."""
    m = np.asarray(matrix, float)
    return np.array([m[0, 0], 0.5 * (m[0, 1] + m[1, 0]), m[1, 1]])


def information_from_covariance(P) -> np.ndarray:
    """``P^-1`` for a 2x2 covariance, the prior information the planners add to (eq. 14)."""
    return np.linalg.inv(np.asarray(P, float))
