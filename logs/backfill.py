"""What a recorder brings back of a run after a gap: the messages every process kept of what
it published (its history queryable), told apart from what was recorded by their identity;
and what the recorder itself keeps for a fusion that resumes with nobody's history left.
"""

from __future__ import annotations

import hashlib
import time

import msgspec

from swarm.kernel.messages import Estimate, decode

# the kinds senders keep of what they published (their history queryables)
BACKFILLED = ("rss", "estimate", "waypoint", "tick", "event", "control", "truth")


def identity(key: str, payload: bytes) -> bytes:
    """What tells a recorded bus message from another: a 128-bit digest of key and bytes
    (Python's hash() collides, and a collision would drop a message as a copy)."""
    h = hashlib.blake2b(key.encode(), digest_size=16)
    h.update(b"\0")
    h.update(payload)
    return h.digest()


class RunMemory:
    """What the recorder keeps in memory for a fusion that resumes after a crash which took
    the UAVs' histories with it (all of them down at once): every RSS sample and, per step,
    the samples the fusion's last estimate of it lists as fused."""

    def __init__(self):
        self.samples: dict[tuple[int, int], str] = {}
        self.fused: dict[int, list] = {}

    def take(self, kind: str, payload: bytes) -> None:
        try:
            if kind == "rss":
                d = msgspec.json.decode(payload)
                self.samples.setdefault((int(d["uav_id"]), int(d["seq"])), payload.decode())
            elif kind == "estimate":
                est = decode(payload, Estimate)  # (today's wire shape, or an earlier one)
                if est.sender == "fusion" and est.step >= 1:
                    self.fused[est.step] = [[f.uav_id, f.seq] for f in est.fused]
        except (msgspec.DecodeError, msgspec.ValidationError, KeyError, TypeError, ValueError,
                AttributeError):
            pass  # not the fusion's or a UAV's: nothing to resume from

    def answer(self) -> bytes:
        return msgspec.json.encode({"samples": list(self.samples.values()),
                                    "fused": {str(k): v for k, v in self.fused.items()}})


class _Request(msgspec.Struct):
    at_step: int = 0


def read_request(payload: bytes) -> int:
    """The number a backfill request carries (its ``at_step``; 0 when it has none)."""
    try:
        return msgspec.json.decode(payload, type=_Request).at_step
    except (msgspec.ValidationError, msgspec.DecodeError):
        return 0


def backfill_messages(session, keys, timeout: float = 3.0):
    """What the processes keep of what they published, as (key, bytes, log ns, None): every
    UAV's samples (its history queryable), the fusion's estimates and waypoints, and the
    launcher's events and controls (theirs), of the run whose ``Keys`` are ``keys``.

    A sample's bytes are re-encoded by the same encoder the UAV used, so they equal what it
    published (msgspec writes fields in order and floats as shortest round-trip); the
    fusion keeps its bytes as sent."""
    from swarm.kernel.bus import ask_all
    from swarm.kernel.messages import RssSample, encode

    out = []
    for reply in ask_all(session, keys.history("*"), timeout):
        if reply.ok is None:
            continue
        try:
            hist = msgspec.json.decode(reply.ok.payload.to_bytes())
            for s in hist.get("samples", []):
                sample = msgspec.convert(s, RssSample)
                out.append((keys.rss(sample.uav_id), encode(sample),
                            int(sample.t_wall * 1e9) or time.time_ns(), None))
            for text in hist.get("events", []):
                data = text.encode()
                t_wall = msgspec.json.decode(data).get("t_wall", 0)
                out.append((keys.event, data, int(t_wall * 1e9) or time.time_ns(),
                            None))
        except (msgspec.DecodeError, msgspec.ValidationError, AttributeError, TypeError):
            continue
    for reply in (r for key in (keys.fusion_history, keys.launcher_history)
                  for r in ask_all(session, key, timeout)):
        if reply.ok is None:
            continue
        try:
            for key, text in msgspec.json.decode(reply.ok.payload.to_bytes())["messages"]:
                data = text.encode()
                stamp = msgspec.json.decode(data)
                out.append((key, data, int(stamp.get("t_wall", 0) * 1e9) or time.time_ns(),
                            None))
        except (msgspec.DecodeError, KeyError, TypeError, ValueError, AttributeError):
            continue
    return out
