"""Each member's own word that a step closed, O(1) in the swarm's size: the waypoint of a UAV
that was fused (it names the sample fused, ``fused_seq``) or, for every other member, a
``Tick`` on ``uav/J/tick``. The estimate, which lists every member and every fused sample,
goes to whoever asks for it (recorder, viewer, standbys, a UAV of protocol v1), no longer
to every UAV: at N = 1000 that was 28 KB copied to each of a thousand UAVs every step."""

from __future__ import annotations

import time

from swarm.kernel.bus import reliable_publisher
from swarm.kernel.messages import Tick, encode


class Ticks:
    """What the fusion told each member at the last close (fused sample, waypoint sent), so
    that a tick repeated to a joiner or a member whose word went astray says the same."""

    def __init__(self, svc):
        self.svc = svc
        self.fused: dict[int, int] = {}  # uav id -> seq of its sample fused at the last close
        self.commanded: set[int] = set()  # the members sent a waypoint at the last close
        self.mission_steps = 0
        self.since: dict[int, int] = {}  # uav id -> the close of its first word as a member
        # Declared publishers, reliable: zenoh-python sets reliability on a declared
        # publisher only, and a session's put is not (measured at N = 1000: 235 of the
        # thousand ticks of a step's close lost, the step waiting out its deadline).
        self.publishers: dict[int, object] = {}

    def joined(self, uav_id: int) -> None:
        """A member from now on: its first word is the last close's tick, given at once.
        Its publisher is declared now, not with its first tick (a thousand at once held a
        step up by seconds, measured for the waypoints'), and kept for a later life."""
        self.since[uav_id] = self.svc.step
        self.publisher(uav_id)

    def publisher(self, uav_id: int):
        pub = self.publishers.get(uav_id)
        if pub is None:
            pub = self.publishers[uav_id] = reliable_publisher(self.svc.session,
                                                               self.svc.keys.tick(uav_id))
        return pub

    def closed(self, fused: list, commanded, mission_steps: int) -> None:
        """Step ``svc.step`` closed: ``fused`` (FusedRef) fused, ``commanded`` sent waypoints."""
        self.fused = {r.uav_id: r.seq for r in fused}
        self.commanded = set(commanded)
        self.mission_steps = mission_steps

    def word(self, uav_id: int) -> dict:
        """What every word of the last close says to ``uav_id``, a waypoint or a tick."""
        return {"fused_seq": self.fused.get(uav_id, 0), "since": self.since.get(uav_id, 0),
                "mission_steps": self.mission_steps or self.svc.steps}

    def to_uncommanded(self) -> list:
        """(publisher, key, data) of a tick for every member that got no waypoint."""
        return self.to(sorted(self.svc.intake.members - self.commanded))

    def to(self, uav_ids) -> list:
        """(publisher, key, data) of the last close's tick for each of ``uav_ids``."""
        svc = self.svc
        out = []
        for j in uav_ids:
            key = svc.keys.tick(j)
            data = encode(Tick(run=svc.run, sender="fusion", step=svc.step,
                               seq=svc.me.next(), t_wall=time.time(), uav_id=j,
                               term=svc.term, commanded=j in self.commanded,
                               t0_wall=svc.t0, **self.word(j)))
            out.append((self.publisher(j), key, data))
        return out
