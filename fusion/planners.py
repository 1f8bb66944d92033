"""Waypoint planners: choose every UAV's next heading under the same constraints.

Constraints (paper eq. 12-13), shared by all planners:
- speed: every UAV flies exactly ``step_m = v T`` per period;
- turn: the new heading lies within ``+-max_turn`` of the previous one;
- distance: ``r_min <= |u_i - u_j| <= r_max`` between the next waypoints of every pair.
When no heading set meets the distance constraints, the planner returns the set with the least
total violation ``sum(max(0, r_min - d) + max(0, d - r_max))`` over pairs, and among those
the best-scoring one: speed and turn limits are never relaxed. Second to real violations,
planners avoid a safety margin inside the limits (``selection_violation``) so that they do not
fly into a corner from which no heading set complies.

Planners:
- ``fim``: the paper's eq. 16-17, maximise det(J + sum_j g_j g_j^T / sigma^2) over all
  headings jointly, J the prior information (the estimator's P^-1), g_j the RSS Jacobian at the
  next waypoint evaluated at the current estimate. Joint coarse grid start (N <= 3; the full
  1-degree joint grid when the distance limits bind), coordinate ascent on a 1-degree grid,
  then a local refinement to 0.001 degree. For N > 3 the least-violating set is the one
  coordinate descent reaches, not a proven optimum.
- ``exhaustive``: the same objective on the full joint heading grid (reference, N <= 3).
- ``straight``: fly at the estimate (turn-limited); ``circle``: orbit it; ``random``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarm.channel import STREAM_PLANNER
from fusion.fim import det_sym, rank_one_terms, sym_terms

PLANNERS = ("fim", "straight", "circle", "random", "exhaustive")
DEFAULT_PLANNER = "fim"
VIOLATION_TOL = 1e-6  # violations this close count as equal
MULTISTARTS = 3  # extra seeded starts of the coordinate ascent for 3 < N <= MULTISTART_MAX_N
MULTISTART_MAX_N = 30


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
    """Everything a planner sees. Arrays are (N, 2) positions, (N,) headings in radians."""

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


def wrap_angle(a):
    """Angle in (-pi, pi]."""
    return np.mod(np.asarray(a, float) + math.pi, 2.0 * math.pi) - math.pi


def next_positions(positions, headings, step_m):
    """Waypoints reached flying ``step_m`` along ``headings`` (eq. 11, 16a)."""
    h = np.asarray(headings, float)
    return np.asarray(positions, float) + step_m * np.stack([np.cos(h), np.sin(h)], axis=-1)


def pair_violation(d, r_min: float, r_max: float):
    return np.maximum(0.0, r_min - d) + np.maximum(0.0, d - r_max)


HARD_WEIGHT = 1e6  # a metre of real violation outweighs any amount of margin violation


def selection_violation(d, limits: "Limits"):
    """What the planners minimise first: real violation, then intrusion into a safety margin.

    A myopic planner can corner itself: two UAVs converging at r_min + 1 m cannot turn away
    in one 40-degree step. So headings that keep every pair ``margin`` = min(2 v T,
    (r_max - r_min) / 4) inside the limits are preferred to any better-scoring one that does
    not, and a real violation weighs HARD_WEIGHT times more than a margin intrusion.
    """
    margin = min(2.0 * limits.step_m, 0.25 * (limits.r_max_m - limits.r_min_m))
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


def turn_window(headings, max_turn: float, count: int):
    """(..., N, count) candidate headings evenly spanning [h - max_turn, h + max_turn]."""
    offsets = np.linspace(-max_turn, max_turn, count)
    return np.asarray(headings, float)[..., None] + offsets


def pick_least_violating(viol, score):
    """Along the last axis: the best-scoring candidate among the least-violating ones."""
    ok = viol <= np.min(viol, axis=-1, keepdims=True) + VIOLATION_TOL
    return np.argmax(np.where(ok, score, -np.inf), axis=-1)


class _Selector:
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
        lim = self.req.limits
        return np.sum(selection_violation(d, lim), axis=1)

    @staticmethod
    def pick(viol, score) -> int:
        return int(pick_least_violating(viol, score))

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
                k = self.pick(self.violation(j, cpos, pos), score(j, cj, h))
                if k != 0 and cj[k] != h[j]:
                    h[j] = cj[k]
                    pos[j] = cpos[k]
                    changed = True
            if not changed:
                break
        return h


# -- the FIM objective ----------------------------------------------------------------------
class _FimObjective:
    def __init__(self, req: PlanRequest):
        self.req = req
        self.prior = sym_terms(req.prior_information)

    def terms(self, positions, headings):
        """Rank-one information terms at the waypoints reached with ``headings``."""
        req = self.req
        wp = next_positions(positions, headings, req.limits.step_m)
        return rank_one_terms(req.estimate, wp, req.exponent, req.d0_m, req.sigma_db)

    def det(self, headings) -> float:
        t = self.terms(self.req.positions, headings)
        return float(det_sym(self.prior + np.sum(t, axis=0)))



def margin_violation(positions, headings, limits: Limits):
    """``selection_violation`` summed over the pairs of next waypoints: positions (..., N, 2),
    headings (..., N) -> (...)."""
    w = next_positions(positions, headings, limits.step_m)
    n = w.shape[-2]
    if n < 2:
        return np.zeros(w.shape[:-2])
    d = np.linalg.norm(w[..., :, None, :] - w[..., None, :, :], axis=-1)
    iu, ju = np.triu_indices(n, 1)
    return np.sum(selection_violation(d[..., iu, ju], limits), axis=-1)


def _margin_violation(req: PlanRequest, headings) -> float:
    return float(margin_violation(req.positions, headings, req.limits))


def _joint_best(req: PlanRequest, cands, terms=None, scores=None) -> np.ndarray:
    """Exhaustive joint choice over per-UAV candidate headings ``cands`` (N, M), N <= 3.

    The score of a combination is det(prior + sum of ``terms``) (FIM) or the sum of the
    separable per-UAV ``scores``; the least-violating combinations win first, so scores are
    only evaluated where the violation is minimal (often a small part of M^N), each
    information entry as its own contiguous array.
    """
    n, count = cands.shape
    lim = req.limits
    wps = [next_positions(np.broadcast_to(req.positions[j], (count, 2)), cands[j],
                          lim.step_m) for j in range(n)]
    viol = np.zeros((count,) * n)
    for a in range(n):
        for b in range(a + 1, n):
            d = np.linalg.norm(wps[a][:, None, :] - wps[b][None, :, :], axis=-1)
            shape = [1] * n
            shape[a] = count
            shape[b] = count
            viol = viol + selection_violation(d, lim).reshape(shape)
    ok = (viol <= np.min(viol) + VIOLATION_TOL).ravel()
    if np.count_nonzero(ok) * 8 < ok.size:  # few least-violating sets: score only those
        flat = np.flatnonzero(ok)
        per_uav = np.unravel_index(flat, (count,) * n)

        def entry(j, arr):
            return arr[per_uav[j]]
    else:  # most of them: broadcasting beats gathering
        flat = None

        def entry(j, arr):
            shape = [1] * n
            shape[j] = count
            return arr.reshape(shape)

    if terms is not None:
        prior = sym_terms(req.prior_information)
        total = [prior[e] + entry(0, terms[0][:, e]) for e in range(3)]
        for j in range(1, n):
            total = [total[e] + entry(j, terms[j][:, e]) for e in range(3)]
        score = total[0] * total[2] - total[1] * total[1]
    else:
        score = 0.0 + entry(0, scores[0])
        for j in range(1, n):
            score = score + entry(j, scores[j])
    if flat is not None:
        best = flat[int(np.argmax(score))]
    else:
        best = int(np.argmax(np.where(ok, np.broadcast_to(score, viol.shape).ravel(), -np.inf)))
    idx = np.unravel_index(best, (count,) * n)
    return np.array([cands[j][idx[j]] for j in range(n)])


def _joint_grid_best(req: PlanRequest, objective: "_FimObjective", count: int) -> np.ndarray:
    """Joint det-FIM optimum over ``count`` evenly spaced headings per UAV."""
    n = len(req.positions)
    cands = turn_window(req.headings, req.limits.max_turn_rad, count)
    terms = [objective.terms(np.broadcast_to(req.positions[j], (count, 2)), cands[j])
             for j in range(n)]
    return _joint_best(req, cands, terms=terms)


def plan_exhaustive(req: PlanRequest, step_deg: float = 1.0) -> np.ndarray:
    """The det-FIM optimum on the joint grid of headings ``step_deg`` apart (reference)."""
    n = len(req.positions)
    if n > 3:
        raise ValueError("exhaustive planning is limited to N <= 3 UAVs")
    count = int(round(2 * math.degrees(req.limits.max_turn_rad) / step_deg)) + 1
    return _joint_grid_best(req, _FimObjective(req), count)


def plan_fim(req: PlanRequest, grid_count: int = 81, refine: int = 3) -> np.ndarray:
    """Joint det-FIM maximisation (eq. 17) that scales to hundreds of UAVs.

    Start: the joint optimum on a coarse 9-heading grid for N <= 3, else the best of the
    current headings and a greedy sweep. Then coordinate ascent (each UAV in turn takes its
    best heading given the others: det(A + g g^T) is cheap for every candidate) on a
    ``grid_count`` grid, then ``refine`` rounds of local ascent on grids 10x finer each time.
    """
    n = len(req.positions)
    obj = _FimObjective(req)
    phi = req.limits.max_turn_rad
    if n <= 3:
        start = _joint_grid_best(req, obj, 9)
        if _margin_violation(req, start) > 0:
            # Distance limits bind: the least-violating set needs the fine joint grid
            # (rare, and still ~20 ms for N = 3).
            start = plan_exhaustive(req)
    else:
        start = np.array(req.headings, float)
    # N <= 3: sequential coordinate ascent; more: all UAVs improve at once (vectorised).
    ascend = ((lambda c, h0: _sequential_ascent(req, obj, c, h0)) if n <= 3 else
              (lambda c, h0: _parallel_ascent(req, obj, c, h0)))
    grid = turn_window(req.headings, phi, grid_count)
    h = ascend(grid, start)
    if 3 < n <= MULTISTART_MAX_N:
        # Coordinate ascent can stall in a poor local optimum: a few more seeded starts.
        rng = np.random.default_rng([req.seed, STREAM_PLANNER, req.step, 1])
        for _ in range(MULTISTARTS):
            h = _better_of(req, obj, h, ascend(grid, np.asarray(req.headings)
                                               + rng.uniform(-phi, phi, n)))
    return _refine(req, ascend, h, 2 * phi / (grid_count - 1), refine)


def _refine(req: PlanRequest, ascend, h, width: float, rounds: int) -> np.ndarray:
    """``rounds`` of local ascent on 21-heading windows, 10x narrower each round, inside the
    turn window."""
    phi = req.limits.max_turn_rad
    lo = np.asarray(req.headings) - phi
    hi = np.asarray(req.headings) + phi
    for _ in range(rounds):
        local = h[:, None] + np.linspace(-width, width, 21)[None, :]
        h = ascend(np.clip(local, lo[:, None], hi[:, None]), h)
        width /= 10.0
    return h


def _better_of(req: PlanRequest, obj: "_FimObjective", best, cand) -> np.ndarray:
    """The better of two heading sets: less margin violation, then larger det."""
    vb, vc = _margin_violation(req, best), _margin_violation(req, cand)
    if vc < vb - VIOLATION_TOL or (vc <= vb + VIOLATION_TOL and obj.det(cand) > obj.det(best)):
        return cand
    return best


def plan_fim_reference(req: PlanRequest, starts: int = 8, seed: int = 0) -> np.ndarray:
    """Slow reference for large N: sequential coordinate ascent from several random starts
    (plus ``plan_fim``'s answer), best det wins. Used by the benchmark, not by missions."""
    obj = _FimObjective(req)
    phi = req.limits.max_turn_rad
    rng = np.random.default_rng(seed)

    def ascend(c, h0):
        return _sequential_ascent(req, obj, c, h0)

    best = plan_fim(req)
    grid = turn_window(req.headings, phi, 81)
    for _ in range(starts):
        h0 = np.asarray(req.headings) + rng.uniform(-phi, phi, len(req.headings))
        best = _better_of(req, obj, best, _refine(req, ascend, ascend(grid, h0), 2 * phi / 80, 3))
    return best


def _candidates(req: PlanRequest, cands, headings):
    """Candidate headings with the incumbent as column 0, their waypoints and FIM terms:
    (n, m), (n, m, 2), (n, m, 3)."""
    C = np.concatenate([np.asarray(headings, float)[:, None], cands], axis=1)
    P = next_positions(req.positions[:, None, :], C, req.limits.step_m)
    T = rank_one_terms(req.estimate, P, req.exponent, req.d0_m, req.sigma_db)
    return C, P, T


def _sequential_ascent(req: PlanRequest, obj: "_FimObjective", cands, headings,
                       sweeps: int = 50) -> np.ndarray:
    """Coordinate ascent, one UAV at a time, on the det-FIM objective.

    The same choice rule as ``_Selector.ascend`` (least violation, then largest det, the
    incumbent winning ties), with every candidate's position and information term computed
    once per call instead of once per coordinate update.
    """
    lim = req.limits
    n = len(headings)
    ar = np.arange(n)
    C, P, T = _candidates(req, cands, headings)
    idx = np.zeros(n, dtype=int)
    for _ in range(sweeps):
        changed = False
        for j in range(n):
            chosen = T[ar, idx]
            base = obj.prior + np.sum(np.delete(chosen, j, axis=0), axis=0)
            score = det_sym(base[None, :] + T[j])
            if n > 1:
                others = np.delete(P[ar, idx], j, axis=0)
                d = np.hypot(P[j][:, None, 0] - others[None, :, 0],
                             P[j][:, None, 1] - others[None, :, 1])
                viol = np.sum(selection_violation(d, lim), axis=1)
            else:
                viol = np.zeros(len(score))
            k = _Selector.pick(viol, score)
            i = idx[j]
            if k != i and (viol[k] < viol[i] - VIOLATION_TOL or
                           (viol[k] <= viol[i] + VIOLATION_TOL and score[k] > score[i])):
                idx[j] = k
                changed = True
        if not changed:
            break
    return C[ar, idx]


def _parallel_ascent(req: PlanRequest, obj: "_FimObjective", cands, headings,
                     rounds: int = 200) -> np.ndarray:
    """Coordinate ascent where every UAV moves at once, for large swarms.

    Each round, every UAV finds its best candidate given the others (one det per candidate:
    (N, M) in a few array operations). If moving all improvers together improves the joint
    objective (violation first, then det) they all move; otherwise the best half, quarter, ...
    down to the single best improver, whose move alone is an exact improvement. Only pairs
    that can come near a distance limit within one step are checked for violations.
    """
    lim = req.limits
    n = len(headings)
    ar = np.arange(n)
    C, P, T = _candidates(req, cands, headings)
    idx = np.zeros(n, dtype=int)
    # A pair's distance over all candidate choices stays within its incumbents' distance
    # +- both UAVs' largest candidate displacement: pairs that cannot reach a limit (or its
    # margin) are left out. Narrow refinement windows leave very few.
    inc = P[:, 0, :]
    d_inc = np.linalg.norm(inc[:, None, :] - inc[None, :, :], axis=-1)
    disp = np.max(np.linalg.norm(P - inc[:, None, :], axis=-1), axis=1)
    margin = min(2.0 * lim.step_m, 0.25 * (lim.r_max_m - lim.r_min_m))
    iu, ju = np.triu_indices(n, 1)
    dn = d_inc[iu, ju]
    reach = disp[iu] + disp[ju] + 1e-6
    near = (dn - reach < lim.r_min_m + margin) | (dn + reach > lim.r_max_m - margin)
    pa, pb = iu[near], ju[near]

    Px, Py = np.ascontiguousarray(P[..., 0]), np.ascontiguousarray(P[..., 1])
    Txx, Txy, Tyy = (np.ascontiguousarray(T[..., e]) for e in range(3))
    m = C.shape[1]
    flat_a = (pa[:, None] * m + np.arange(m)[None, :]).ravel()
    flat_b = (pb[:, None] * m + np.arange(m)[None, :]).ravel()

    rows = {}  # per near pair: a's candidates vs b's chosen waypoint ("a"), and vice versa

    incidence = {}  # side -> near pairs ordered by that end's UAV, and where each UAV's start
    for side, ends in (("a", pa), ("b", pb)):
        order = np.argsort(ends, kind="stable")
        incidence[side] = order, np.searchsorted(ends[order], np.arange(n + 1))

    def pairs_of(side, moved):
        """Indices of the near pairs whose ``side`` end is one of ``moved``."""
        order, bounds = incidence[side]
        return np.concatenate([order[bounds[u]:bounds[u + 1]] for u in moved])

    def violations(choice, moved=None):
        """(n, m) violation of every candidate given the others' ``choice``; ``moved``: the
        UAVs whose choice changed since the last call (only their pairs' rows change)."""
        if not len(pa):
            return np.zeros(C.shape)
        cx, cy = Px[ar, choice], Py[ar, choice]
        if moved is None or not rows:
            ra = rb = slice(None)
            rows["a"], rows["b"] = np.empty((len(pa), m)), np.empty((len(pa), m))
        else:
            ra, rb = pairs_of("b", moved), pairs_of("a", moved)
        rows["a"][ra] = selection_violation(np.hypot(Px[pa[ra]] - cx[pb[ra]][:, None],
                                                     Py[pa[ra]] - cy[pb[ra]][:, None]), lim)
        rows["b"][rb] = selection_violation(np.hypot(Px[pb[rb]] - cx[pa[rb]][:, None],
                                                     Py[pb[rb]] - cy[pa[rb]][:, None]), lim)
        # bincount is the fast scatter-add: one UAV is in many pairs
        V = np.bincount(flat_a, rows["a"].ravel(), minlength=n * m)
        V += np.bincount(flat_b, rows["b"].ravel(), minlength=n * m)
        return V.reshape(n, m)

    def joint(choice):
        cx, cy = Px[ar, choice], Py[ar, choice]
        v = float(np.sum(selection_violation(np.hypot(cx[pa] - cx[pb], cy[pa] - cy[pb]),
                                             lim))) if len(pa) else 0.0
        return v, float(det_sym(obj.prior + np.sum(T[ar, choice], axis=0)))

    cur_v, cur_d = joint(idx)
    moved = None
    for _ in range(rounds):
        chosen = T[ar, idx]
        S = obj.prior + np.sum(chosen, axis=0)
        others = S[None, :] - chosen  # each UAV's det with the others' terms fixed
        sxy = others[:, 1, None] + Txy
        scores = (others[:, 0, None] + Txx) * (others[:, 2, None] + Tyy) - sxy * sxy
        V = violations(idx, moved)
        ok = V <= V.min(axis=1, keepdims=True) + VIOLATION_TOL
        best = np.argmax(np.where(ok, scores, -np.inf), axis=1)
        vb, vi = V[ar, best], V[ar, idx]
        sb, si = scores[ar, best], scores[ar, idx]
        improve = (vb < vi - VIOLATION_TOL) | ((vb <= vi + VIOLATION_TOL) & (sb > si))
        if not improve.any():
            break
        # Move the k best improvers together, halving k until the joint objective improves;
        # k = 1 always does (an exact single-UAV improvement).
        gain = (vi - vb) * HARD_WEIGHT + (sb - si)
        order = np.argsort(-np.where(improve, gain, -np.inf), kind="stable")
        k = int(improve.sum())
        while k >= 1:
            trial = idx.copy()
            trial[order[:k]] = best[order[:k]]
            tv, td = joint(trial)
            if k == 1 or tv < cur_v - VIOLATION_TOL or (tv <= cur_v + VIOLATION_TOL and
                                                        td > cur_d):
                moved = order[:k][trial[order[:k]] != idx[order[:k]]]
                idx, cur_v, cur_d = trial, tv, td
                break
            k //= 2
    return C[ar, idx]


def _target_planner(req: PlanRequest, desired) -> np.ndarray:
    """Headings closest to ``desired`` within the turn window, repaired for distances."""
    phi = req.limits.max_turn_rad
    prev = np.asarray(req.headings, float)
    delta = np.clip(wrap_angle(np.asarray(desired, float) - prev), -phi, phi)
    want = prev + delta
    cands = np.concatenate([turn_window(prev, phi, 81), want[:, None]], axis=1)

    def score(j, cand, _h):
        return -np.abs(cand - want[j])

    h = _Selector(req).ascend(cands, want, score)
    if len(h) <= 3 and _margin_violation(req, h) > 0:
        h = _joint_best(req, cands, scores=[-np.abs(cands[j] - want[j]) for j in range(len(h))])
    return h


def _bearing_to_estimate(req: PlanRequest):
    d = np.asarray(req.estimate)[None, :] - np.asarray(req.positions)
    return np.arctan2(d[:, 1], d[:, 0]), np.linalg.norm(d, axis=1)


def plan_straight(req: PlanRequest) -> np.ndarray:
    bearing, _ = _bearing_to_estimate(req)
    return _target_planner(req, bearing)


def plan_circle(req: PlanRequest, radius_m: float | None = None) -> np.ndarray:
    """Orbit the estimate counter-clockwise at ``radius_m`` (default: 2 steps, >= 1 km).

    Guidance: heading = bearing + pi/2 * min(R / r, 2): straight in from far away,
    tangent on the orbit, straight out when much closer than R.
    """
    radius = radius_m or max(1000.0, 2.0 * req.limits.step_m)
    bearing, r = _bearing_to_estimate(req)
    turn = 0.5 * math.pi * np.minimum(radius / np.maximum(r, 1e-9), 2.0)
    return _target_planner(req, bearing + turn)


def plan_random(req: PlanRequest) -> np.ndarray:
    ids = req.ids or tuple(range(1, len(req.positions) + 1))
    phi = req.limits.max_turn_rad
    offsets = np.array([np.random.default_rng([req.seed, STREAM_PLANNER, req.step, j])
                        .uniform(-phi, phi) for j in ids])
    return _target_planner(req, np.asarray(req.headings, float) + offsets)


_PLANNERS = {
    "fim": plan_fim,
    "straight": plan_straight,
    "circle": plan_circle,
    "random": plan_random,
    "exhaustive": plan_exhaustive,
}


def get_planner(name: str):
    try:
        return _PLANNERS[name]
    except KeyError:
        raise ValueError(f"unknown planner {name!r} (choose from {', '.join(PLANNERS)})") from None
