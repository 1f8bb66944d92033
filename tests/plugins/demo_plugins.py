"""Plug-ins defined outside the project, as a researcher would write them (tests only)."""

import numpy as np

from fusion.estimators.grid import GridEstimator
from fusion.planners.base import Planner


class ZigZag(Planner):
    """Half the turn limit to the left on odd steps, to the right on even ones."""

    def plan(self, request):
        sign = 1.0 if request.step % 2 else -1.0
        return np.asarray(request.headings, float) + sign * 0.5 * request.limits.max_turn_rad


class CoarseGrid(GridEstimator):
    """The grid filter on a 32 x 32 grid."""

    @classmethod
    def from_scenario(cls, scenario, seed):
        return cls(scenario.channel, scenario.area, size=32)


def spiral(request):
    """A planner as a plain function: keep turning left at the limit."""
    return np.asarray(request.headings, float) + request.limits.max_turn_rad


class HalfBuilt(GridEstimator.__mro__[1]):  # fusion.estimators.base.Estimator
    """An estimator that forgot ``update`` and ``covariance``: refused, not a traceback."""

    @classmethod
    def from_scenario(cls, scenario, seed):
        return cls()

    @property
    def estimate(self):
        return np.zeros(2)
