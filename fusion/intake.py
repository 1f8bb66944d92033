"""What reaches the fusion (a ``FusionService`` part): UAVs joining and leaving (their
liveliness tokens), the scheduler's resumes, and samples, through the message faults of a
schedule and the gate into the step they belong to.
"""

from __future__ import annotations

import msgspec

from fusion.gate import Rejected
from swarm.kernel.messages import Control, RssSample, decode

EVENTS_PER_KIND = 50  # rejections reported one by one; after that every 100th (all counted)


class Intake:
    """The intake half of ``fusion.service.FusionService`` (its gate, members, events)."""

    def handle(self, item, pending: dict) -> None:
        tag, key, payload, deleted, _ts = item
        if tag in ("est", "evt", "wp"):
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
                self.resumed_steps.add(c.at_step)
                self.expected[c.at_step] = set(c.members)
                self.excused = set(c.excused)
            return
        copies = self.message_fault_copies(item) if self.message_faults else 1
        for _ in range(copies):  # 0: dropped or held back; 2: a duplicate
            self.take_sample(key, payload, pending)

    def take_sample(self, key: str, payload: bytes, pending: dict) -> None:
        """A sample through the gate into this step's pending ones (or a later step's)."""
        try:
            s = self.gate.check(key, payload, self.step + 1, self.members)
        except Rejected as exc:
            n = self.gate.counts[exc.kind]
            if n <= EVENTS_PER_KIND or n % 100 == 0:  # a flood must not become an event flood
                self.event("reject", str(exc)[:300], reason=exc.kind, key=key[:200], count=n)
            return
        self.gate.accept(s)
        self.poses[s.uav_id] = {"position": list(s.position), "heading": s.heading,
                                "step": s.step}
        target = pending if s.step == self.step + 1 else self._early.setdefault(s.step, {})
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
        if due is not None and due <= self.step + 1:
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
        if deleted and uav_id in self.members:
            self.members.discard(uav_id)
            self.gate.forget(uav_id)
            self.event("leave", f"uav {uav_id} left at step {self.step}", uav=uav_id)
        elif not deleted and uav_id not in self.members:
            self.members.add(uav_id)
            self.waypoint_publisher(uav_id)
            self.event("join", f"uav {uav_id} joined at step {self.step}", uav=uav_id)
            if self._last_estimate is not None and not self._holding:
                # A joiner ticks on estimates: repeat the last one so it sends its sample for
                # the step being gathered now instead of waiting out the deadline. The others
                # have already sent theirs and ignore an estimate they have seen.
                self.repeat_tick()
