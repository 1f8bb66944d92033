"""The fusion's side of the fault scheduler's barrier: before the tick of a step the schedule
names, it says so and waits for the launcher's resume, then sees the members the scheduler
saw, so that a fault lands between the same two steps on every run. A component of
``fusion.service.FusionService``.
"""

from __future__ import annotations

import time
from typing import Callable

from swarm.kernel.messages import Control

REPEAT_S = 2.0  # a barrier still unanswered after this is said again


class Barrier:
    """The barrier steps, the ones resumed, the members the scheduler saw at each.

    ``say(step)`` publishes "barrier before ``step``"; ``wait(step, timeout)`` handles what
    the bus brings meanwhile (one item at most, samples into ``step``'s); ``members()`` are
    the members now; ``event(kind, text, **detail)`` says something on the bus."""

    def __init__(self, steps, timeout_s: float, *, say: Callable[[int], None],
                 wait: Callable[[int, float], None], members: Callable[[], set],
                 event: Callable):
        self.steps = set(steps)
        self.timeout_s = timeout_s
        self.say = say
        self.wait = wait
        self.members = members
        self.event = event
        self.resumed: set[int] = set()
        self.expected: dict[int, set[int]] = {}  # barrier step -> members the scheduler saw
        self.holding = False  # at a barrier the next estimate is the joiner's tick

    def resume(self, c: Control) -> None:
        """The scheduler's resume of the barrier before ``c.at_step``: its faults are in."""
        self.resumed.add(c.at_step)
        self.expected[c.at_step] = set(c.members)

    def hold_before(self, step: int, stop=None) -> None:
        """Before the tick that starts ``step``: if it is a barrier, say so and wait until the
        scheduler resumes it (its faults are in place), handling the bus meanwhile."""
        if step not in self.steps or step in self.resumed:
            return
        end = time.monotonic() + self.timeout_s
        self.holding = True
        again = 0.0
        try:
            while step not in self.resumed and not stop and time.monotonic() < end:
                if time.monotonic() >= again:  # said again: a barrier lost on the way (a
                    # session that dropped) would leave the scheduler waiting for it forever
                    self.say(step)
                    again = time.monotonic() + REPEAT_S
                self.wait(step, 0.1)
            self.see_members(self.expected.get(step), step, stop)
        finally:
            self.holding = False
        if step not in self.resumed and not stop:
            self.event("barrier", f"no resume for step {step} after "
                                  f"{self.timeout_s:g} s: going on", at_step=step)

    def see_members(self, expected, step: int, stop, timeout: float = 15.0) -> None:
        """Resumed at a barrier: first see the same members the scheduler saw once its faults
        took effect (tokens reach the two of us at different moments), so that the estimate
        that follows lists the same members on every run of the schedule."""
        if expected is None:
            return
        end = time.monotonic() + timeout
        while self.members() != expected and not stop and time.monotonic() < end:
            self.wait(step, 0.05)
        if self.members() != expected:
            self.event("barrier", f"members {sorted(self.members())} after {timeout:g} s, "
                                  f"the scheduler saw {sorted(expected)}: going on",
                       members=sorted(self.members()), expected=sorted(expected))
