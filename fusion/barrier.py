"""The fusion's side of the fault scheduler's barrier (a ``FusionService`` part): before the
tick of a step the schedule names, it says so and waits for the launcher's resume, then
sees the members the scheduler saw, so that a fault lands between the same two steps on
every run.
"""

from __future__ import annotations

import time

from swarm.kernel.messages import Control, encode

REPEAT_S = 2.0  # a barrier still unanswered after this is said again


class BarrierProtocol:
    """The barrier half of ``fusion.service.FusionService`` (its state, its bus)."""

    def hold_before(self, step: int, stop=None) -> None:
        """Before the tick that starts ``step``: if it is a barrier, say so and wait until the
        scheduler resumes it (its faults are in place), handling the bus meanwhile."""
        if step not in self.barriers or step in self.resumed_steps:
            return
        end = time.monotonic() + self.barrier_timeout_s
        later = self._early.setdefault(step, {})
        self._holding = True
        again = 0.0
        try:
            while step not in self.resumed_steps and not stop and time.monotonic() < end:
                if time.monotonic() >= again:  # said again: a barrier lost on the way (a
                    # session that dropped) would leave the scheduler waiting for it forever
                    self.publish(self.pub_control, self.keys.control, encode(Control(
                        run=self.run, sender="fusion", step=self.step, seq=self.me.next(),
                        t_wall=time.time(), action="barrier", at_step=step)))
                    again = time.monotonic() + REPEAT_S
                item = self.inbox.get(0.1)
                if item is not None:
                    self.handle(item, later)
            self._see_members(self.expected.get(step), later, stop)
        finally:
            self._holding = False
        if step not in self.resumed_steps and not stop:
            self.event("barrier", f"no resume for step {step} after "
                                  f"{self.barrier_timeout_s:g} s: going on", at_step=step)

    def _see_members(self, expected, later: dict, stop, timeout: float = 15.0) -> None:
        """Resumed at a barrier: first see the same members the scheduler saw once its faults
        took effect (tokens reach the two of us at different moments), so that the estimate
        that follows lists the same members on every run of the schedule."""
        if expected is None:
            return
        end = time.monotonic() + timeout
        while self.members != expected and not stop and time.monotonic() < end:
            item = self.inbox.get(0.05)
            if item is not None:
                self.handle(item, later)
        if self.members != expected:
            self.event("barrier", f"members {sorted(self.members)} after {timeout:g} s, the "
                                  f"scheduler saw {sorted(expected)}: going on",
                       members=sorted(self.members), expected=sorted(expected))
