"""The built-in estimators as plug-ins (registered under ``uav_swarm_rss.estimators``): each
is a family whose ``from_scenario`` picks its variant from what the scenario's [estimator]
section says is unknown, and declares the parameters the scenario may set."""

from __future__ import annotations

from typing import Annotated

import msgspec

from fusion.estimators.base import Estimator, initial_covariance
from fusion.estimators.ekf import EkfEstimator, NuisanceEkfEstimator
from fusion.estimators.grid import GridEstimator
from fusion.estimators.nuisance_grid import LAMBDAS, NuisanceGridEstimator
from swarm.kernel.channel import draw_guess


class GridParams(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    size: Annotated[int, msgspec.Meta(
        ge=8, le=512, description="cells per side of the position grid (its cost grows "
                                  "with the square)")] = 64
    exponent_points: Annotated[int, msgspec.Meta(
        ge=3, le=401, description="path-loss exponents marginalised over when the "
                                  "exponent is unknown")] = LAMBDAS


class GridFilter(Estimator):
    """``grid``: the point-mass Bayes filter (Pt and lambda marginalised when unknown)."""

    name = "grid"
    estimates = frozenset({"pt_dbm", "path_loss_exponent"})
    Params = GridParams
    batched = True  # (fusion.batch: the known channel, default parameters)

    @classmethod
    def from_scenario(cls, scenario, seed: int):
        p = cls.params_of(scenario)
        if scenario.estimator.nuisance:
            return NuisanceGridEstimator(scenario.channel, scenario.area, scenario.estimator,
                                         size=p.size, lambdas=p.exponent_points)
        return GridEstimator(scenario.channel, scenario.area, size=p.size,
                             add_loglik=compiled_loglik(scenario.uavs.count))


COMPILED_FROM = 100  # UAVs: a swarm this large fuses with the compiled log-likelihood


def compiled_loglik(uavs: int):
    """The grid's log-likelihood compiled for a swarm of ``uavs`` of at least COMPILED_FROM:
    ``grid_compiled``'s where it gives numpy's bits on this machine (3.4x numpy's at a
    thousand samples, measured, where numpy's float32 log10 is the C library's), else
    ``grid_hybrid``'s (numpy's own log10 between compiled passes: 2.4x on a numpy with
    AVX-512), else None (numpy's). Loading the compiled code and checking its bits costs
    ~0.6 s once a process: a small swarm's fusion (a few samples a step) would gain nothing."""
    if uavs < COMPILED_FROM:
        return None
    from fusion.estimators import grid_compiled, grid_hybrid

    if grid_compiled.exact():
        return grid_compiled.add_grid_loglik_compiled
    return grid_hybrid.add_grid_loglik_hybrid if grid_hybrid.exact() else None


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
