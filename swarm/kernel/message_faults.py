"""Message-level faults, decided by the run's seed: what the fusion does to a UAV's samples
as they enter it, while a ``drop``, ``duplicate``, ``reorder`` or ``late`` fault holds.

The packet-level kinds (loss, bandwidth, delay) hit whichever packets happen to be on the
wire; these hit messages by identity: whether sample (uav, seq) is dropped is a pure
function of (seed, fault, uav, seq), and when a held one is delivered is a step, so a
lockstep run with them gives the same history every time. Pure: no I/O, no Zenoh.

- ``drop``: ``percent`` of the target's samples never reach the gate;
- ``duplicate``: ``percent`` of them reach it twice (the second is refused as a duplicate);
- ``reorder``: the samples of each ``window`` steps are held until the window's last step
  (so all but its last arrive after the steps they were for);
- ``late``: each is delivered ``steps`` steps after its own.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

KINDS = ("drop", "duplicate", "reorder", "late")


@dataclass(frozen=True)
class MessageFault:
    index: int
    kind: str
    uavs: frozenset[int] | None  # None: every UAV's samples (target "fusion")
    step: int
    until: int  # first step it no longer holds
    percent: float = 100.0
    window: int = 2
    steps: int = 1

    def holds(self, uav: int, step: int) -> bool:
        return self.step <= step < self.until and (self.uavs is None or uav in self.uavs)


def from_entries(entries: list[dict], uavs: int, end: int) -> list[MessageFault]:
    """The message faults of a validated schedule's entries (others are not ours)."""
    out = []
    for i, e in enumerate(entries, 1):
        if e.get("kind") not in KINDS:
            continue
        targets = e["target"] if isinstance(e["target"], list) else [e["target"]]
        ids: set[int] | None = set()
        for t in targets:
            if t in ("fusion", "uav/*"):
                ids = None if t == "fusion" else set(range(1, uavs + 1)) | (ids or set())
                if ids is None:
                    break
            else:
                ids.add(int(t[4:]))
        out.append(MessageFault(i, e["kind"], None if ids is None else frozenset(ids),
                                int(e["step"]), int(e.get("until_step", end + 1)),
                                float(e.get("percent", 100.0)), int(e.get("window", 2)),
                                int(e.get("steps", 1))))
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
        """(copies to hand over now: 0, 1 or 2; what was done; the step to hold it to)."""
        for f in self.faults:
            if not f.holds(uav, step):
                continue
            if f.kind == "drop" and chance(self.seed, f.index, uav, seq) < f.percent / 100:
                return 0, f"drop:{f.index}", None
            if f.kind == "duplicate" and chance(self.seed, f.index, uav, seq) < f.percent / 100:
                return 2, f"duplicate:{f.index}", None
            if f.kind == "late":
                return 0, f"late:{f.index}", step + f.steps
            if f.kind == "reorder":
                last = f.step + ((step - f.step) // f.window + 1) * f.window - 1
                return 0, f"reorder:{f.index}", min(last, f.until - 1)
        return 1, None, None

    def hold(self, due: int, seq: int, item) -> None:
        self.held.append((due, -seq, seq, item))  # a window's newest first

    def due(self, step: int) -> list:
        """Held items whose step has come (newest first within a step)."""
        ready = sorted((x for x in self.held if x[0] <= step), key=lambda x: x[:3])
        self.held = [x for x in self.held if x[0] > step]
        return [x[3] for x in ready]
