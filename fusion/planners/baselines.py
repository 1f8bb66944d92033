"""Baseline planners under the same constraints: ``straight`` (fly at the estimate),
``circle`` (orbit it) and ``random``. Each picks a desired heading per UAV; the shared
``target_planner`` turns it into the closest feasible one and repairs distances."""

from __future__ import annotations

import math

import numpy as np

from fusion.planners.base import PlanRequest, wrap_angle
from fusion.planners.constraints import CoordinateSelector, request_violation, turn_window
from fusion.planners.joint import JOINT_MAX_UAVS, joint_best
from swarm.kernel.channel import STREAM_PLANNER


def target_planner(req: PlanRequest, desired) -> np.ndarray:
    """Headings closest to ``desired`` within the turn window, repaired for distances."""
    phi = req.limits.max_turn_rad
    prev = np.asarray(req.headings, float)
    delta = np.clip(wrap_angle(np.asarray(desired, float) - prev), -phi, phi)
    want = prev + delta
    cands = np.concatenate([turn_window(prev, phi, 81), want[:, None]], axis=1)

    def score(j, cand, _h):
        return -np.abs(cand - want[j])

    h = CoordinateSelector(req).ascend(cands, want, score)
    if len(h) <= JOINT_MAX_UAVS and request_violation(req, h) > 0:
        h = joint_best(req, cands, scores=[-np.abs(cands[j] - want[j]) for j in range(len(h))])
    return h


def bearing_to_estimate(req: PlanRequest):
    d = np.asarray(req.estimate)[None, :] - np.asarray(req.positions)
    return np.arctan2(d[:, 1], d[:, 0]), np.linalg.norm(d, axis=1)


def plan_straight(req: PlanRequest) -> np.ndarray:
    bearing, _ = bearing_to_estimate(req)
    return target_planner(req, bearing)


def plan_circle(req: PlanRequest, radius_m: float | None = None) -> np.ndarray:
    """Orbit the estimate counter-clockwise at ``radius_m`` (default: 2 steps, >= 1 km).

    Guidance: heading = bearing + pi/2 * min(R / r, 2): straight in from far away,
    tangent on the orbit, straight out when much closer than R.
    """
    radius = radius_m or max(1000.0, 2.0 * req.limits.step_m)
    bearing, r = bearing_to_estimate(req)
    turn = 0.5 * math.pi * np.minimum(radius / np.maximum(r, 1e-9), 2.0)
    return target_planner(req, bearing + turn)


def plan_random(req: PlanRequest) -> np.ndarray:
    ids = req.ids or tuple(range(1, len(req.positions) + 1))
    phi = req.limits.max_turn_rad
    offsets = np.array([np.random.default_rng([req.seed, STREAM_PLANNER, req.step, j])
                        .uniform(-phi, phi) for j in ids])
    return target_planner(req, np.asarray(req.headings, float) + offsets)
