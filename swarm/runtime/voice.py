"""The launcher's voice on the bus: its events, its controls (the fault scheduler's resume
and backfill requests) and the ground truth, each journaled as it is put, so that a new
recorder piece gets them again and a backfill can ask for them (``launcher/history``)."""

from __future__ import annotations

import time

from swarm.kernel.bus import reliable_publisher
from swarm.kernel.events import detail_for
from swarm.kernel.messages import Control, Event, Sender, Truth, encode


class LauncherVoice:
    def __init__(self, session, keys, step_now=lambda: 0):
        """``step_now()``: the step an event is said at when none is given (the last the
        fusion published)."""
        self.keys = keys
        self.me = Sender(keys.run, "launcher")
        self.step_now = step_now
        self.journal: list = []  # (publisher, bytes) of everything said
        self.pub_truth = reliable_publisher(session, keys.truth)
        self.pub_event = reliable_publisher(session, keys.event)
        self.pub_control = reliable_publisher(session, keys.control)

    def say(self, publisher, data: bytes) -> None:
        self.journal.append((publisher, data))
        publisher.put(data)

    def event(self, kind: str, text: str, step: int | None = None, **detail) -> None:
        """A launcher event, at ``step`` (default: ``step_now()``)."""
        self.say(self.pub_event, encode(Event(
            run=self.keys.run, sender="launcher", step=self.step_now() if step is None else step,
            seq=self.me.next(), t_wall=time.time(), kind=kind, text=text,
            detail=detail_for(kind, **detail))))

    def control(self, action: str, at_step: int, **fields) -> None:
        self.say(self.pub_control, encode(Control(
            run=self.keys.run, sender="launcher", step=0, seq=self.me.next(),
            t_wall=time.time(), action=action, at_step=at_step, **fields)))

    def truth(self, source, scenario) -> None:
        """The ground truth, once (the fusion never reads it)."""
        self.say(self.pub_truth, encode(Truth(
            run=self.keys.run, sender="launcher", step=0, seq=self.me.next(),
            t_wall=time.time(), source=(float(source[0]), float(source[1])),
            seed=scenario.run.seed, scenario=scenario.to_dict())))

    def say_again(self) -> None:
        """Everything said so far, again (into a new recorder piece)."""
        for pub, data in list(self.journal):
            pub.put(data)
