"""How a mission brings its UAVs up: forked from the zygote or spawned, in waves, each wave
seen alive before the next; a UAV (or the zygote) that dies on the way ends the start."""

from __future__ import annotations

from swarm.kernel.errors import SwarmError

UAV_WAVE = 100  # UAVs started at once


class UavStart:
    """Mixin of ``Mission``: its launcher, watch, supervisor, scenario and arguments."""

    def start_uavs(self) -> None:
        """The UAVs in waves of UAV_WAVE, each wave up before the next is started, so that a
        UAV that cannot start (no router, a port, memory) ends the start with its own error
        line at once, not after hundreds more were started behind it."""
        n = self.sc.uavs.count
        if getattr(self.args, "fork_uavs", False):
            self.launcher.start_zygote()
        ids = list(range(1, n + 1))
        for k in range(0, n, UAV_WAVE):
            wave = ids[k:k + UAV_WAVE]
            for j in wave:
                self.spawn(f"uav-{j}", *self.specs.uav(j))
            self.watch.check = self.check_starting
            try:
                self.watch.wait_alive([f"uav/{j}" for j in wave], 30.0 + 0.5 * len(wave),
                                      self.log_path)
            finally:
                self.watch.check = self.supervisor.check_fatal

    def check_starting(self) -> None:
        """While UAVs come up: a core child's death, or a UAV's (or the zygote's), ends it."""
        self.supervisor.check_fatal()
        for c in self.launcher.died():
            if c.name.startswith("uav-") or c.name == "zygote":
                raise SwarmError(f"{c.name} exited with code {c.proc.returncode} before it "
                                 f"was up: {self.supervisor.child_error(c.name.split('-')[0])}")

