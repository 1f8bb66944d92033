"""The fusion engine: one step's samples in, estimate and next waypoints out. Pure, no I/O.

The in-process simulator and the Zenoh fusion service both drive this class, so a
distributed lockstep run computes exactly what ``swarm sim`` computes.

Data path of a step: ``update(k, samples)`` feeds the estimator (and the eq. 14 information
recursion); ``plan(k, samples)`` gives the planner the UAVs that sent a sample, the estimate
and P^-1 as prior information, and returns each UAV's waypoint for step k + 1.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fusion.estimators.base import initial_covariance
from fusion.fim import (accumulate, flat_prior_information, full_information,
                        information_from_covariance, schur_position)
from fusion.planners.base import Limits, PlanRequest, next_positions
from fusion.registry import make_estimator, make_planner


@dataclass(frozen=True)
class Sample:
    """One RSS sample; it carries the UAV's pose so the fusion needs no look-up for h(x)."""

    uav_id: int
    position: tuple[float, float]
    heading: float
    rss_db: float
    seq: int = field(default=0, compare=False)  # its sender's sequence number (the bus's)


@dataclass(frozen=True)
class Command:
    waypoint: tuple[float, float]
    heading: float


class FusionEngine:
    def __init__(self, scenario, estimator: str, planner: str, seed: int):
        self.scenario = scenario
        self.estimator_name = estimator
        self.planner_name = planner
        self.seed = seed
        self.estimator = make_estimator(estimator, scenario, seed)
        self.planner = make_planner(planner, scenario, seed)
        self.planner.prepare()
        self.limits = Limits.from_scenario(scenario)
        self.names = scenario.estimator.nuisance  # the channel parameters it estimates
        # Paper eq. 14 recursion, prior information included (I_0 = P0^-1); with unknown
        # channel parameters over (x, y, *names), the position's part its Schur complement.
        self._full = np.linalg.inv(initial_covariance(scenario.area))
        if self.names:
            m = scenario.estimator
            extra = [flat_prior_information(*(m.pt_range_dbm if n == "pt_dbm" else
                                              m.exponent_range)) for n in self.names]
            self._full = np.diag([*np.diag(self._full), *extra])
        self.step = 0

    @property
    def information(self) -> np.ndarray:
        return schur_position(self._full)

    def nuisance(self) -> dict[str, tuple[float, float]]:
        """Posterior mean and sd of each channel parameter the estimator does not know."""
        return self.estimator.nuisance()

    def _exponent(self) -> float:
        """The path-loss exponent to linearise at: the estimate's when it is unknown."""
        if "path_loss_exponent" in self.names:
            return self.estimator.nuisance()["path_loss_exponent"][0]
        return self.scenario.channel.path_loss_exponent

    def update(self, step: int, samples: list[Sample]) -> None:
        """Fuse one step's samples (any number, in UAV-id order for determinism)."""
        samples = sorted(samples, key=lambda s: s.uav_id)
        pos = np.array([s.position for s in samples], float).reshape(-1, 2)
        rss = np.array([s.rss_db for s in samples], float)
        self.estimator.update(pos, rss)
        ch = self.scenario.channel
        if len(samples):
            if self.names:
                self._full = self._full + full_information(
                    self.estimator.estimate, pos, self._exponent(), ch.d0_m, ch.sigma_db,
                    self.names)
            else:
                self._full = accumulate(self._full, self.estimator.estimate, pos,
                                        ch.path_loss_exponent, ch.d0_m, ch.sigma_db)
        self.step = step

    @property
    def estimate(self) -> np.ndarray:
        return self.estimator.estimate

    @property
    def covariance(self) -> np.ndarray:
        return self.estimator.covariance

    def plan(self, step: int, samples: list[Sample]) -> dict[int, Command]:
        """Next waypoint of every UAV that sent a sample at this step."""
        samples = sorted(samples, key=lambda s: s.uav_id)
        if not samples:
            return {}
        pos = np.array([s.position for s in samples], float)
        head = np.array([s.heading for s in samples], float)
        ch = self.scenario.channel
        prior_full = None
        if self.names:
            _names, _mean, cov = self.estimator.joint()
            prior_full = np.linalg.inv(cov)
        req = PlanRequest(positions=pos, headings=head, estimate=self.estimate,
                          prior_information=information_from_covariance(self.covariance),
                          exponent=self._exponent(), d0_m=ch.d0_m, sigma_db=ch.sigma_db,
                          limits=self.limits, seed=self.seed, step=step,
                          ids=tuple(s.uav_id for s in samples), prior_full=prior_full,
                          nuisance=self.names)
        h = np.asarray(self.planner.plan(req), float)
        wp = next_positions(pos, h, self.limits.step_m)
        return {s.uav_id: Command((float(wp[i, 0]), float(wp[i, 1])), float(h[i]))
                for i, s in enumerate(samples)}
