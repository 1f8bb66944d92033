"""Supervision of a run's children: what happens when one dies that nobody asked to stop.

- the fusion: restarted (up to ``restarts`` times) with ``--resume``, so it rebuilds its
  state from the UAVs' histories and carries on; past the budget the run fails;
- the recorder: a new one starts on the next piece ``<run>.<n>.mcap`` (backfilled from the
  UAVs' histories); the dead one's file is salvageable up to its last flush. A recorder that
  could not write (disk full, read-only: exit code EXIT_WRITE_FAILED) is not restarted, a
  new one would fail the same way: the run fails, naming the cause;
- a UAV: reported as a fault event once (the fusion sees its token go and carries on);
- the router: fatal.
Every restart is a ``fault`` event on the bus, so the recording says what happened to it.
The fault scheduler drives the same object: a child it keeps down on purpose is ``held``
and not restarted until released.
"""

from __future__ import annotations

import time

from swarm.kernel.errors import EXIT_WRITE_FAILED, SwarmError
from swarm.kernel.stdio import EXIT_PROTOCOL

CORE = ("router", "recorder", "fusion")
# A fusion exits 0 once its final estimate is out, which may reach the launcher after the
# exit does (measured at N = 1000: the router was still handing its last thousand ticks to
# the UAVs); a death only if the final estimate has not come by then.
CLEAN_EXIT_GRACE_S = 10.0


class Supervisor:
    def __init__(self, launcher, *, restart_fusion, restart_recorder, event, restarts: int,
                 log_path):
        """``restart_fusion()`` and ``restart_recorder(dead_child)`` start the replacements;
        ``event(kind, text, **detail)`` publishes an event."""
        self.launcher = launcher
        self.restart_fusion = restart_fusion
        self.restart_recorder = restart_recorder
        self.event = event
        self.restarts_left = restarts
        self.restarts = 0
        self.log_path = log_path
        self.held: set[str] = set()
        self.planned: set[str] = set()  # a fault will kill these: restart, do not count it
        self._reported: set[int] = set()  # pids whose death was reported
        self._clean_exit_seen: dict[int, float] = {}  # pid -> when it was seen gone with 0

    def child_error(self, command: str) -> str:
        """The last error line a child running ``swarm <command>`` wrote to the run's log."""
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            lines = []
        tag = f"swarm {command}: error: "
        found = [line.split(tag, 1)[1] for line in lines if tag in line]
        return found[-1] if found else f"see {self.log_path}"

    def hold(self, name: str) -> None:
        """Keep ``name`` down (a fault window): its death is expected, no restart."""
        self.held.add(name)

    def release(self, name: str) -> None:
        self.held.discard(name)

    def expect_restart(self, name: str) -> None:
        """``name``'s next death is a scheduled fault: restart it as usual, outside the
        --restarts budget (which is for crashes nobody planned)."""
        self.planned.add(name)

    def finishing(self, fusion) -> bool:
        """``fusion`` ended by itself (exit 0, not a fault's doing) and its final estimate
        may still be on its way here: not a death for ``CLEAN_EXIT_GRACE_S``."""
        if fusion.proc.returncode != 0 or "fusion" in self.planned:
            return False
        seen = self._clean_exit_seen.setdefault(fusion.proc.pid, time.monotonic())
        return time.monotonic() - seen < CLEAN_EXIT_GRACE_S

    def check_fatal(self) -> None:
        """Raise if a core child died and nobody will restart it (used while waiting), or a
        program of another language broke the stdio protocol (its adapter exits so)."""
        self.check_protocol()
        for c in self.launcher.died():
            if c.name in CORE and c.name not in self.held and not (
                    c.name == "fusion" and self.finishing(c)):
                command = "record" if c.name == "recorder" else c.name
                raise SwarmError(f"{c.name} died (exit code {c.proc.returncode}): "
                                 f"{self.child_error(command)}")

    def check_protocol(self) -> None:
        """A program that broke the stdio protocol ends the run, named (not restarted: it
        would break it again)."""
        for c in self.launcher.died():
            if c.proc.returncode == EXIT_PROTOCOL:
                raise SwarmError(f"{c.name}: {self.child_error(c.name.split('-')[0])}")

    def tend(self) -> bool:
        """Restart or report whoever died; True when the fusion was restarted."""
        restarted = False
        self.check_protocol()
        fusion = self.launcher.find_last("fusion")
        if (fusion is not None and "fusion" not in self.held and fusion.proc.poll() is not None
                and not fusion.expected_exit and not self.finishing(fusion)):
            planned = "fusion" in self.planned
            if not planned and self.restarts >= self.restarts_left:
                raise SwarmError(f"fusion died (exit code {fusion.proc.returncode}) after "
                                 f"{self.restarts} restart(s); see {self.log_path}")
            self.planned.discard("fusion")
            self.restarts += not planned
            fusion.expected_exit = True
            cause = "as scheduled" if planned else f"(exit code {fusion.proc.returncode})"
            self.event("restart" if planned else "fault",
                       f"fusion died {cause}; it resumes from the UAVs' histories",
                       child="fusion", code=fusion.proc.returncode, planned=planned)
            self.restart_fusion()
            restarted = True
        recorder = self.launcher.find_last("recorder")
        if (recorder is not None and "recorder" not in self.held
                and recorder.proc.poll() is not None and not recorder.expected_exit):
            if recorder.proc.returncode == EXIT_WRITE_FAILED:
                raise SwarmError(f"the recorder stopped: {self.child_error('record')}; what it "
                                 "flushed before is salvageable (swarm info --repair)")
            recorder.expected_exit = True
            self.planned.discard("recorder")
            self.restart_recorder(recorder)
        self.check_fatal()
        for c in self.launcher.died():
            if c.name.startswith("uav-") and c.proc.pid not in self._reported:
                self._reported.add(c.proc.pid)
                if c.proc.returncode == 0:
                    # it saw the final estimate, which this loop may not have pumped yet (a
                    # thousand UAVs: some exit first): the end of its mission, not a fault
                    continue
                self.event("fault", f"{c.name} exited with code {c.proc.returncode}",
                           child=c.name, code=c.proc.returncode)
        return restarted
