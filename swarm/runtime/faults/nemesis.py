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

What a fault does is its kind's (``swarm.runtime.faults.kinds``); the nemesis only keeps
the clock and the books. Kinds act through the run's ``FaultHost``
(``swarm.runtime.faults.host``), which knows the processes, links and bus.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from swarm.runtime.faults import kinds as registry
from swarm.runtime.faults.schedule import Fault, Schedule

WAIT_S = 25.0  # how long a barrier waits for a fault's effect (a cut: the 10 s lease, twice)


@dataclass
class Opened:
    """A fault in force: since when, until when (a for_s window), the helper processes it
    started (an injector: the fault is over when they have ended)."""

    fault: Fault
    since: float
    heal_at: float | None = None  # wall time of a for_s window's end
    procs: list = field(default_factory=list)
    targets: list = field(default_factory=list)  # as resolved when applied (the heal's too)


class Nemesis:
    def __init__(self, schedule: Schedule, host, realtime: bool):
        self.schedule = schedule
        self.host = host  # a FaultHost (swarm.runtime.faults.host)
        self.realtime = realtime
        self.open: dict[int, Opened] = {}
        self.applied: set[int] = set()
        self.healed: set[int] = set()
        self.barriers_done: set[int] = set()
        self.awaiting: dict[int, float] = {}  # barrier step -> when resume was last sent
        self.t0: float | None = None  # real time: the mission's t0 (from the estimates)
        self.failures: list[str] = []  # heals that did not work, for the run's verdict

    # -- the clock of the schedule ----------------------------------------------------------
    def on_barrier(self, step: int) -> None:
        """The fusion waits before ``step``: do what the schedule says there, then resume."""
        if step not in self.barriers_done:
            ending = [f for f in self.schedule.faults
                      if f.until_step == step and f.index in self.open]
            for f in ending:
                self.heal(f.index, backfill=False)
            if any(registry.get(f.kind).needs_backfill(f) or "recorder" in f.targets
                   for f in ending):
                # once every window of this step is healed: a paused UAV is running again
                # and answers for what it kept (a backfill before would miss it)
                self.host.backfill(wait=not self.recorder_faulted())
            for f in self.schedule.faults:
                if f.step == step and f.index not in self.applied:
                    self.apply(f)
            self.barriers_done.add(step)
        self.host.resume(step, excused=self.silenced())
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
            for proc in list(o.procs):
                self._check_proc(o, proc)
        if self.realtime and self.t0 is not None:
            for f in self.schedule.faults:
                if f.index not in self.applied and now >= self.t0 + f.at_s:
                    self.apply(f)
        for step, sent in list(self.awaiting.items()):
            if time.monotonic() - sent > 1.0:  # the fusion may have been cut off or paused
                self.host.resume(step, excused=self.silenced())
                self.awaiting[step] = time.monotonic()

    def recorder_faulted(self) -> bool:
        """A window still open on the recorder: it cannot answer now (its own heal asks)."""
        return any("recorder" in (o.targets or o.fault.targets) for o in self.open.values())

    def silenced(self) -> list[int]:
        """UAVs under an open fault that keeps them members but silent (the fusion must not
        wait for them: a step's length would then depend on the deadline and the lease)."""
        return sorted({j for o in self.open.values()
                       if registry.get(o.fault.kind).silences
                       for t in o.fault.targets for j in self.host.uav_ids(t)})

    # -- faults -----------------------------------------------------------------------------
    def apply(self, f: Fault) -> None:
        kind, h = registry.get(f.kind), self.host
        self.applied.add(f.index)
        o = Opened(f, time.time(), heal_at=(time.time() + f.for_s) if f.for_s else None)
        if f.windowed or kind.window == "never":
            self.open[f.index] = o
        # a role that moves (fusion/leader over hosts: its host) is asked where it is now
        o.targets = [h.resolve(t, f.kind) for t in f.targets]
        where = "" if o.targets == list(f.targets) else f" ({', '.join(o.targets)} now)"
        h.event("fault", f"fault {f.index}: {f.describe()}{where}", step=f.step,
                index=f.index, entry=f.raw, targets=list(f.targets), action=f.kind,
                lane=kind.lane, color=kind.color, traits=kind.traits, resolved=o.targets)
        if not self.realtime and "recorder" in o.targets:
            # between two steps: what the recorder saw up to this fault (the fault's own
            # event included) is on disk before the fault lands, so a killed recorder's
            # piece ends here every time, not at its last timed flush
            h.sync_recorder()
        waits = [w for t in o.targets for w in kind.apply(h, f, t, o)]
        self._wait(waits)

    def heal(self, index: int, mission_over: bool = False, backfill: bool = True) -> None:
        """End fault ``index``'s window: undo it, restart what it stopped. When the mission
        is over, nothing is restarted (a process back after the last step would publish
        after the end): the window is closed and said so."""
        o = self.open.pop(index, None)
        if o is None:
            return
        f, h, kind = o.fault, self.host, registry.get(o.fault.kind)
        if kind.window == "never":  # nothing to undo; its helpers were checked
            for proc in list(o.procs):
                self._check_proc(o, proc, wait=True)
            return
        skip = mission_over and kind.restarts  # no process back after the last step
        waits = [] if skip else [w for t in o.targets or f.targets for w in kind.heal(h, f, t)]
        self._wait(waits)  # back first: the heal event must reach the recorder
        self.healed.add(index)
        note = " (the mission ended first: nothing restarted)" if skip else (
            " (at the mission's end)" if mission_over else "")
        h.event("heal", f"heal {f.index}: {f.describe()}{note}",
                step=None if mission_over else f.until_step, index=f.index, entry=f.raw,
                targets=list(f.targets), action=f.kind, mission_over=mission_over)
        if backfill and not skip and kind.needs_backfill(f):
            h.backfill(wait=not self.recorder_faulted())  # what flew by while it was deaf

    def heal_all(self, mission_over: bool = False) -> None:
        """Undo every fault still open (the end of the run, Ctrl-C, a failure). A heal that
        fails is kept in ``failures`` (the run's verdict names it); the others go on."""
        for index in sorted(self.open):
            try:
                self.heal(index, mission_over=mission_over)
            except Exception as exc:  # keep healing the others; the run names this one
                self.failures.append(f"fault {index}: its heal failed: "
                                     f"{type(exc).__name__}: {exc}")

    def _wait(self, waits) -> None:
        for role, present in waits:
            if not self.realtime:
                self.host.wait_token(role, present, WAIT_S)

    def _check_proc(self, o: Opened, proc, wait: bool = False) -> None:
        if wait:
            try:
                proc.wait(30)
            except Exception:
                pass
        code = proc.poll()
        if code is None:
            return
        o.procs.remove(proc)
        if code != 0:
            self.host.event("fault-failed", f"fault {o.fault.index}: the injector exited with "
                                            f"{code}", index=o.fault.index, code=code)
        if not o.procs:
            self.open.pop(o.fault.index, None)
            self.healed.add(o.fault.index)
