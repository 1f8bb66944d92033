"""What a planner is given and what it returns: the plug-in interface of a waypoint planner.

A planner gets a ``PlanRequest`` (the UAVs that sent a sample this step, their poses, the
current estimate and the information it carries, the channel constants and the limits) and
returns one heading per UAV, in radians, each within ``+-limits.max_turn_rad`` of the UAV's
current heading. Every UAV then flies ``limits.step_m`` along its heading (paper eq. 11-12);
a heading outside the turn window is clipped by the UAV itself and reported as an event.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from fusion.params import NoParams, read_params


@dataclass(frozen=True)
class Limits:
    step_m: float
    max_turn_rad: float
    r_min_m: float
    r_max_m: float

    @classmethod
    def from_scenario(cls, scenario) -> "Limits":
        u = scenario.uavs
        return cls(u.step_m, math.radians(u.max_turn_deg), u.r_min_m, u.r_max_m)


@dataclass(frozen=True)
class PlanRequest:
    """Everything a planner sees. Arrays are (N, 2) positions, (N,) headings in radians.

    ``estimate`` (2,) and ``prior_information`` (2, 2) = P^-1 of the estimator's position
    covariance; ``exponent``, ``d0_m``, ``sigma_db`` are the channel the estimator assumes
    (the exponent its current estimate when it is unknown); ``ids`` the UAV ids of the rows;
    ``seed`` and ``step`` for seeded choices. When channel parameters are unknown,
    ``nuisance`` names them and ``prior_full`` (k, k) is the information over (x, y,
    *nuisance): the position's information is its Schur complement.
    """

    positions: np.ndarray
    headings: np.ndarray
    estimate: np.ndarray
    prior_information: np.ndarray
    exponent: float
    d0_m: float
    sigma_db: float
    limits: Limits
    seed: int = 0
    step: int = 0
    ids: tuple[int, ...] = ()
    prior_full: np.ndarray | None = None
    nuisance: tuple[str, ...] = ()


class Planner(ABC):
    """Base class of a waypoint planner (a plug-in: see ``fusion.registry``).

    ``__init__(scenario, seed)`` is called once per mission (``self.params``: its ``Params``
    as the scenario's ``[planner.params]`` sets them); ``prepare()`` once before a mission's
    first plan (by default nothing); ``plan(request)`` once per step with
    the UAVs that sent a sample, returning headings (N,) in radians. ``uses_truth`` marks a
    reference planner that is given the true source (never a default: it bounds what a
    planner could do, it is not one a real swarm can run).
    """

    name = "planner"
    uses_truth = False
    max_uavs: int | None = None  # the most UAVs it can plan for (checked before a run starts)
    Params = NoParams
    batched = False  # swarm.sim.batch can plan many missions of it at once

    def __init__(self, scenario=None, seed: int = 0):
        self.scenario = scenario
        self.seed = seed
        self.params = self.params_of(scenario) if scenario is not None else self.Params()

    @classmethod
    def params_of(cls, scenario):
        """This plug-in's ``Params`` as the scenario sets them (exit 2 on a bad one)."""
        return read_params(cls, scenario.planner.params, "planner")

    def prepare(self) -> None:
        """Called once before a mission's first plan (not when a command only checks that
        the plug-in loads): compile or load what the first plan would otherwise wait for."""

    @abstractmethod
    def plan(self, request: PlanRequest) -> np.ndarray:
        """One heading per UAV of ``request``, in radians, within its turn window."""


def wrap_angle(a):
    """Angle in (-pi, pi]."""
    return np.mod(np.asarray(a, float) + math.pi, 2.0 * math.pi) - math.pi


def next_positions(positions, headings, step_m):
    """Waypoints reached flying ``step_m`` along ``headings`` (eq. 11, 16a)."""
    h = np.asarray(headings, float)
    return np.asarray(positions, float) + step_m * np.stack([np.cos(h), np.sin(h)], axis=-1)
