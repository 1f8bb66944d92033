"""The constraints every planner works under (paper eq. 12-13) and the least-violation rule.

- speed: every UAV flies exactly ``step_m = v T`` per period;
- turn: the new heading lies within ``+-max_turn`` of the previous one;
- distance: ``r_min <= |u_i - u_j| <= r_max`` between the next waypoints of every pair.
When no heading set meets the distance constraints, the planner returns the set with the least
total violation ``sum(max(0, r_min - d) + max(0, d - r_max))`` over pairs, and among those
the best-scoring one: speed and turn limits are never relaxed. Second to real violations,
planners avoid a safety margin inside the limits (``selection_violation``) so that they do not
fly into a corner from which no heading set complies.
"""

from __future__ import annotations

import numpy as np

from fusion.planners.base import Limits, PlanRequest, next_positions

VIOLATION_TOL = 1e-6  # violations this close count as equal
HARD_WEIGHT = 1e6  # a metre of real violation outweighs any amount of margin violation


def pair_violation(d, r_min: float, r_max: float):
    return np.maximum(0.0, r_min - d) + np.maximum(0.0, d - r_max)


def safety_margin(limits: Limits) -> float:
    """How far inside the distance limits the planners prefer to stay: min(2 v T, (r_max -
    r_min) / 4)."""
    return min(2.0 * limits.step_m, 0.25 * (limits.r_max_m - limits.r_min_m))


def selection_violation(d, limits: Limits):
    """What the planners minimise first: real violation, then intrusion into a safety margin.

    A myopic planner can corner itself: two UAVs converging at r_min + 1 m cannot turn away
    in one 40-degree step. So headings that keep every pair ``safety_margin`` inside the
    limits are preferred to any better-scoring one that does not, and a real violation weighs
    HARD_WEIGHT times more than a margin intrusion.
    """
    margin = safety_margin(limits)
    lo, hi = limits.r_min_m, limits.r_max_m
    if d.size and np.max(d) <= hi - margin:
        # No pair near r_max (the usual case): the r_max terms are exact zeros, left out.
        return (HARD_WEIGHT * np.maximum(0.0, lo - d)
                + np.maximum(0.0, (lo + margin) - d))
    return (HARD_WEIGHT * pair_violation(d, lo, hi)
            + pair_violation(d, lo + margin, hi - margin))


def total_violation(waypoints, limits: Limits) -> float:
    """Sum over pairs of the distance-constraint violation of a set of waypoints (N, 2)."""
    w = np.asarray(waypoints, float)
    if len(w) < 2:
        return 0.0
    d = np.linalg.norm(w[:, None, :] - w[None, :, :], axis=-1)
    iu = np.triu_indices(len(w), 1)
    return float(np.sum(pair_violation(d[iu], limits.r_min_m, limits.r_max_m)))


def margin_violation(positions, headings, limits: Limits):
    """``selection_violation`` summed over the pairs of next waypoints: positions (..., N, 2),
    headings (..., N) -> (...). One swarm of many UAVs: over the pairs ``close_pairs`` finds
    (the others are inside the margins), not all N^2 / 2."""
    w = next_positions(positions, headings, limits.step_m)
    n = w.shape[-2]
    if n < 2:
        return np.zeros(w.shape[:-2])
    if w.ndim == 2:  # (close_pairs itself takes every pair of a small or wide swarm)
        margin = safety_margin(limits)
        iu, ju = close_pairs(w, limits.r_min_m + margin, limits.r_max_m - margin)
        return np.sum(selection_violation(np.linalg.norm(w[iu] - w[ju], axis=-1), limits))
    d = np.linalg.norm(w[..., :, None, :] - w[..., None, :, :], axis=-1)
    iu, ju = np.triu_indices(n, 1)
    return np.sum(selection_violation(d[..., iu, ju], limits), axis=-1)


def request_violation(req: PlanRequest, headings) -> float:
    """``margin_violation`` of one request's UAVs flying ``headings``."""
    return float(margin_violation(req.positions, headings, req.limits))


def turn_window(headings, max_turn: float, count: int):
    """(..., N, count) candidate headings evenly spanning [h - max_turn, h + max_turn]."""
    offsets = np.linspace(-max_turn, max_turn, count)
    return np.asarray(headings, float)[..., None] + offsets


def pick_least_violating(viol, score):
    """Along the last axis: the best-scoring candidate among the least-violating ones."""
    ok = viol <= np.min(viol, axis=-1, keepdims=True) + VIOLATION_TOL
    return np.argmax(np.where(ok, score, -np.inf), axis=-1)


def ascent_choice(waypoints, idx, j: int, score, limits: Limits) -> int:
    """The candidate UAV j takes in a sweep of coordinate ascent: the best-scoring of those
    least violating the distance limits to the others' chosen waypoints, kept only when it
    violates less than the incumbent ``idx[j]`` or, as little, scores more.
    ``waypoints`` (n, m, 2) are every UAV's candidates, ``score`` (m,) UAV j's."""
    n = len(idx)
    if n > 1:
        others = np.delete(waypoints[np.arange(n), idx], j, axis=0)
        d = np.hypot(waypoints[j][:, None, 0] - others[None, :, 0],
                     waypoints[j][:, None, 1] - others[None, :, 1])
        viol = np.sum(selection_violation(d, limits), axis=1)
    else:
        viol = np.zeros(len(score))
    k = int(pick_least_violating(viol, score))
    i = int(idx[j])
    if k != i and (viol[k] < viol[i] - VIOLATION_TOL or
                   (viol[k] <= viol[i] + VIOLATION_TOL and score[k] > score[i])):
        return k
    return i


class CoordinateSelector:
    """Coordinate-wise choice among per-UAV candidates under the distance constraints.

    ``score(j, cand_j, chosen)`` returns the score of each candidate heading of UAV j given
    the others' chosen headings; a candidate is taken when its constraint violation is
    minimal and, among those, its score is maximal.
    """

    def __init__(self, req: PlanRequest):
        self.req = req
        self.n = len(req.positions)

    def violation(self, j: int, cand_pos, chosen_pos) -> np.ndarray:
        if self.n == 1:
            return np.zeros(len(cand_pos))
        others = np.delete(chosen_pos, j, axis=0)
        d = np.linalg.norm(cand_pos[:, None, :] - others[None, :, :], axis=-1)
        return np.sum(selection_violation(d, self.req.limits), axis=1)

    def ascend(self, cands, headings, score, sweeps: int = 50) -> np.ndarray:
        """Coordinate ascent from ``headings`` over candidate arrays ``cands[j]``.

        The incumbent heading is candidate 0, so ties keep it and the ascent terminates.
        """
        req = self.req
        h = np.array(headings, float)
        pos = next_positions(req.positions, h, req.limits.step_m)
        for _ in range(sweeps):
            changed = False
            for j in range(self.n):
                cj = np.concatenate([h[j:j + 1], cands[j]])
                cpos = next_positions(np.broadcast_to(req.positions[j], (len(cj), 2)), cj,
                                      req.limits.step_m)
                k = int(pick_least_violating(self.violation(j, cpos, pos), score(j, cj, h)))
                if k != 0 and cj[k] != h[j]:
                    h[j] = cj[k]
                    pos[j] = cpos[k]
                    changed = True
            if not changed:
                break
        return h


def close_pairs(points, inner: float, outer: float):
    """The pairs (i < j, in row-major order) of ``points`` (n, 2) that may be closer than
    ``inner`` or farther than ``outer``: a superset, filtered exactly by the caller.

    Distance limits are local: a k-d tree finds the close pairs in O(n log n) instead of
    all n^2 / 2; far pairs only exist when the swarm spans more than ``outer``, and then every
    pair is taken (the swarm's bounding box decides).
    """
    n = len(points)
    lo, hi = points.min(axis=0), points.max(axis=0)
    if n < 64 or float(np.hypot(*(hi - lo))) > outer - 1.0:
        return np.triu_indices(n, 1)
    from scipy.spatial import cKDTree  # (the planner's only use of scipy: not at import)

    pairs = cKDTree(points).query_pairs(inner + 1.0, output_type="ndarray")
    flat = np.unique(pairs.min(axis=1) * n + pairs.max(axis=1))
    return flat // n, flat % n
