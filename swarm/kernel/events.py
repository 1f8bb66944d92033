"""Typed events: one struct per event kind, the ``detail`` of an ``Event`` on the bus.

On the wire an event's detail stays a JSON object (recordings of every version read the
same); here each kind declares its fields, with their types. Whoever says an event builds
its detail through ``detail_for`` (an undeclared field of a declared kind is a bug, found
where it is made; a plug-in's own kind passes untyped), and whoever reads one (the checker,
reports) gets the struct back with ``detail_of``: fields, never dictionary keys. The bus
reference shows each kind's schema.
"""

from __future__ import annotations

import msgspec


class Detail(msgspec.Struct, kw_only=True, omit_defaults=True):
    """What every event's detail is: typed fields, absent when unset. Reading ignores
    fields it does not know (a recording of another version may carry more)."""


class Fault(Detail):
    """A fault: one the schedule applies (index, entry, targets, action: its kind), or a
    child of the run that died when nobody asked it to (child, code)."""

    index: int | None = None
    entry: dict | None = None
    targets: list[str] | None = None
    action: str | None = None
    lane: str | None = None
    color: str | None = None
    traits: list[str] | None = None  # its kind's: ends_process, forges, instant
    resolved: list[str] | None = None
    child: str | None = None
    code: int | None = None
    seen_at: float | None = None  # when the launcher saw the child gone (wall clock)
    planned: bool | None = None


class Heal(Detail):
    """The end of fault ``index``: healed (or the mission over first, ``mission_over``)."""

    index: int
    entry: dict | None = None
    targets: list[str] = []
    action: str | None = None
    mission_over: bool = False


class FaultFailed(Detail):
    """Fault ``index``'s injector exited with ``code`` before its heal."""

    index: int
    code: int | None = None


class FaultWait(Detail):
    """A fault's ``target`` did not come up or go down in time; the run went on."""

    target: str


class Restart(Detail):
    """A ``child`` of the run restarted (``planned``: the schedule asked for it)."""

    child: str
    code: int | None = None
    planned: bool | None = None


class Join(Detail):
    """A UAV joined: its own word (``position``) or the fusion's (``uav``)."""

    position: list[float] | None = None  # a UAV's own word: where it is
    uav: int | None = None  # the fusion's: who joined


class Leave(Detail):
    """UAV ``uav`` left (its liveliness token went away)."""

    uav: int


class Bye(Detail):
    """A sender's last word: how many messages it ``sent`` (this one included), how many
    it rejected."""

    sent: int  # messages its sender published over the run, this one included
    rejected: int | dict[str, int] | None = None


class Reject(Detail):
    """A message refused (``reason``), the ``count`` so far of that reason."""

    reason: str
    count: int
    key: str | None = None


class Clip(Detail):
    """A UAV flew a command for ``for_step`` clipped to what it can fly (``reason``)."""

    reason: str
    for_step: int


class Loiter(Detail):
    """A UAV had no command for ``for_step`` and loitered."""

    for_step: int


class Late(Detail):
    """The fusion's deadline passed without a sample from ``uavs``."""

    uavs: list[int]


class Infeasible(Detail):
    """No heading set keeps every pair in range for ``for_step``; ``pairs``: the
    [a, b, distance] outside."""

    for_step: int
    pairs: list[list[float]] = []


class MessageFault(Detail):
    """A message fault ``action`` (fault ``index``) done to UAV ``uav``'s sample ``seq``."""

    index: int
    action: str
    uav: int
    seq: int
    for_step: int
    due_step: int | None = None


class Start(Detail):
    """The fusion is up: its ``members``, whether ``resumed``, its floating-point
    ``numerics``, its ``program`` when foreign."""

    members: list[int] = []
    resumed: bool = False
    numerics: str | None = None
    program: list[str] = []  # a fusion in another language: its command line


class Resume(Detail):
    """The fusion resumed at ``step`` from ``uavs`` histories (and the recorder),
    ``missing`` samples nowhere."""

    step: int
    uavs: int
    recorder: bool
    missing: int
    garbled: int = 0


class Barrier(Detail):
    """A lockstep barrier that went on without its resume (``at_step``) or its members."""

    at_step: int | None = None
    members: list[int] | None = None
    expected: list[int] | None = None


class Converged(Detail):
    """The estimate's uncertainty fell under the convergence radius."""


class Standby(Detail):
    """Fusion replica ``replica`` is up as a standby."""

    replica: int
    numerics: str | None = None


class StandbyGap(Detail):
    """A standby behind the leader (at ``leader_step``) catches up."""

    leader_step: int


class StandbyDiverged(Detail):
    """A standby re-fused step ``step_of`` to ``mine``, the leader had ``leader``."""

    step_of: int
    mine: list[float]
    leader: list[float]


class Leader(Detail):
    """Replica ``replica`` leads, term ``term``, with its lease ``ttl`` and step ``deadline``."""

    replica: int
    term: int
    ttl: float | None = None
    deadline: float | None = None
    deposed: int | None = None  # the term whose lease it ended (its leader gone from the bus)


class Fenced(Detail):
    """A leader of ``term`` stopped leading at ``step``: a newer term holds the lease."""

    term: int
    step: int


DETAILS: dict[str, type[Detail]] = {
    "fault": Fault, "heal": Heal, "fault-failed": FaultFailed, "fault-wait": FaultWait,
    "restart": Restart, "join": Join, "leave": Leave, "bye": Bye, "reject": Reject,
    "clip": Clip, "loiter": Loiter, "late": Late, "infeasible": Infeasible,
    "message-fault": MessageFault, "start": Start, "resume": Resume, "barrier": Barrier,
    "converged": Converged, "standby": Standby, "standby-gap": StandbyGap,
    "standby-diverged": StandbyDiverged, "leader": Leader, "fenced": Fenced}

def detail_for(kind: str, **fields) -> dict:
    """The detail of a ``kind`` event, checked against its struct: a JSON object. A kind
    this module does not declare (a plug-in's own, such as a fault kind's) passes as given,
    untyped: its readers are its own."""
    cls = DETAILS.get(kind)
    if cls is None:
        return msgspec.to_builtins(fields)
    unknown = sorted(set(fields) - set(cls.__struct_fields__))
    if unknown:
        raise ValueError(f"event kind {kind!r} declares no field {', '.join(unknown)}")
    return msgspec.to_builtins(msgspec.convert(fields, cls, strict=False))


def detail_of(event) -> Detail | None:
    """The typed detail of a recorded ``Event`` (None: a kind this version does not know,
    or a detail that is not what its kind declares: a foreign or damaged one)."""
    cls = DETAILS.get(event.kind)
    if cls is None or not isinstance(event.detail, dict):
        return None
    try:
        return msgspec.convert(event.detail, cls, strict=False)
    except (msgspec.ValidationError, TypeError):
        return None


def json_schemas() -> dict[str, dict]:
    """Each kind's detail as a JSON Schema (the bus reference)."""
    return {kind: msgspec.json.schema(cls) for kind, cls in sorted(DETAILS.items())}
