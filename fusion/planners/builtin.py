"""The built-in planners as plug-ins (registered under ``uav_swarm_rss.planners`` in
pyproject.toml, found like any third-party one)."""

from __future__ import annotations

from typing import Annotated

import msgspec

from fusion.planners.base import Planner, PlanRequest
from fusion.planners.baselines import plan_circle, plan_random, plan_straight
from fusion.planners.fim_planner import plan_fim
from fusion.planners.joint import JOINT_MAX_UAVS, plan_exhaustive
from fusion.planners.nuisance import LOOKAHEAD_STEPS


class FimParams(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    grid_count: Annotated[int, msgspec.Meta(
        ge=9, le=721, description="headings per UAV on the first grid of its turn window")] = 81
    refine: Annotated[int, msgspec.Meta(
        ge=0, le=8, description="refinements around the best heading, each 10x finer")] = 3
    lookahead_steps: Annotated[int, msgspec.Meta(
        ge=1, le=50, description="unknown channel parameters: waypoints flown straight "
                                 "that score a heading")] = LOOKAHEAD_STEPS


class FimPlanner(Planner):
    """The paper's det-FIM maximisation (default); with unknown channel parameters, of the
    position's Schur complement of the full information."""

    name = "fim"
    Params = FimParams
    batched = True  # (fusion.batch: the known channel, default parameters)

    def prepare(self) -> None:
        if self.scenario is not None and self.scenario.uavs.count > JOINT_MAX_UAVS:
            # past three UAVs the ascent is compiled: compile (or load) it before step one
            from fusion.planners.sweeps import warm_up

            warm_up()

    def plan(self, request: PlanRequest):
        p = self.params
        if request.prior_full is not None:
            from fusion.planners.nuisance import plan_fim_nuisance

            return plan_fim_nuisance(request, p.grid_count, p.refine, p.lookahead_steps)
        return plan_fim(request, p.grid_count, p.refine)


class ClairvoyantPlanner(FimPlanner):
    """``fim`` given the true source: a bound on what any planner could do, not a planner a
    real swarm can run (it uses the truth: never a default)."""

    name = "clairvoyant"
    uses_truth = True
    batched = False

    def plan(self, request: PlanRequest):
        import dataclasses

        from swarm.kernel.channel import draw_source

        truth = draw_source(self.seed, self.scenario.area)
        return super().plan(dataclasses.replace(request, estimate=truth))


class ExhaustivePlanner(Planner):
    """det-FIM on the full joint 1-degree grid (reference, N <= 3)."""

    name = "exhaustive"
    max_uavs = JOINT_MAX_UAVS

    def plan(self, request: PlanRequest):
        return plan_exhaustive(request)


class StraightPlanner(Planner):
    """Fly at the estimate."""

    name = "straight"

    def plan(self, request: PlanRequest):
        return plan_straight(request)


class CirclePlanner(Planner):
    """Orbit the estimate at max(1 km, 2 v T)."""

    name = "circle"

    def plan(self, request: PlanRequest):
        return plan_circle(request)


class RandomPlanner(Planner):
    """A seeded random heading within the turn window."""

    name = "random"

    def plan(self, request: PlanRequest):
        return plan_random(request)
