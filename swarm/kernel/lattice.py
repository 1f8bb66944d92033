"""Where the UAVs past a scenario's listed starts start: a lattice the distance limits hold.

A step of flight each is the margin at both ends: every pair at least r_min + 2 v T + 100 m
apart (two UAVs flying one step straight at each other stay 100 m outside r_min), and the
whole swarm's largest pairwise distance at most r_max - (2 v T + 100 m) (two flying straight
apart stay 100 m inside r_max). So no heading of any UAV can break a limit in the first step.

The lattice: k UAVs past the listed starts, ``lattice_columns`` to a row (unset:
ceil(sqrt(k)), a near-square block), rows towards +y; spacing max(1000 m, r_min + 2 v T +
100 m), shrunk towards r_min + 2 v T + 100 m when the 1000 m alone makes the swarm too wide;
its first column one spacing east of the easternmost listed start (so no lattice UAV comes
closer than a spacing to one), its rows centred on the listed starts' mid-height (on the
search area's centre when no start is listed). ``problem`` says, in one line naming the
field, why no such lattice fits and what to set.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

PREFERRED_SPACING_M = 1000.0
CLEARANCE_M = 100.0  # left between two UAVs after a step straight at (or away from) each other


class Lattice(NamedTuple):
    """The first lattice point (x0, y0), the spacing, the points to a row."""

    x0: float
    y0: float
    spacing: float
    columns: int

    def point(self, i: int) -> tuple[float, float]:
        """The i-th point (0-based), row by row."""
        return (self.x0 + self.spacing * (i % self.columns),
                self.y0 + self.spacing * (i // self.columns))


def margin(uavs) -> float:
    """What a step of flight each needs between two UAVs: 2 v T + 100 m."""
    return 2.0 * uavs.step_m + CLEARANCE_M


def spacing_range(uavs) -> tuple[float, float]:
    """(the least spacing, the preferred one): r_min + 2 v T + 100 m and at least 1000 m."""
    least = uavs.r_min_m + margin(uavs)
    return least, max(PREFERRED_SPACING_M, least)


def columns(uavs, k: int, cols: int | None = None) -> int:
    """Points to a row for k UAVs: ``cols`` (None: ``lattice_columns``; 0 or unset:
    ceil(sqrt(k))), at most k."""
    cols = uavs.lattice_columns if cols is None else cols
    return max(1, min(cols or math.isqrt(k - 1) + 1, k))


def laid(uavs, k: int, spacing: float, center=(0.0, 0.0), cols: int | None = None) -> Lattice:
    """The lattice of k UAVs at ``spacing``, beside the listed starts (or on ``center``)."""
    c = columns(uavs, k, cols)
    rows = -(-k // c)
    if uavs.starts_m:
        ys = [p[1] for p in uavs.starts_m]
        x0 = max(p[0] for p in uavs.starts_m) + spacing
        mid = 0.5 * (min(ys) + max(ys))
    else:
        x0, mid = center[0] - 0.5 * (c - 1) * spacing, center[1]
    return Lattice(x0, mid - 0.5 * (rows - 1) * spacing, spacing, c)


def span(uavs, k: int, spacing: float, cols: int | None = None) -> float:
    """The largest distance between two UAVs of the swarm (listed starts and the lattice):
    between two of the listed starts and the lattice's corners (its hull's vertices)."""
    lat = laid(uavs, k, spacing, cols=cols)
    last = k - 1
    corners = {0, lat.columns - 1, last - last % lat.columns, last}
    if last >= lat.columns:  # the last full row's end
        corners.add(last - last % lat.columns - 1)
    pts = [tuple(map(float, p)) for p in uavs.starts_m] + [lat.point(i) for i in corners]
    return max((math.dist(a, b) for a in pts for b in pts), default=0.0)


@lru_cache(maxsize=256)
def spacing_for(uavs, k: int, cols: int | None = None) -> tuple[float, bool]:
    """(spacing, fits): the preferred spacing if the swarm fits r_max with it, else the
    largest between the least and the preferred that fits, else the least (not fitting)."""
    least, best = spacing_range(uavs)
    room = uavs.r_max_m - margin(uavs)
    if span(uavs, k, best, cols) <= room:
        return best, True
    if span(uavs, k, least, cols) > room:
        return least, False
    lo, hi = least, best  # the span grows with the spacing
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if span(uavs, k, mid, cols) <= room else (lo, mid)
    return lo, True


def start(uavs, uav_id: int, center=(0.0, 0.0)) -> tuple[float, float]:
    """Start of UAV ``uav_id`` past the listed starts: its lattice point, the lattice laid
    for ``count`` UAVs (for a larger id, which joins later, for that many)."""
    n_listed = len(uavs.starts_m)
    k = max(uavs.count, uav_id) - n_listed
    spacing, _ = spacing_for(uavs, k)
    return laid(uavs, k, spacing, center).point(uav_id - n_listed - 1)


def least_r_max(uavs, cols: int | None = None) -> float:
    """The least r_max (to 100 m) the UAVs past the listed starts fit in, at the least
    spacing, ``cols`` to a lattice row (None: the scenario's, 0: near-square)."""
    k = uavs.count - len(uavs.starts_m)
    least, _ = spacing_range(uavs)
    return math.ceil((span(uavs, k, least, cols) + margin(uavs)) / 100.0) * 100.0


def problem(uavs) -> str | None:
    """Why no lattice of the UAVs past the listed starts fits the limits, in one line naming
    the field to change and the value it needs; None when one does (or none is needed)."""
    k = uavs.count - len(uavs.starts_m)
    if k <= 0 or spacing_for(uavs, k)[1]:
        return None
    least, _ = spacing_range(uavs)
    wide = span(uavs, k, least)
    need = least_r_max(uavs)
    swarm = (f"at least {least:.0f} m apart (r_min_m + 2 v T + 100 m), {columns(uavs, k)} "
             f"to a lattice row, they span {wide / 1000:.1f} km, plus {margin(uavs):.0f} m "
             f"for a step apart (2 v T + 100 m)")
    if uavs.lattice_columns and spacing_for(uavs, k, 0)[1]:
        return (f"lattice_columns = {uavs.lattice_columns} makes {uavs.count} UAVs too wide "
                f"for r_max_m = {uavs.r_max_m:g} m: {swarm}; leave lattice_columns out (a "
                f"near-square lattice fits) or set r_max_m to at least {need:.0f}")
    return (f"r_max_m = {uavs.r_max_m:g} m is too small for {uavs.count} UAVs: {swarm}; set "
            f"r_max_m to at least {need:.0f} (or fewer UAVs)")
