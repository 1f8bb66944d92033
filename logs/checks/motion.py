"""Invariants of the flown paths: speed and turn limits, and the distance between UAVs.

The distance check exempts a UAV that was not flying a plan (it loitered, its command was
clipped, or it just (re)joined) and a step the fusion called infeasible; each such claim is
checked against the recording first, so a false one is a violation, not an exemption.
"""

from __future__ import annotations

import math
from collections import defaultdict

from logs.checks.base import invariant
from swarm.kernel.events import detail_of

SPEED_TOLERANCE = 1.01  # as the fusion's gate: a UAV may not move faster than v T (+1 %)
POSITION_TOL_M = 1e-3  # as the UAV's kinematics: a feasible waypoint is on its heading's step


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


@invariant("speed_turn")
def speed_turn(view, res) -> None:
    """Between consecutive samples of each UAV of the swarm (``own_samples``), distance
    and turn within the limits."""
    u = view.scenario.uavs
    step_m, max_turn = u.step_m, math.radians(u.max_turn_deg)
    own, left_out = own_samples(view)
    by_uav: dict[int, dict[int, object]] = defaultdict(dict)
    for (j, k), s in own.items():
        by_uav[j][k] = s
    pairs = 0
    for j, per_step in by_uav.items():
        steps = sorted(per_step)
        for a, b in zip(steps, steps[1:]):
            s0, s1, n = per_step[a], per_step[b], b - a
            pairs += 1
            key = view.keys.rss(j)
            d = math.dist(s0.position, s1.position)
            if d > SPEED_TOLERANCE * step_m * n + 1.0:
                res.fail(b, key, s1.seq, f"uav {j} moved {d:.1f} m from step {a} to {b}, more "
                                         f"than {step_m * n:.1f} m")
            turn = abs(_wrap(s1.heading - s0.heading))
            if turn > min(max_turn * n, math.pi) + 1e-6:
                res.fail(b, key, s1.seq, f"uav {j} turned {math.degrees(turn):.2f} deg from "
                         f"step {a} to {b}, more than {math.degrees(max_turn) * n:.1f}")
    res.detail = f"{pairs} consecutive sample pairs" + (
        f" ({left_out} samples of no UAV of the swarm, or unfused on forged keys, left out)"
        if left_out else "")


def own_samples(view) -> tuple[dict[tuple[int, int], object], int]:
    """(uav, step) -> the sample that is the UAV's at that step, and how many were left out.
    Of a step's samples on a UAV's key the one an estimate fused is its own; on a key the
    schedule forged samples on, an unfused one is taken for a forgery (by content it cannot
    be told apart: that is what --secure is for); an id that is not one of the swarm's UAVs
    (never a member, beyond its count) flies no path of the swarm."""
    fused = {(r.uav_id, r.seq) for e in view.ests.values() for r in e.fused}
    swarm = set(range(1, view.scenario.uavs.count + 1)) | {
        j for e in view.ests.values() for j in e.members}
    out, left_out = {}, 0
    for s in view.samples.values():
        mine = (s.uav_id, s.seq) in fused
        if s.uav_id not in swarm or (s.uav_id in view.injected_uavs and not mine):
            left_out += 1
        elif mine:
            out[(s.uav_id, s.step)] = s  # the UAV's own, beside anything else on its key
        else:
            out.setdefault((s.uav_id, s.step), s)
    return out, left_out


def _feasible(prev, wp, step_m: float, max_turn: float) -> bool:
    """Whether a UAV at ``prev`` can fly to waypoint ``wp`` in one step (agents.kinematics)."""
    reach = (prev.position[0] + step_m * math.cos(wp.heading),
             prev.position[1] + step_m * math.sin(wp.heading))
    off = math.hypot(reach[0] - wp.waypoint[0], reach[1] - wp.waypoint[1])
    return abs(_wrap(wp.heading - prev.heading)) <= max_turn * (1 + 1e-9) and \
        off <= POSITION_TOL_M


def _loitered(prev, mine, step_m: float, max_turn: float) -> bool:
    """Whether ``mine`` is where loitering from ``prev`` lands (agents.kinematics.loiter)."""
    heading = prev.heading + max_turn
    reach = (prev.position[0] + step_m * math.cos(heading),
             prev.position[1] + step_m * math.sin(heading))
    return math.dist(reach, mine.position) <= POSITION_TOL_M and \
        abs(_wrap(mine.heading - heading)) <= 1e-9


def _claims(view, res) -> set[tuple[int, int]]:
    """(uav, step) of every loiter and clip claim the recording bears out: a loiterer is
    where loitering puts it, a clipped command is one the UAV could not fly. A claim the
    recording contradicts is a violation, not an exemption."""
    u = view.scenario.uavs
    step_m, max_turn = u.step_m, math.radians(u.max_turn_deg)
    at, wps = own_samples(view)[0], view.history.waypoints()
    out = set()
    for e in view.history.of_kind("event"):
        ev = e.msg
        if ev.kind not in ("loiter", "clip") or not ev.sender.startswith("uav/") or \
                not ev.sender[4:].isdigit() or (d := detail_of(ev)) is None:
            continue
        k = d.for_step
        j = int(ev.sender[4:])
        prev, mine, wp = at.get((j, k - 1)), at.get((j, k)), wps.get((k, j))
        if prev is None or mine is None:
            true = True  # a (re)join, or a sample never sent: nothing to hold it against
        elif ev.kind == "loiter":
            true = _loitered(prev, mine, step_m, max_turn)
        elif wp is None:
            true = not view.whole
        else:
            true = not _feasible(prev, wp, step_m, max_turn)
        if true:
            out.add((j, k))
        else:
            said = "loitered" if ev.kind == "loiter" else "had its command clipped"
            res.fail(k, e.topic, ev.seq, f"uav {j} says it {said} at step {k}, but the "
                     "recording shows otherwise (its path, or a feasible command)")
    return out


def _unplanned(view, res) -> set[tuple[int, int]]:
    """(uav, step) where a UAV was not where a plan put it: a claim the recording bears out,
    or its first sample (a start, a restart, a rejoin after a gap)."""
    out = _claims(view, res)
    steps_of = defaultdict(set)
    for j, k in own_samples(view)[0]:
        steps_of[j].add(k)
    for j, steps in steps_of.items():
        out |= {(j, k) for k in steps if k - 1 not in steps}
    return out


def _infeasible_steps(view, res) -> set[int]:
    """Steps the fusion said no heading set could keep in limits, where the recorded
    waypoints show exactly the pairs it named outside them."""
    u = view.scenario.uavs
    wps = view.history.waypoints()
    out = set()
    for e in view.history.of_kind("event"):
        ev = e.msg
        if ev.kind != "infeasible" or ev.sender != "fusion" or (d := detail_of(ev)) is None:
            continue
        k = d.for_step
        named = {(int(p[0]), int(p[1])) for p in d.pairs if len(p) >= 2}
        mine = {j: w for (s, j), w in wps.items() if s == k}
        ids = sorted(mine)
        outside = {(a, b) for x, a in enumerate(ids) for b in ids[x + 1:]
                   if not u.r_min_m - 1e-6 <= math.dist(mine[a].waypoint, mine[b].waypoint)
                   <= u.r_max_m + 1e-6}
        if named and named <= outside:
            out.add(k)
        else:
            res.fail(k, e.topic, ev.seq, f"the fusion says step {k}'s waypoints break a "
                     "distance limit, but the recorded waypoints do not show the pairs it names")
    return out


@invariant("distance")
def distance(view, res) -> None:
    """Every pair of UAVs keeps r_min and r_max at every step (exemptions checked first)."""
    u = view.scenario.uavs
    infeasible, unplanned = _infeasible_steps(view, res), _unplanned(view, res)
    checked = 0
    for k, e in view.ests.items():
        if k in infeasible:
            continue
        pos = {r.uav_id: view.samples[(r.uav_id, r.seq)] for r in e.fused
               if (r.uav_id, r.seq) in view.samples}
        ids = [i for i in sorted(pos) if (i, k) not in unplanned]
        checked += len(ids) * (len(ids) - 1) // 2
        for i, j in near_limits([pos[i].position for i in ids], u.r_min_m, u.r_max_m):
            i, j = ids[i], ids[j]
            d = math.dist(pos[i].position, pos[j].position)  # (the verdict's own distance)
            if d < u.r_min_m - 1e-6 or d > u.r_max_m + 1e-6:
                res.fail(k, view.keys.rss(j), pos[j].seq,
                         f"uavs {i} and {j} are {d:.1f} m apart at step {k}, outside "
                         f"[{u.r_min_m:g}, {u.r_max_m:g}] m")
    res.detail = f"{checked} pairs of planned positions"


def near_limits(points, lo: float, hi: float, rows: int = 256):
    """The pairs (a, b), a < b, in that order, of ``points`` whose distance is outside
    [lo, hi] or within a millimetre of it: every pair that may break a limit, found with
    numpy a block of rows at a time (a thousand UAVs over 30 steps were 14 million pairs
    one by one in Python: minutes); the caller decides each with math.dist."""
    import numpy as np

    p = np.asarray(points, dtype=float).reshape(-1, 2)
    for start in range(0, max(len(p) - 1, 0), rows):
        block = p[start:start + rows]
        d = np.sqrt(((block[:, None, :] - p[None, :, :]) ** 2).sum(-1))
        a, b = np.nonzero((d < lo + 1e-3) | (d > hi - 1e-3))
        a = a + start
        keep = b > a
        yield from zip(a[keep].tolist(), b[keep].tolist())


@invariant("flew_waypoint")
def flew_waypoint(view, res) -> None:
    """A UAV flew the feasible waypoint it was given: its sample of step k is where the
    waypoint for k put it, when that waypoint was feasible from its pose of step k - 1 (a
    loiter or clip claim the recording bears out, a (re)join, a step without a sample are
    exempt: ``_unplanned``). With several waypoints for one step (a resumed fusion, a new
    leader), the UAV may fly any of those of the highest term."""
    u = view.scenario.uavs
    step_m, max_turn = u.step_m, math.radians(u.max_turn_deg)
    own, _ = own_samples(view)
    given: dict[tuple[int, int], list] = defaultdict(list)
    for e in view.history.of_kind("waypoint"):
        given[(e.msg.step, e.msg.uav_id)].append(e.msg)
    exempt = _unplanned(view, _Quiet())
    checked = _started_where_told(view, own, res)
    for (j, k), mine in sorted(own.items()):
        prev, wps = own.get((j, k - 1)), given.get((k, j))
        if prev is None or not wps or (j, k) in exempt:
            continue
        top = max(w.term for w in wps)
        feasible = [w for w in wps if w.term == top and _feasible(prev, w, step_m, max_turn)]
        if not feasible:
            continue
        checked += 1
        off = min(math.dist(w.waypoint, mine.position) for w in feasible)
        if off > POSITION_TOL_M:
            res.fail(k, view.keys.rss(j), mine.seq,
                     f"uav {j} was given a feasible waypoint for step {k} and measured "
                     f"{off:.1f} m from it")
    res.detail = f"{checked} feasible waypoints, each flown"


def _started_where_told(view, own: dict, res) -> int:
    """Step 1 is measured at the start pose, without flying: the scenario's start of that
    UAV, or the position its first join event says (a UAV started elsewhere on purpose)."""
    from swarm.kernel.scenario import start_position

    said = {}
    for e in view.history.of_kind("event"):
        ev = e.msg
        if ev.kind != "join" or not ev.sender.startswith("uav/") or not ev.sender[4:].isdigit():
            continue
        pos = getattr(detail_of(ev), "position", None)
        if pos is not None and len(pos) == 2:
            said.setdefault(int(ev.sender[4:]), tuple(pos))
    checked = 0
    for (j, k), mine in sorted(own.items()):
        if k != 1:
            continue
        checked += 1
        start = said.get(j) or start_position(view.scenario, j)
        off = math.dist(start, mine.position)
        if off > POSITION_TOL_M:
            res.fail(1, view.keys.rss(j), mine.seq,
                     f"uav {j} measured step 1 {off:.1f} m from its start pose (step 1 is "
                     "measured where the UAV starts)")
    return checked


class _Quiet:
    """A result that keeps nothing: ``distance`` reports false claims, this check does not
    report them twice."""

    def fail(self, *args) -> None:
        pass


@invariant("commanded_feasible")
def commanded_feasible(view, res) -> None:
    """The fusion commands only what a UAV can fly: the waypoint it gives UAV j for step
    k + 1 is one step (speed x period) from j's fused sample of step k, along a heading
    within the turn limit of j's heading there. (A UAV clips an infeasible command and flies
    within its limits anyway: this holds the planner to them.)"""
    u = view.scenario.uavs
    step_m, max_turn = u.step_m, math.radians(u.max_turn_deg)
    checked = 0
    wps = view.history.waypoints()  # (once: each call reads every entry of the history)
    for k, e in view.ests.items():
        for ref in e.fused:
            s = view.samples.get((ref.uav_id, ref.seq))
            wp = wps.get((k + 1, ref.uav_id)) if s is not None else None
            if wp is None:
                continue
            checked += 1
            if not _feasible(s, wp, step_m, max_turn):
                turn = abs(_wrap(wp.heading - s.heading))
                reach = math.dist(s.position, wp.waypoint)
                res.fail(k + 1, view.keys.waypoint(ref.uav_id), wp.seq,
                         f"the waypoint for uav {ref.uav_id} at step {k + 1} cannot be flown "
                         f"from its step-{k} pose: {reach:.1f} m away (a step is "
                         f"{step_m:.1f} m), a {math.degrees(turn):.1f} deg turn (at most "
                         f"{u.max_turn_deg:g})")
    res.detail = f"{checked} commanded waypoints, each flyable"
