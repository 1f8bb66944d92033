"""The paper's planning objective (eq. 16-17): det(J + sum_j g_j g_j^T / sigma^2).

J is the prior information (the estimator's P^-1), g_j the RSS Jacobian at UAV j's next
waypoint evaluated at the current estimate.
"""

from __future__ import annotations

import numpy as np

from fusion.fim import det_sym, rank_one_terms, sym_terms
from fusion.planners.base import PlanRequest, next_positions


class FimObjective:
    """det-FIM of a request's UAVs for candidate headings."""

    def __init__(self, req: PlanRequest):
        self.req = req
        self.prior = sym_terms(req.prior_information)

    def terms(self, positions, headings):
        """Rank-one information terms (..., 3) at the waypoints reached with ``headings``."""
        req = self.req
        wp = next_positions(positions, headings, req.limits.step_m)
        return rank_one_terms(req.estimate, wp, req.exponent, req.d0_m, req.sigma_db)

    def det(self, headings) -> float:
        t = self.terms(self.req.positions, headings)
        return float(det_sym(self.prior + np.sum(t, axis=0)))
