"""A recording as the history of one run, decoded and checked like live input.

Every message on a bus key is decoded with the same typed schemas the services use
(``swarm.kernel.messages``) and kept only if it belongs to the run (its payload's ``run`` is
the run of its key) and comes from a sender allowed on that key (a UAV on its own RSS key,
the fusion on estimates and waypoints, the launcher or a recorder on the truth). What does not
is a ``Problem`` naming the topic and sequence number, never a silent skip and never a
traceback: analysis, re-fusion, checks and exports all read this one view.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import msgspec

from swarm.kernel.errors import RecordingError
from swarm.kernel.messages import (KINDS, Estimate, Event, RssSample, Truth, Waypoint, decode,
                                   kind_of_key)


class Liveliness(msgspec.Struct, forbid_unknown_fields=True):
    """A recorded liveliness change on ``swarm/<run>/alive/<role>/<id>``."""

    alive: bool


_liveliness = msgspec.json.Decoder(Liveliness)


@dataclass(frozen=True)
class Entry:
    """One accepted message: where and when it was recorded, and its typed content."""

    kind: str  # rss, waypoint, estimate, truth, event, alive
    topic: str
    log_time: int
    publish_time: int
    sequence: int
    msg: object


@dataclass(frozen=True)
class Problem:
    """A recorded message that is not part of the run's history, and why."""

    kind: str  # "unreadable" (not a valid message of its key) or "foreign" (not this run's)
    topic: str
    sequence: int
    log_time: int
    reason: str

    def __str__(self) -> str:
        return f"{self.topic} seq {self.sequence}: {self.reason}"


def run_of_topic(topic: str) -> str | None:
    parts = topic.split("/")
    return parts[1] if len(parts) >= 3 and parts[0] == "swarm" else None


def run_ids(rec) -> set[str]:
    """The run ids a recording holds: its metadata's, else those of its bus keys."""
    meta = rec.metadata.get("swarm.run", {}).get("run_id")
    if meta:
        return {meta}
    return {r for m in rec.messages if kind_of_key(m.topic) for r in [run_of_topic(m.topic)]
            if r}


def _sender_allowed(kind: str, msg, topic: str) -> str | None:
    """Why ``msg`` may not be on ``topic`` (None: it may)."""
    parts = topic.split("/")
    if kind == "rss":
        ok = parts[3] == str(msg.uav_id) and msg.sender == f"uav/{msg.uav_id}"
        return None if ok else f"sender {msg.sender!r} / uav {msg.uav_id} on this UAV's key"
    if kind in ("waypoint", "tick"):
        ok = parts[3] == str(msg.uav_id) and msg.sender == "fusion"
        return None if ok else f"{kind} from {msg.sender!r} for uav {msg.uav_id}"
    if kind == "estimate":
        return None if msg.sender == "fusion" else f"estimate from {msg.sender!r}"
    if kind == "truth":
        return None if msg.sender in ("launcher", "recorder") else \
            f"truth from {msg.sender!r}"
    if kind == "control":
        ok = (msg.action, msg.sender) in (("barrier", "fusion"), ("resume", "launcher"),
                                          ("backfill", "launcher"))
        return None if ok else f"control {msg.action!r} from {msg.sender!r}"
    return None  # events: any process may report one


@dataclass
class History:
    run_id: str | None
    entries: list[Entry] = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)

    @classmethod
    def of(cls, rec, run_id: str | None = None) -> "History":
        """The history of ``run_id`` (default: the recording's run) in ``rec``."""
        if run_id is None:
            ids = run_ids(rec)
            if len(ids) > 1:  # a recorder of swarm/**: the run with the most estimates
                counts = Counter(run_of_topic(m.topic) for m in rec.messages
                                 if m.topic.endswith("/fusion/estimate"))
                run_id = max(sorted(ids), key=lambda r: counts.get(r, 0))
            else:
                run_id = next(iter(ids), None)
        h = cls(run_id)
        for m in sorted(rec.messages, key=lambda m: m.log_time):
            h.add(m)
        return h

    def add(self, m) -> None:
        """Take one recorded (or live) message: into the history, or into the problems."""
        kind = kind_of_key(m.topic)
        alive = "/alive/" in m.topic and m.topic.startswith("swarm/")
        if kind is None and not alive:
            return  # derived channels (/viz), the recorder's own keys: not bus messages
        run = run_of_topic(m.topic)
        if run != self.run_id:
            self._problem("foreign", m, f"a message of run {run!r}")
            return
        if m.encoding != "json":
            self._problem("unreadable", m, f"encoding {m.encoding!r}, not json")
            return
        try:
            msg = _liveliness.decode(m.data) if alive else decode(m.data, KINDS[kind])
        except (msgspec.ValidationError, msgspec.DecodeError) as exc:
            what = "liveliness" if alive else KINDS[kind].__name__
            self._problem("unreadable", m, f"not a valid {what}: {str(exc)[:120]}")
            return
        if not alive:
            if msg.run != self.run_id:
                self._problem("foreign", m, f"payload of run {msg.run!r} on this run's key")
                return
            why = _sender_allowed(kind, msg, m.topic)
            if why is not None:
                self._problem("foreign", m, why)
                return
        self.entries.append(Entry("alive" if alive else kind, m.topic, m.log_time,
                                  m.publish_time, m.sequence, msg))

    def _problem(self, kind: str, m, reason: str) -> None:
        self.problems.append(Problem(kind, m.topic, m.sequence, m.log_time, reason))

    # -- views ------------------------------------------------------------------------------
    def of_kind(self, kind: str) -> list[Entry]:
        return [e for e in self.entries if e.kind == kind]

    def estimates(self) -> list[Entry]:
        """The fusion's estimates in recording order (a step's may be repeated for a joiner)."""
        return self.of_kind("estimate")

    def last_estimate_per_step(self) -> dict[int, Estimate]:
        """Step -> the last estimate of that step (steps >= 1)."""
        out: dict[int, Estimate] = {}
        for e in self.estimates():
            if e.msg.step >= 1:
                out[e.msg.step] = e.msg
        return dict(sorted(out.items()))

    def samples(self) -> dict[tuple[int, int], RssSample]:
        """RSS samples by (uav id, seq): the first of any repeats, the one a fusion would
        have accepted."""
        out: dict[tuple[int, int], RssSample] = {}
        for e in self.of_kind("rss"):
            out.setdefault((e.msg.uav_id, e.msg.seq), e.msg)
        return out

    def waypoints(self) -> dict[tuple[int, int], Waypoint]:
        """Waypoints by (step, uav id): of several for one, the one of the highest term (the
        leader's, whose orders a UAV follows), the last recorded of those."""
        out: dict[tuple[int, int], Waypoint] = {}
        for e in self.of_kind("waypoint"):
            key = (e.msg.step, e.msg.uav_id)
            if key not in out or e.msg.term >= out[key].term:
                out[key] = e.msg
        return out

    def truth(self) -> Truth | None:
        t = self.of_kind("truth")
        return t[0].msg if t else None

    def events(self) -> list[Event]:
        return [e.msg for e in self.of_kind("event")]

    def scenario(self, rec=None):
        """The scenario the run ran with (its truth message, else the recording's metadata),
        or None. A recorded scenario that does not validate is a RecordingError."""
        from swarm.kernel.scenario import ScenarioError, from_dict, from_toml

        truth = self.truth()
        try:
            if truth is not None and truth.scenario:
                return from_dict(truth.scenario, "recorded scenario")
            toml = (rec.metadata if rec is not None else {}).get(
                "swarm.scenario", {}).get("toml")
            if toml:
                return from_toml(toml, "recorded scenario")
        except ScenarioError as exc:
            raise RecordingError(f"{getattr(rec, 'path', 'recording')}: {exc}") from None
        return None
