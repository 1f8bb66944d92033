"""Message-level faults, decided by the run's seed: what the fusion does to a UAV's samples
as they enter it, while a message fault holds (the kinds of scope "message",
``swarm.runtime.faults.kinds``: each says what it does in these terms, so nothing here knows
a kind by name).

Packet-level faults hit whichever packets happen to be on the wire; these hit messages by
identity: whether sample (uav, seq) is hit is a pure function of (seed, fault, uav, seq), and
when a held one is delivered is a step, so a lockstep run with them gives the same history
every time. Pure: no I/O, no Zenoh.

A fault hits ``percent`` of the samples it holds; a hit sample is handed to the gate
``copies`` times now (0: never, 2: twice), or held ``late_steps`` steps, or held to the last
step of its block of ``block_steps`` steps (the block's newest first).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass


@dataclass(frozen=True)
class MessageFault:
    index: int  # its place in the schedule, as its events say it
    name: str  # its kind, as the fusion's message-fault events call what it did
    uavs: frozenset[int] | None  # None: every UAV's samples (target "fusion")
    step: int
    until: int  # first step it no longer holds
    percent: float = 100.0  # the share of the samples it holds that it hits (the seed's pick)
    copies: int = 0  # a hit sample, handed over now: 0 (not), 1, 2 (twice)
    late_steps: int = 0  # a hit sample held this many steps (0: not held so)
    block_steps: int = 0  # hit samples held to the last step of their block of this many

    def holds(self, uav: int, step: int) -> bool:
        return self.step <= step < self.until and (self.uavs is None or uav in self.uavs)


def from_entries(entries: list[dict], uavs: int, end: int) -> list[MessageFault]:
    """The message faults of the fusion's spec (``swarm.runtime.faults.kinds.message``'s
    ``fusion_entries``: the schedule's, each as what it does)."""
    out = []
    for e in entries:
        targets = e["target"] if isinstance(e["target"], list) else [e["target"]]
        ids: set[int] | None = set()
        for t in targets:
            if t in ("fusion", "uav/*"):
                ids = None if t == "fusion" else set(range(1, uavs + 1)) | (ids or set())
                if ids is None:
                    break
            else:
                ids.add(int(t[4:]))
        out.append(MessageFault(int(e["index"]), str(e["name"]),
                                None if ids is None else frozenset(ids), int(e["step"]),
                                int(e.get("until_step", end + 1)),
                                float(e.get("percent", 100.0)), int(e.get("copies", 0)),
                                int(e.get("late_steps", 0)), int(e.get("block_steps", 0))))
    return out


def chance(seed: int, index: int, uav: int, seq: int) -> float:
    """A number in [0, 1) fixed by the sample's identity, the fault and the run's seed."""
    h = hashlib.blake2b(f"{seed}:{index}:{uav}:{seq}".encode(), digest_size=8).digest()
    return int.from_bytes(h, "big") / 2 ** 64


class Filter:
    """What a receiver does with each incoming sample: ``deliveries(uav, seq, step, now)``
    gives [(the step at which to hand it to the gate, what was done)]; ``due(now)`` the held
    ones whose step has come, in the order they are to be handed over."""

    def __init__(self, faults: list[MessageFault], seed: int):
        self.faults = faults
        self.seed = seed
        self.held: list[tuple[int, int, int, object]] = []  # (due step, order, seq, item)

    def __bool__(self) -> bool:
        return bool(self.faults)

    def deliveries(self, uav: int, seq: int, step: int) -> tuple[int, str | None, int | None]:
        """(copies to hand over now: 0, 1 or 2; what was done, ``name:index``; the step to
        hold it to)."""
        for f in self.faults:
            if not f.holds(uav, step):
                continue
            if f.percent < 100 and chance(self.seed, f.index, uav, seq) >= f.percent / 100:
                continue  # not one it hits
            what = f"{f.name}:{f.index}"
            if f.late_steps:
                return 0, what, step + f.late_steps
            if f.block_steps:
                last = f.step + ((step - f.step) // f.block_steps + 1) * f.block_steps - 1
                return 0, what, min(last, f.until - 1)
            return f.copies, what, None
        return 1, None, None

    def hold(self, due: int, seq: int, item) -> None:
        self.held.append((due, -seq, seq, item))  # a window's newest first

    def due(self, step: int) -> list:
        """Held items whose step has come (newest first within a step)."""
        ready = sorted((x for x in self.held if x[0] <= step), key=lambda x: x[:3])
        self.held = [x for x in self.held if x[0] > step]
        return [x[3] for x in ready]
