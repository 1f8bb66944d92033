"""What a mission needs of this machine's memory, and what it has: for refusing up front a
job it cannot hold (``swarm.commands.options.check_resources``) and for the scale bench's
largest swarm."""

from __future__ import annotations

import math

from swarm.kernel.lattice import span, spacing_for

# What a mission needs, measured on this code (``swarm sim --uavs N --steps 2`` peak RSS:
# 250 MB, 435 MB, 770 MB, 1.24 GB at N = 1000 to 4000 on the bench's scale lattices, 365 MB
# at N = 10 000 on tests/data/wide-swarm.toml): ~200 MB, ~21 kB a UAV, and ~130 B a pair of
# UAVs once the swarm can span nearly r_max (the planner then screens every pair against
# r_max; otherwise a k-d tree finds the few near pairs), each rounded up; a UAV process ~25 MB
# (proportional share).
BASE_BYTES = 200e6
FUSION_BYTES_PER_UAV = 21e3
PLANNER_BYTES_PER_PAIR = 150
RESULT_BYTES_PER_RUN_STEP = 120
UAV_PROCESS_BYTES = 30e6
MEMORY_SHARE = 0.8  # of what is available: a job asking more is refused, not swapped or killed
# forked from a zygote, pages shared: 6.0-6.4 MB PSS (bench --only scale), and what PSS leaves
# out (its page tables, the kernel's side of its sockets)
FORKED_UAV_BYTES = 8e6


def available_memory() -> float:
    """Bytes this machine can give a new job now (MemAvailable), or inf if unknown."""
    try:
        for line in open("/proc/meminfo"):
            if line.startswith("MemAvailable:"):
                return float(line.split()[1]) * 1024
    except OSError:
        pass
    return math.inf


def may_span_r_max(scenario) -> bool:
    """Whether the swarm can come to span r_max less the planner's margins (a step's flight
    each side, 4 v T) over the mission: its start's span, each UAV a step further apart a step
    at most."""
    uavs = scenario.uavs
    k = uavs.count - len(uavs.starts_m)
    if k > 0:
        wide = span(uavs, k, spacing_for(uavs, k)[0])
    else:  # (the listed starts' bounding box: an upper bound, without n^2 distances)
        xs, ys = zip(*uavs.starts_m[:uavs.count])
        wide = math.hypot(max(xs) - min(xs), max(ys) - min(ys))
    return wide + 2.0 * uavs.step_m * (scenario.run.steps + 2) > uavs.r_max_m


def memory_needed(scenario, runs: int = 1, uav_processes: str = "") -> float:
    """Bytes a mission needs at most (the measurements above): the fusion and its planner,
    the results of ``runs`` runs, and a process per UAV ("exec" or "fork": how each starts;
    "": none, a ``swarm sim``)."""
    n = scenario.uavs.count
    pairs = n * (n - 1) // 2 if may_span_r_max(scenario) else 0
    need = (BASE_BYTES + FUSION_BYTES_PER_UAV * n + PLANNER_BYTES_PER_PAIR * pairs
            + RESULT_BYTES_PER_RUN_STEP * runs * scenario.run.steps)
    if uav_processes:
        need += (FORKED_UAV_BYTES if uav_processes == "fork" else UAV_PROCESS_BYTES) * n
    return need
