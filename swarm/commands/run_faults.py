"""``swarm run --faults``: what the nemesis needs from a run (the host of
``swarm.runtime.faults.nemesis``), kept apart so that ``RunJob`` stays a sequence of steps."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

from swarm.kernel.errors import SwarmError, UsageError


def load_schedule(args, scenario):
    """The run's schedule, checked against this machine and this run's options before
    anything starts (exit 2 with one line naming the entry, or the kind that cannot be)."""
    from swarm.runtime.faults import kinds as registry
    from swarm.runtime.faults.schedule import load

    sched = load(args.faults, uavs=scenario.uavs.count, steps=scenario.run.steps,
                 realtime=args.realtime)
    network = sorted(k for k in sched.kinds if registry.get(k).network)
    targets = {t for f in sched.faults for t in f.targets}
    if network:
        if os.geteuid() != 0:
            raise UsageError(f"fault kinds {', '.join(network)} need root (each process in "
                             "its own network namespace)")
        if args.connect:
            raise UsageError(f"fault kinds {', '.join(network)} need the run's own router "
                             "(without --connect)")
        if args.secure:
            raise UsageError(f"fault kinds {', '.join(network)} do not work with --secure (its "
                             "certificates name 127.0.0.1)")
    for kind in sorted(sched.kinds):
        why = registry.get(kind).probe()
        if why is not None:
            raise UsageError(f"fault kind {kind} {why}; the run is refused, not run without it")
    if "router" in targets and args.connect:
        raise UsageError("a fault on the router needs the run's own router (without --connect)")
    if "inject" in sched.kinds and args.secure:
        raise UsageError("inject faults do not work with --secure: access control refuses the "
                         "injector's forgeries before they reach anyone")
    return sched


class RunFaultHost:
    """The ``FaultHost`` of a local run (``swarm.runtime.faults.host``): its children,
    links, supervisor and bus."""

    def __init__(self, job):
        self.job = job

    @property
    def supervisor(self):
        return self.job.supervisor

    @property
    def lab(self):
        return self.job.lab

    def event(self, kind: str, text: str, **detail) -> None:
        self.job.event(kind, text, **detail)

    def signal_child(self, name: str, sig, expected: bool = False) -> None:
        child = self.job.launcher.find_last(name)
        if child is None or not child.alive:
            return
        if expected:
            child.expected_exit = True
        try:
            os.killpg(child.proc.pid, sig)
        except ProcessLookupError:
            pass
        if sig in (signal.SIGKILL, signal.SIGTERM):
            try:
                child.proc.wait(10)
            except Exception:  # it will be reaped by the shutdown
                pass

    def respawn_uav(self, j: int) -> None:
        """The same UAV again (it rejoins where the fusion last saw it)."""
        self.job.spawn(f"uav-{j}", "uav", "--id", str(j), *self.job.common, *self.job.mode)

    def restart_router(self) -> None:
        """The router again, and back only when we and the recorder are reconnected (what we
        say next, the heal and the backfill request, must reach the recorder)."""
        old = self.job.launcher.find_last("router")
        if old is not None:
            old.expected_exit = True
        self.job.start_router()
        self.job.watch.forget("recorder/")
        self.job.watch.wait_prefix("recorder/", 30.0, self.job.log_path)

    def spawn_injector(self, fault, uav_id: int):
        child = self.job.launcher.spawn(
            f"injector-{fault.index}-{uav_id}", "inject", "--run-id", self.job.run_id,
            "--uav", str(uav_id), "--input", fault.params["input"], "--count",
            str(fault.params["count"]))
        child.expected_exit = True  # it ends by itself; the nemesis checks how
        return child.proc

    def write_clock(self, uav_id: int, offset_s: float) -> None:
        from swarm.kernel.files import write_atomic

        write_atomic(self.job.clock_file(uav_id), f"{offset_s!r}\n")

    def wait_token(self, role_id: str, present: bool, timeout: float) -> bool:
        """Until ``role_id``'s token is there (or gone), supervising meanwhile."""
        watch = self.job.watch
        end = time.monotonic() + timeout

        def there() -> bool:  # "recorder/": any recorder's token
            if role_id.endswith("/"):
                return any(a.startswith(role_id) for a in watch.alive)
            return role_id in watch.alive

        while there() != present:
            if time.monotonic() > end:
                self.event("fault-wait", f"{role_id} still {'down' if present else 'up'} after "
                                         f"{timeout:g} s; going on", target=role_id)
                return False
            self.supervisor.tend()
            watch.pump(0.05)
        return True

    def resume(self, step: int, excused=()) -> None:
        alive = sorted(int(a[4:]) for a in self.job.watch.alive
                       if a.startswith("uav/") and a[4:].isdigit())
        self.job.control("resume", step, members=alive, excused=list(excused))

    def backfill(self) -> None:
        self.job.control("backfill", 0)


def clock_dir(out: Path, run_id: str) -> Path:
    return out / f".{run_id}.clock"


def check_schedule_done(nemesis) -> None:
    """After the mission: every fault applied, every window healed."""
    missing = [f for f in nemesis.schedule.faults if f.index not in nemesis.applied]
    if missing:
        f = missing[0]
        raise SwarmError(f"fault {f.index} ({f.describe()}) was never applied: the mission "
                         "ended first")
