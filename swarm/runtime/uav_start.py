"""How a mission brings its UAVs up: forked from the zygote or spawned, at most UAV_WAVE
starting at a time (the next one started as soon as one is seen alive); a UAV (or the
zygote) that dies on the way ends the start."""

from __future__ import annotations

import time
from typing import Callable

from swarm.kernel.errors import SwarmError

UAV_WAVE = 100  # UAVs starting at once (started, not yet seen alive)


def start_uavs(count: int, *, spawn: Callable, uav_args: Callable[[int], list[str]], launcher,
               watch, supervisor, log_path, fork: bool) -> None:
    """UAVs 1..``count`` (``spawn(name, *uav_args(j))``), at most UAV_WAVE starting at once,
    so that a UAV that cannot start (no router, a port, memory) ends the start with its own
    error line at once, not after hundreds more were started behind it. A window, not
    waves: a wave waited for its slowest UAV before the next began (at N = 1000 the
    machine was half idle while the UAVs came up)."""
    if fork:
        launcher.start_zygote()

    def check_starting() -> None:
        """While UAVs come up: a core child's death, or a UAV's (or the zygote's), ends it."""
        supervisor.check_fatal()
        for c in launcher.died():
            if c.name.startswith("uav-") or c.name == "zygote":
                raise SwarmError(f"{c.name} exited with code {c.proc.returncode} before it "
                                 f"was up: {supervisor.child_error(c.name.split('-')[0])}")

    starting: dict[str, float] = {}  # started, not yet seen alive: when each was started
    watch.check = check_starting
    try:
        for j in range(1, count + 1):
            watch.wait_started(starting, UAV_WAVE - 1, START_S, log_path)
            spawn(f"uav-{j}", *uav_args(j))
            starting[f"uav/{j}"] = time.monotonic()
        watch.wait_started(starting, 0, START_S, log_path)
    finally:
        watch.check = supervisor.check_fatal


START_S = 30.0 + 0.5 * UAV_WAVE  # a UAV not alive this long after it was started: an error
