"""How a mission brings its UAVs up: forked from the zygote or spawned, in waves, each wave
seen alive before the next; a UAV (or the zygote) that dies on the way ends the start."""

from __future__ import annotations

from typing import Callable

from swarm.kernel.errors import SwarmError

UAV_WAVE = 100  # UAVs started at once


def start_uavs(count: int, *, spawn: Callable, uav_args: Callable[[int], list[str]], launcher,
               watch, supervisor, log_path, fork: bool) -> None:
    """UAVs 1..``count`` in waves of UAV_WAVE (``spawn(name, *uav_args(j))``), each wave up
    before the next is started, so that a UAV that cannot start (no router, a port, memory)
    ends the start with its own error line at once, not after hundreds more were started
    behind it."""
    if fork:
        launcher.start_zygote()

    def check_starting() -> None:
        """While UAVs come up: a core child's death, or a UAV's (or the zygote's), ends it."""
        supervisor.check_fatal()
        for c in launcher.died():
            if c.name.startswith("uav-") or c.name == "zygote":
                raise SwarmError(f"{c.name} exited with code {c.proc.returncode} before it "
                                 f"was up: {supervisor.child_error(c.name.split('-')[0])}")

    ids = list(range(1, count + 1))
    for k in range(0, count, UAV_WAVE):
        wave = ids[k:k + UAV_WAVE]
        for j in wave:
            spawn(f"uav-{j}", *uav_args(j))
        watch.check = check_starting
        try:
            watch.wait_alive([f"uav/{j}" for j in wave], 30.0 + 0.5 * len(wave), log_path)
        finally:
            watch.check = supervisor.check_fatal
