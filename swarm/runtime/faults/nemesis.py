"""The nemesis of a run: applies a fault schedule to real processes and links, and heals it.

In lockstep a fault lands exactly between two steps: the fusion stops before the tick of
every step the schedule names (a barrier, ``fusion --barrier-steps``), the nemesis heals the
windows that end there, applies the faults that start there, waits until their effect is
visible on the bus (a killed or cut UAV's token gone, a restarted or healed one back), and only
then resumes the fusion. So a schedule acts on the same steps every time it runs, and a failing
seed replays the same faults. ``for_s`` windows and real-time runs (``at_s``) are timed on the
wall clock instead.

Every injection and every heal is an event on the bus (kinds ``fault`` and ``heal``, carrying
the schedule entry), so the recording says what was done to it. ``heal_all`` undoes whatever
is still open; the run calls it on every way out.

The nemesis acts through its host (the run), which knows the processes:
``child(name)``, ``signal_child(name, sig)``, ``respawn_uav(j)``, ``restart_router()``,
``spawn_injector(fault, uav_id)``, ``clock_path(uav_id)``, ``wait_token(role_id, present,
timeout)``, ``resume(step)``, ``backfill()``, ``event(kind, text, **detail)``, plus its
``supervisor`` and ``lab`` (None without network faults).
"""

from __future__ import annotations

import signal
import time
from dataclasses import dataclass, field

from swarm.runtime.faults.schedule import Fault, Schedule

WAIT_S = 25.0  # how long a barrier waits for a fault's effect (a cut: the 10 s lease, twice)


def child_name(target: str) -> str:
    """Schedule target -> launcher child name (uav/2 -> uav-2)."""
    return target.replace("/", "-")


@dataclass
class Opened:
    fault: Fault
    since: float
    heal_at: float | None = None  # wall time of a for_s window's end
    injectors: list = field(default_factory=list)


class Nemesis:
    def __init__(self, schedule: Schedule, host, realtime: bool):
        self.schedule = schedule
        self.host = host
        self.realtime = realtime
        self.open: dict[int, Opened] = {}
        self.applied: set[int] = set()
        self.healed: set[int] = set()
        self.barriers_done: set[int] = set()
        self.awaiting: dict[int, float] = {}  # barrier step -> when resume was last sent
        self.t0: float | None = None  # real time: the mission's t0 (from the estimates)

    # -- the clock of the schedule ----------------------------------------------------------
    def on_barrier(self, step: int) -> None:
        """The fusion waits before ``step``: do what the schedule says there, then resume."""
        if step not in self.barriers_done:
            for f in self.schedule.faults:
                if f.until_step == step and f.index in self.open:
                    self.heal(f.index)
            for f in self.schedule.faults:
                if f.step == step and f.index not in self.applied:
                    self.apply(f)
            self.barriers_done.add(step)
        self.host.resume(step)
        self.awaiting[step] = time.monotonic()

    def on_estimate(self, step: int) -> None:
        """The fusion published the estimate of ``step``: the barrier of ``step + 1`` (if
        any) was passed, no more resumes to send for it."""
        for k in [k for k in self.awaiting if k <= step + 1]:
            del self.awaiting[k]

    def tick(self) -> None:
        """Called every loop of the run: timed windows, real-time starts, lost resumes."""
        now = time.time()
        for i, o in list(self.open.items()):
            if o.heal_at is not None and now >= o.heal_at:
                self.heal(i)
            for proc in list(o.injectors):
                self._check_injector(o, proc)
        if self.realtime and self.t0 is not None:
            for f in self.schedule.faults:
                if f.index not in self.applied and now >= self.t0 + f.at_s:
                    self.apply(f)
        for step, sent in list(self.awaiting.items()):
            if time.monotonic() - sent > 1.0:  # the fusion may have been cut off or paused
                self.host.resume(step)
                self.awaiting[step] = time.monotonic()

    def finished(self) -> bool:
        return not self.open and len(self.applied) == len(self.schedule.faults)

    # -- faults -----------------------------------------------------------------------------
    def apply(self, f: Fault) -> None:
        h = self.host
        self.applied.add(f.index)
        o = Opened(f, time.time(), heal_at=(time.time() + f.for_s) if f.for_s else None)
        if f.windowed or f.kind == "inject":
            self.open[f.index] = o
        h.event("fault", f"fault {f.index}: {f.describe()}", index=f.index, entry=f.raw,
                targets=list(f.targets), action=f.kind)
        waits = []
        for t in f.targets:
            if f.kind in ("kill", "stop"):
                sig = signal.SIGKILL if f.kind == "kill" else signal.SIGTERM
                if t.startswith("uav/"):
                    waits.append((t, False))
                elif f.windowed:
                    h.supervisor.hold(t)  # down until the window ends
                else:
                    h.supervisor.expect_restart(t)  # the recovery under test
                # a UAV stays down (or is respawned by the heal); a core process is the
                # supervisor's to restart, now (inside the barrier) or when its window ends
                h.signal_child(child_name(t), sig, expected=t.startswith("uav/"))
                if not t.startswith("uav/") and not f.windowed:
                    h.supervisor.tend()
            elif f.kind == "pause":
                h.signal_child(child_name(t), signal.SIGSTOP)
            elif f.kind == "partition":
                for name in self._links(t):
                    (h.lab.cut if f.params["mode"] == "hard" else h.lab.drop)(name)
                if t.startswith("uav/"):
                    waits.append((t, False))
            elif f.kind == "loss":
                for name in self._links(t):
                    h.lab.drop(name, f.params["percent"])
            elif f.kind == "bandwidth":
                for name in self._links(t):
                    h.lab.shape(name, f.params["kbit"])
            elif f.kind == "clock":
                h.write_clock(int(t[4:]), f.params["offset_s"])
            elif f.kind == "inject":
                o.injectors.append(h.spawn_injector(f, int(t[4:])))
                waits.append((f"injector/{t[4:]}", True))  # listening before the step goes
        for t, present in waits:
            if not self.realtime:
                h.wait_token(t, present, WAIT_S)

    def heal(self, index: int) -> None:
        """End fault ``index``'s window: undo it, restart what it stopped."""
        o = self.open.pop(index, None)
        if o is None:
            return
        f, h = o.fault, self.host
        if f.kind == "inject":  # nothing to undo; its injectors were checked
            for proc in o.injectors:
                self._check_injector(o, proc, wait=True)
            return
        waits = []
        for t in f.targets:
            if f.kind in ("kill", "stop"):
                if t.startswith("uav/"):
                    h.respawn_uav(int(t[4:]))
                    waits.append((t, True))
                elif t == "router":
                    h.supervisor.release(t)
                    h.restart_router()
                else:
                    h.supervisor.expect_restart(t)
                    h.supervisor.release(t)
                    h.supervisor.tend()  # back before the step goes on
            elif f.kind == "pause":
                h.signal_child(child_name(t), signal.SIGCONT)
            elif f.kind in ("partition", "loss", "bandwidth"):
                for name in self._links(t):
                    h.lab.heal(name)
                if t.startswith("uav/") and f.kind == "partition":
                    waits.append((t, True))
            elif f.kind == "clock":
                h.write_clock(int(t[4:]), 0.0)
        self.healed.add(index)
        h.event("heal", f"heal {f.index}: {f.describe()}", index=f.index, entry=f.raw,
                targets=list(f.targets), action=f.kind)
        if any(t in ("recorder", "router") for t in f.targets) and f.kind != "kill":
            h.backfill()  # what flew by while the recorder could not hear it
        for t, present in waits:
            if not self.realtime:
                h.wait_token(t, present, WAIT_S)

    def heal_all(self) -> None:
        """Undo every fault still open (the end of the run, Ctrl-C, a failure)."""
        for index in sorted(self.open):
            try:
                self.heal(index)
            except Exception:  # keep healing the others; the run's own error is the report
                continue

    def _links(self, target: str) -> list[str]:
        """The namespaces a network fault on ``target`` acts on (the router: all of them)."""
        lab = self.host.lab
        return list(lab.links) if target == "router" else [child_name(target)]

    def _check_injector(self, o: Opened, proc, wait: bool = False) -> None:
        if wait:
            try:
                proc.wait(30)
            except Exception:
                pass
        code = proc.poll()
        if code is None:
            return
        o.injectors.remove(proc)
        if code != 0:
            self.host.event("fault-failed", f"fault {o.fault.index}: the injector exited with "
                                            f"{code}", index=o.fault.index, code=code)
        if not o.injectors:
            self.open.pop(o.fault.index, None)
            self.healed.add(o.fault.index)
