"""What an estimator is fed and what it reports: the plug-in interface.

The source is static, so there is no prediction step. Every step the estimator is fed that
step's samples, ``positions`` (n, 2) in metres and ``rss`` (n,) in dB, n >= 0 varying from
step to step (UAVs join and leave; n = 0 must be accepted and change nothing). It reports the
source estimate (2,) and its covariance (2, 2) (the planners use its inverse as the prior
information, eq. 14), and ``nuisance()``: posterior mean and sd of any other parameter it
estimates (e.g. an unknown transmit power), carried in every estimate message.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from fusion.params import NoParams, read_params


class Estimator(ABC):
    """Base class of a source estimator (a plug-in: see ``fusion.registry``).

    ``from_scenario(scenario, seed)`` builds one for a mission (the channel the estimator
    assumes is ``scenario.channel``; it never sees the truth); its tuning knobs are its
    ``Params`` (``fusion.params``), read from the scenario's ``[estimator.params]`` with
    ``params_of``. The engine calls ``update`` every step, reads ``estimate``, ``covariance``
    and ``nuisance()``, and, when the scenario's [estimator] says a channel parameter is
    unknown (which only an estimator that lists it in ``estimates`` is given), ``joint()``.
    """

    name = "estimator"
    # the channel parameters it can estimate when the scenario's [estimator] calls them
    # unknown (pt_dbm, path_loss_exponent); a scenario asking for others is refused up front
    estimates: frozenset[str] = frozenset()
    Params = NoParams
    batched = False  # swarm.sim.batch can advance many missions of it at once

    @classmethod
    def params_of(cls, scenario):
        """This plug-in's ``Params`` as the scenario sets them (exit 2 on a bad one)."""
        return read_params(cls, scenario.estimator.params, "estimator")

    @classmethod
    @abstractmethod
    def from_scenario(cls, scenario, seed: int) -> "Estimator":
        """One estimator for a mission of ``scenario`` (``seed``: its random guess)."""

    @abstractmethod
    def update(self, positions, rss) -> None:
        """Fuse one step's samples: ``positions`` (n, 2) m, ``rss`` (n,) dB, n >= 0."""

    @property
    @abstractmethod
    def estimate(self) -> np.ndarray:
        """The source estimate (2,)."""

    @property
    @abstractmethod
    def covariance(self) -> np.ndarray:
        """Its covariance (2, 2)."""

    def nuisance(self) -> dict[str, tuple[float, float]]:
        """{parameter: (posterior mean, posterior sd)} of what it estimates besides the
        position (nothing by default)."""
        return {}

    def joint(self):
        """(names, mean, covariance) over (x, y, *names): the joint posterior, for an
        estimator that also estimates channel parameters (see ``estimates``)."""
        raise NotImplementedError(f"{self.name} estimates no channel parameter")


def unsupported(cls, scenario) -> list[str]:
    """The channel parameters ``scenario`` says are unknown that estimator class ``cls``
    cannot estimate."""
    return [n for n in scenario.estimator.nuisance if n not in cls.estimates]


def initial_covariance(area) -> np.ndarray:
    """P0 "covering the disc": the covariance of (guess - source), both uniform in the disc.

    Each is uniform in a disc of radius R (covariance R^2/4 I), independent, so the
    difference has covariance R^2/2 I.
    """
    return np.eye(2) * (area.radius_m ** 2 / 2.0)
