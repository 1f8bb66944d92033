"""What the checks read: one run's history and what is known about the file it came from.

A ``RunView`` is built from a recording (``RunView.of(rec)``) or in memory (tests build
histories message by message), so every invariant can be shown to fail without a run. The
derived views that several checks share (fault windows, liveliness spans, the last estimate
of each step) are computed once here.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field
from functools import cached_property

from logs.fault_traits import traits_of
from logs.history import History
from swarm.kernel.events import detail_of
from swarm.kernel.keys import Keys

SLACK_S = 2.0  # how long a token change may take to reach the fusion's member list
BLIND_TARGETS = ("recorder", "router")  # faults that leave the recording blind for a while


@dataclass
class FaultSlot:
    """The launcher's events about one schedule entry."""

    fault: object = None  # the first ``fault`` event (an Entry), or None
    heal: object = None
    failed: list = field(default_factory=list)


@dataclass
class RunView:
    history: History
    scenario: object  # swarm.kernel.scenario.Scenario, or None when none was recorded
    schedule: list[dict] | None = None  # the recorded schedule's entries (None: no schedule)
    schedule_error: str | None = None  # why the recorded schedule could not be read
    footer_seen: bool = True  # the file (every piece) was finished by its writer
    cut: str | None = None  # why reading stopped before a footer
    damaged: list[str] = field(default_factory=list)  # damaged parts, one sentence each
    path: str = "recording"
    missing_pieces: list[int] = field(default_factory=list)  # piece numbers not given
    earlier_cuts: list[str] = field(default_factory=list)  # cut pieces a later one continues
    gaps: list[tuple[float, float]] = field(default_factory=list)  # between a cut piece's
    # last record and the next piece's first live token: liveliness unseen (log time, ns)
    numerics: tuple[str, ...] = ()  # fingerprints the fusion(s) reported (fusion.numerics)

    @classmethod
    def of(cls, rec) -> "RunView":
        from logs.analysis import history_of
        from swarm.kernel import toml_files

        h = history_of(rec)
        entries, error = None, None
        text = rec.metadata.get("swarm.faults", {}).get("toml")
        if text:
            try:
                entries = list(toml_files.parse(text, "metadata", ValueError).get("fault", []))
            except (ValueError, AttributeError) as exc:
                error = f"the recorded schedule is not valid: {exc}"
        pieces = rec.pieces or [rec]
        numbers = sorted(_piece_number(r) for r in pieces)
        last = pieces[-1]  # a cut before a later piece is that piece's to continue
        return cls(history=h, scenario=h.scenario(rec), schedule=entries, schedule_error=error,
                   footer_seen=last.footer_seen, cut=last.cut,
                   damaged=[str(d) for d in rec.damaged], path=str(rec.path),
                   missing_pieces=[n for n in range(1, numbers[-1]) if n not in numbers],
                   earlier_cuts=[f"{r.path.name}: {r.cut or 'no footer'}" for r in pieces[:-1]
                                 if not r.footer_seen],
                   gaps=_piece_gaps(pieces), numerics=_numerics(h))

    @property
    def run(self) -> str | None:
        return self.history.run_id

    @cached_property
    def keys(self) -> Keys:
        """The run's keys, that a violation names."""
        return Keys(self.run)

    @property
    def whole(self) -> bool:
        """Every byte of the recording was read: nothing is missing for want of the file."""
        return self.footer_seen and not self.damaged

    @cached_property
    def ests(self) -> dict:
        return self.history.last_estimate_per_step()

    @cached_property
    def samples(self) -> dict:
        return self.history.samples()

    @cached_property
    def first_estimate_time(self) -> dict[int, int]:
        out: dict[int, int] = {}
        for e in self.history.estimates():
            out.setdefault(e.msg.step, e.log_time)
        return out

    @cached_property
    def fault_events(self) -> dict[int, FaultSlot]:
        out: dict[int, FaultSlot] = defaultdict(FaultSlot)
        for e in self.history.of_kind("event"):
            ev = e.msg
            index = getattr(detail_of(ev), "index", None) if ev.sender == "launcher" else None
            if index is None:
                continue
            slot = out[index]
            if ev.kind in ("fault", "heal") and getattr(slot, ev.kind) is None:
                setattr(slot, ev.kind, e)
            elif ev.kind == "fault-failed":
                slot.failed.append(e)
        return dict(out)

    @cached_property
    def blind_windows(self) -> list[tuple[float, float]]:
        """Log-time windows in which a fault on the recorder or the router kept the recording
        from seeing liveliness changes as they happened: from the fault to its heal. A kill
        of the recorder is not one: its piece ends there, and the gap to the next piece is
        measured from the pieces themselves (``gaps``)."""
        out = []
        for slot in self.fault_events.values():
            d = detail_of(slot.fault.msg) if slot.fault is not None else None
            targets = set(d.targets or []) if d is not None else set()
            if not targets & set(BLIND_TARGETS):
                continue
            f = slot.fault
            if "ends_process" in traits_of(d) and targets <= {"recorder"} and self.gaps:
                continue
            end = slot.heal.log_time if slot.heal is not None else math.inf
            out.append((f.log_time, end))
        for e in self.history.of_kind("event"):  # a recorder that died: until it was back
            d = detail_of(e.msg) if e.msg.sender == "launcher" else None
            if e.msg.kind == "fault" and d is not None and d.child == "recorder":
                start = d.seen_at * 1e9 if d.seen_at is not None else e.log_time
                out.append((min(start, e.log_time), e.log_time))
        return out

    @property
    def unseen_windows(self) -> list[tuple[float, float]]:
        """Every log-time window whose liveliness changes the recording cannot show."""
        return self.blind_windows + self.gaps

    def blind_at(self, t: float) -> bool:
        """At ``t`` the recording did not see the tokens (an estimate then is unknown)."""
        return any(a <= t <= b for a, b in self.unseen_windows)

    def near_unseen(self, t: float, slack_s: float = SLACK_S) -> bool:
        """Within ``slack_s`` of a window the recording did not see: a token change in it
        may reach an estimate at ``t`` (the fusion's member list lags by up to the slack).
        What looks wrong there is unknown, not a violation; what looks right stays ok."""
        s = slack_s * 1e9
        return any(a - s <= t <= b + s for a, b in self.unseen_windows)

    @cached_property
    def token_spans(self) -> dict[int, list[list[float]]]:
        """uav id -> [[up, down], ...] in log time (down = inf while it holds the token)."""
        out: dict[int, list[list[float]]] = defaultdict(list)
        for e in self.history.of_kind("alive"):
            role = e.topic.split("/alive/", 1)[1]
            if not role.startswith("uav/") or not role[4:].split("/")[0].isdigit():
                continue
            spans = out[int(role[4:].split("/")[0])]
            if e.msg.alive:
                if not spans or spans[-1][1] != math.inf:
                    spans.append([e.log_time, math.inf])
            elif spans and spans[-1][1] == math.inf:
                spans[-1][1] = e.log_time
        return dict(out)

    @cached_property
    def injected_uavs(self) -> set[int]:
        """UAVs whose keys a fault forged samples on (its event says its kind forges)."""
        out = set()
        for slot in self.fault_events.values():
            d = detail_of(slot.fault.msg) if slot.fault is not None else None
            if "forges" not in traits_of(d):
                continue
            for t in d.targets or []:
                if t == "uav/*":
                    out |= {s.uav_id for s in self.samples.values()}
                elif isinstance(t, str) and t.startswith("uav/") and t[4:].isdigit():
                    out.add(int(t[4:]))
        return out


def _piece_gaps(pieces) -> list[tuple[float, float]]:
    """For each piece cut before its footer and continued by a next one: from the last
    record it kept to the next piece's first liveliness record (what flew by then was
    backfilled from journals, tokens are not). A next piece's recorder starts by recording
    every token alive then, and the end of those the pieces before it held that are gone
    (``logs.recorder``): past the gap, the tokens are seen again."""
    out = []
    for r, nxt in zip(pieces, pieces[1:]):
        if r.footer_seen:
            continue
        last = max((m.log_time for m in r.messages), default=-math.inf)
        back = min((m.log_time for m in nxt.messages if "/alive/" in m.topic),
                   default=math.inf)
        out.append((last, back))
    return out


def _piece_number(rec) -> int:
    """Which piece of its run a file is (1 for a first piece, or one from before pieces
    were numbered)."""
    n = rec.metadata.get("swarm.run", {}).get("piece", "1")
    return int(n) if n.isdigit() and int(n) >= 1 else 1


def step_ranges(steps) -> str:
    """[3, 4, 5, 9] -> '3-5, 9'."""
    groups: list[list[int]] = []
    for k in sorted(steps):
        if groups and k == groups[-1][1] + 1:
            groups[-1][1] = k
        else:
            groups.append([k, k])
    return ", ".join(f"{a}-{b}" if a != b else f"{a}" for a, b in groups)


def _numerics(h) -> tuple[str, ...]:
    """The floating-point fingerprints the fusion's replicas said they compute with."""
    said = (detail_of(e) for e in h.events()
            if e.sender == "fusion" and e.kind in ("start", "standby"))
    return tuple(sorted({d.numerics for d in said if d is not None and d.numerics}))
