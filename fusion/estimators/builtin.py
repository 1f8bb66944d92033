"""The built-in estimators as plug-ins (registered under ``uav_swarm_rss.estimators``): each
name picks its variant from what the scenario's [estimator] section says is unknown."""

from __future__ import annotations

from fusion.estimators.base import Estimator, initial_covariance
from fusion.estimators.ekf import EkfEstimator, NuisanceEkfEstimator
from fusion.estimators.grid import GridEstimator
from fusion.estimators.nuisance_grid import NuisanceGridEstimator
from swarm.kernel.channel import draw_guess


class GridFilter(Estimator):
    """``grid``: the point-mass Bayes filter (Pt and lambda marginalised when unknown)."""

    name = "grid"
    estimates = frozenset({"pt_dbm", "path_loss_exponent"})

    @classmethod
    def from_scenario(cls, scenario, seed: int):
        if scenario.estimator.nuisance:
            return NuisanceGridEstimator(scenario.channel, scenario.area, scenario.estimator)
        return GridEstimator(scenario.channel, scenario.area)


class EkfFilter(Estimator):
    """``ekf``: the paper's EKF ([x, y], or [x, y, Pt] and [x, y, Pt, lambda])."""

    name = "ekf"
    estimates = frozenset({"pt_dbm", "path_loss_exponent"})

    @classmethod
    def from_scenario(cls, scenario, seed: int):
        x0, P0 = draw_guess(seed, scenario.area), initial_covariance(scenario.area)
        if scenario.estimator.nuisance:
            return NuisanceEkfEstimator(scenario.channel, x0, P0, scenario.estimator)
        return EkfEstimator(scenario.channel, x0, P0)
