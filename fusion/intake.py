"""What reaches the fusion: UAVs joining and leaving (their liveliness tokens), the
scheduler's resumes, and samples, through the message faults of a schedule and the gate into
the step they belong to. A component of ``fusion.service.FusionService``: everything it
needs comes through its constructor, everything it keeps is its own.
"""

from __future__ import annotations

from typing import Callable

import msgspec

from fusion.gate import Rejected, SampleGate
from swarm.kernel.message_faults import Filter
from swarm.kernel.messages import Control, RssSample, decode

EVENTS_PER_KIND = 50  # rejections reported one by one; after that every 100th (all counted)


class Intake:
    """The members, where each UAV is, and the samples not yet due.

    ``next_step()`` is the step being gathered; ``event(kind, text, **detail)`` says
    something on the bus; ``joined(uav_id)`` is told of a new member; ``resumed(control)``
    of the scheduler's resume of a barrier."""

    def __init__(self, run_id: str, gate: SampleGate, message_faults: Filter, *,
                 next_step: Callable[[], int], event: Callable, joined: Callable[[int], None],
                 resumed: Callable[[Control], None]):
        self.run = run_id
        self.gate = gate
        self.message_faults = message_faults
        self.next_step = next_step
        self.event = event
        self.joined = joined
        self.resumed = resumed
        self.members: set[int] = set()
        self.poses: dict[int, dict] = {}  # where each UAV is (last sample) or is sent next
        self.early: dict[int, dict[int, object]] = {}  # step -> samples come before it
        self.withheld: dict[int, set[int]] = {}  # step -> UAVs whose sample we held back
        self.excused: set[int] = set()  # members (paused) whose samples are not waited for

    def early_for(self, step: int) -> dict:
        """The samples of ``step`` that came before it was gathered (kept, filled later)."""
        return self.early.setdefault(step, {})

    def handle(self, item, pending: dict) -> None:
        tag, key, payload, deleted, _ts = item
        if tag in ("est", "evt", "wp", "lead"):
            return  # a replica's view of a leader, queued before it led (fusion.replica)
        if tag == "alive":
            self.on_liveliness(key, deleted)
            return
        if tag == "ctl":
            try:
                c = decode(payload, Control)
            except (msgspec.ValidationError, msgspec.DecodeError):
                return
            if c.action == "resume" and c.sender == "launcher" and c.run == self.run:
                self.excused = set(c.excused)
                self.resumed(c)
            return
        copies = self.message_fault_copies(item) if self.message_faults else 1
        for _ in range(copies):  # 0: dropped or held back; 2: a duplicate
            self.take_sample(key, payload, pending)

    def take_sample(self, key: str, payload: bytes, pending: dict) -> None:
        """A sample through the gate into this step's pending ones (or a later step's)."""
        k = self.next_step()
        try:
            s = self.gate.check(key, payload, k, self.members)
        except Rejected as exc:
            n = self.gate.counts[exc.kind]
            if n <= EVENTS_PER_KIND or n % 100 == 0:  # a flood must not become an event flood
                self.event("reject", str(exc)[:300], reason=exc.kind, key=key[:200], count=n)
            return
        self.gate.accept(s)
        self.poses[s.uav_id] = {"position": list(s.position), "heading": s.heading,
                                "step": s.step}
        target = pending if s.step == k else self.early_for(s.step)
        target[s.uav_id] = s

    def message_fault_copies(self, item) -> int:
        """How many copies of this sample to hand over now, after the message faults
        (1: none holds it). A fault's doing is an event; what is held back is kept until
        its step and not waited for meanwhile."""
        try:
            hdr = decode(item[2], RssSample)
        except (msgspec.ValidationError, msgspec.DecodeError):
            return 1  # the gate refuses it, as any other
        copies, what, due = self.message_faults.deliveries(hdr.uav_id, hdr.seq, hdr.step)
        if what is None:
            return 1
        action, index = what.split(":")
        self.event("message-fault", f"fault {index}: {action} uav {hdr.uav_id}'s sample "
                                    f"{hdr.seq} (step {hdr.step})" +
                   (f", delivered at step {due}" if due is not None else ""),
                   index=int(index), action=action, uav=hdr.uav_id, seq=hdr.seq,
                   for_step=hdr.step, due_step=due)
        if due is not None and due <= self.next_step():
            return 1  # held to the step being gathered now: it is due already
        if copies == 0:
            self.withheld.setdefault(hdr.step, set()).add(hdr.uav_id)
        if due is not None:
            self.message_faults.hold(due, hdr.seq, item)
        return copies

    def on_liveliness(self, key: str, deleted: bool) -> None:
        try:
            uav_id = int(key.rsplit("/", 1)[1])
        except ValueError:
            return
        step = self.next_step() - 1
        if deleted and uav_id in self.members:
            self.members.discard(uav_id)
            self.gate.forget(uav_id)
            self.event("leave", f"uav {uav_id} left at step {step}", uav=uav_id)
        elif not deleted and uav_id not in self.members:
            self.members.add(uav_id)
            self.event("join", f"uav {uav_id} joined at step {step}", uav=uav_id)
            self.joined(uav_id)
