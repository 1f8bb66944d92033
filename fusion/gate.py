"""Admission control for RSS samples arriving on the bus. Pure: no Zenoh here.

Every sample is decoded against its schema and checked before it can reach the estimator.
A rejected sample is counted by kind and described in one line; it leaves the estimate
exactly as if it had never been sent.
"""

from __future__ import annotations

import math
from collections import Counter

import msgspec

from swarm.kernel.messages import RssSample, decode

RSS_RANGE_DB = (-300.0, 200.0)  # physically possible received powers, generously
POSITION_LIMIT_M = 1e7  # beyond this a position is garbage (10 000 km)
JUMP_TOLERANCE = 1.01  # a UAV may not move faster than its speed (plus 1 %)

REJECT_KINDS = ("malformed", "schema", "non_finite", "out_of_range", "jump", "duplicate",
                "stale", "future", "spoofed", "unknown_sender", "wrong_run")


class Rejected(Exception):
    def __init__(self, kind: str, text: str):
        super().__init__(text)
        self.kind = kind


class SampleGate:
    """Checks of one fusion service; remembers each UAV's last accepted sequence and pose."""

    def __init__(self, run_id: str, step_m: float):
        self.run = run_id
        self.step_m = step_m
        self.counts: Counter = Counter()
        self._last_seq: dict[int, int] = {}
        self.highest_seq: dict[int, int] = {}  # of each UAV ever (kept when it leaves)
        self._last_pose: dict[int, tuple[int, tuple[float, float]]] = {}

    def check(self, key: str, payload: bytes, current_step: int, members) -> RssSample:
        """The validated sample, or raise ``Rejected`` (and count it)."""
        try:
            return self._check(key, payload, current_step, members)
        except Rejected as exc:
            self.counts[exc.kind] += 1
            raise

    def _check(self, key, payload, current_step, members) -> RssSample:
        try:
            s = decode(payload, RssSample)
        except msgspec.ValidationError as exc:  # (a subclass of DecodeError: catch it first)
            if "out of range" in str(exc):  # 1e999: JSON's only way to say inf
                raise Rejected("non_finite", f"infinite number on {key}: {exc}") from None
            raise Rejected("schema", f"schema violation on {key}: {exc}") from None
        except msgspec.DecodeError as exc:
            # Python's json writes NaN and Infinity as bare tokens, which JSON does not have
            if "out of range" in str(exc) or b"NaN" in payload or b"Infinity" in payload:
                raise Rejected("non_finite", f"infinite number on {key}: {exc}") from None
            raise Rejected("malformed", f"not JSON on {key}: {exc}") from None
        parts = key.split("/")
        key_id = parts[3] if len(parts) > 3 else ""
        if s.run != self.run:
            raise Rejected("wrong_run", f"sample of run {s.run!r} on {key}")
        if key_id != str(s.uav_id) or s.sender != f"uav/{s.uav_id}":
            raise Rejected("spoofed", f"sender {s.sender!r} / uav {s.uav_id} on key {key}")
        if s.uav_id not in members:
            raise Rejected("unknown_sender", f"uav {s.uav_id} has no liveliness token")
        if not all(math.isfinite(v) for v in (s.rss_db, s.heading, *s.position)):
            raise Rejected("non_finite", f"uav {s.uav_id}: NaN/inf in sample {s.seq}")
        if not (RSS_RANGE_DB[0] <= s.rss_db <= RSS_RANGE_DB[1]) or any(
                abs(v) > POSITION_LIMIT_M for v in s.position):
            raise Rejected("out_of_range", f"uav {s.uav_id}: rss {s.rss_db} dB / position "
                                           f"{s.position} out of range")
        last = self._last_seq.get(s.uav_id)
        if last is not None and s.seq <= last:
            raise Rejected("duplicate", f"uav {s.uav_id}: seq {s.seq} after {last}")
        if s.step < current_step:
            raise Rejected("stale", f"uav {s.uav_id}: sample for step {s.step}, fusing "
                                    f"{current_step}")
        if s.step > current_step + 1:
            raise Rejected("future", f"uav {s.uav_id}: sample for step {s.step}, fusing "
                                     f"{current_step}")
        prev = self._last_pose.get(s.uav_id)
        if prev is not None:
            steps = max(s.step - prev[0], 1)
            d = math.hypot(s.position[0] - prev[1][0], s.position[1] - prev[1][1])
            if d > JUMP_TOLERANCE * self.step_m * steps + 1.0:
                raise Rejected("jump", f"uav {s.uav_id}: moved {d:.0f} m in {steps} step(s), "
                                       f"max {self.step_m * steps:.0f} m")
        return s

    def accept(self, s: RssSample) -> None:
        """Remember an accepted sample (only then: a rejected one must leave no trace)."""
        self._last_seq[s.uav_id] = s.seq
        self.highest_seq[s.uav_id] = max(s.seq, self.highest_seq.get(s.uav_id, 0))
        self._last_pose[s.uav_id] = (s.step, s.position)

    def forget(self, uav_id: int) -> None:
        """A UAV left: a restarted process with the same id starts its sequence afresh."""
        self._last_seq.pop(uav_id, None)
