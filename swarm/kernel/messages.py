"""Typed bus messages: one msgspec class per kind, JSON on the wire, validated on receipt.

Every message carries ``run``, ``sender``, ``step`` and ``seq`` (a per-sender sequence
number, counted over everything that sender publishes) so that a recording can be checked for
loss. The JSON Schema of each kind, generated from the class, goes into the MCAP file.
Floats are written with the shortest repr that round-trips, so values cross the bus exactly.
"""

from __future__ import annotations

import math
import re

import msgspec

from swarm.kernel.errors import UsageError

SCHEMA_PREFIX = "swarm."


class Header(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    run: str
    sender: str
    step: int
    seq: int
    t_wall: float = 0.0  # sender's wall clock (s since the epoch) when it published


class RssSample(Header, kw_only=True):
    """One RSS sample of UAV ``uav_id`` at ``step``, with the pose it was taken at."""

    uav_id: int
    position: tuple[float, float]
    heading: float
    rss_db: float
    term: int = 0  # the leader's term whose waypoint it flew (0: a single fusion, no etcd)


class Waypoint(Header, kw_only=True):
    """Command for UAV ``uav_id``: be at ``waypoint`` with ``heading`` at ``step``. In
    lockstep it is also that UAV's tick: step ``step - 1`` is closed, and ``fused_seq`` names
    its sample fused there (one message a step for a UAV that was fused, however many fly)."""

    uav_id: int
    waypoint: tuple[float, float]
    heading: float
    term: int = 0  # the fusion leader's term (etcd's creation revision of its key): a fence
    fused_seq: int = 0  # the seq of this UAV's sample fused at step - 1 (0: none)
    mission_steps: int = 0  # the mission's last step (0: the scenario's; less: converged)
    since: int = 0  # the step whose close was this member's first word (see ``Tick``)


class Tick(Header, kw_only=True):
    """The fusion's word to UAV ``uav_id`` that step ``step`` is closed, when no waypoint
    says it (not fused there, a new member, the mission's end): a few dozen bytes, whatever
    the swarm's size. ``commanded``: a waypoint for the next step was sent too (a repeated
    tick), so wait for it. ``since``: a member gets a word (tick or waypoint) at every close
    from step ``since`` on; Zenoh orders per key, not across the two keys, so a UAV that
    finds one missing waits for it."""

    uav_id: int
    term: int = 0
    fused_seq: int = 0  # the seq of this UAV's sample fused at ``step`` (0: none)
    commanded: bool = False
    mission_steps: int = 0
    since: int = 0
    t0_wall: float = 0.0  # real-time mode: wall time of step 0


class FusedRef(msgspec.Struct):
    uav_id: int
    seq: int


Flat2x2 = tuple[float, float, float, float]  # a 2x2 matrix row by row: xx, xy, yx, yy


class Matrix2:
    """A flat-rows field read and set as a 2x2 tuple of rows (``Estimate.P``)."""

    def __init__(self, field: str):
        self.field = field

    def __get__(self, obj, owner=None):
        return self if obj is None else rows(getattr(obj, self.field))

    def __set__(self, obj, matrix) -> None:
        setattr(obj, self.field, flat(matrix))


class Estimate(Header, kw_only=True):
    """The fusion's state after step ``step``: enough to draw, check, and resume from.

    On the wire P and the information matrix are flat rows (``[xx, xy, yx, yy]``) and each
    fused sample an object: Foxglove's schema parser takes no array of arrays. ``P`` and
    ``information`` read them as 2x2 tuples; recordings of the earlier shape still decode
    (``decode``)."""

    estimate: tuple[float, float]
    P_flat: Flat2x2 = msgspec.field(name="P")
    information_flat: Flat2x2 = msgspec.field(name="information")  # paper eq. 14
    members: list[int]
    fused: list[FusedRef]  # the samples fused at this step (uav id, that UAV's seq)
    estimator: str
    planner: str
    rejected: dict[str, int] = {}  # counts of rejected inputs so far, by kind
    mission_steps: int = 0
    t0_wall: float = 0.0  # real-time mode: wall time of step 0
    # posterior (mean, sd) of each channel parameter the estimator does not know
    nuisance: dict[str, tuple[float, float]] = {}
    term: int = 0  # the leader's term (0: a single fusion, no etcd)

    P = Matrix2("P_flat")
    information = Matrix2("information_flat")


def rows(values) -> tuple[tuple[float, float], tuple[float, float]]:
    return (values[0], values[1]), (values[2], values[3])


def flat(matrix) -> Flat2x2:
    """A 2x2 matrix (nested sequences, a numpy array) as the wire's flat rows of floats."""
    return tuple(float(v) for row in matrix for v in row)[:4]


class Truth(Header, kw_only=True):
    """Ground truth: for recordings and reports only; the fusion never subscribes to it."""

    source: tuple[float, float]
    seed: int
    scenario: dict


class Event(Header, kw_only=True):
    """Joins, leaves, rejections, faults: human-readable ``text`` plus a machine ``kind``."""

    kind: str
    text: str
    detail: dict = {}


class Control(Header, kw_only=True):
    """The fault scheduler's handshake with a lockstep fusion: the fusion says it is about to
    start step ``at_step`` (``action`` "barrier") and waits for the launcher's "resume" of that
    step, so that a scheduled fault lands exactly between two steps."""

    action: str
    at_step: int
    # "resume" in lockstep: the UAVs whose tokens the scheduler sees once the barrier's faults
    # took effect (the fusion waits until it sees the same before it goes on), and those it
    # must not wait for (paused: members that send nothing until healed)
    members: list[int] = []
    excused: list[int] = []


KINDS = {"rss": RssSample, "waypoint": Waypoint, "tick": Tick, "estimate": Estimate,
         "truth": Truth, "event": Event, "control": Control}

_encoder = msgspec.json.Encoder()
_decoders = {cls: msgspec.json.Decoder(cls) for cls in KINDS.values()}


def encode(msg) -> bytes:
    return _encoder.encode(msg)


class _EstimateBefore(Header, kw_only=True, forbid_unknown_fields=True):
    """The estimate as recordings before version 0.2 hold it (nested P, fused as pairs)."""

    estimate: tuple[float, float]
    P: tuple[tuple[float, float], tuple[float, float]]
    information: tuple[tuple[float, float], tuple[float, float]]
    members: list[int]
    fused: list[tuple[int, int]]
    estimator: str
    planner: str
    rejected: dict[str, int] = {}
    mission_steps: int = 0
    t0_wall: float = 0.0
    nuisance: dict[str, tuple[float, float]] = {}
    term: int = 0


_before = msgspec.json.Decoder(_EstimateBefore)


def decode(data: bytes, cls):
    """Decode and validate; raises ``msgspec.ValidationError`` or ``DecodeError``. An
    estimate of the earlier wire shape is read as one of today's."""
    try:
        return _decoders[cls].decode(data)
    except msgspec.ValidationError as exc:
        if cls is not Estimate:
            raise
        error = exc
    try:
        old = _before.decode(data)
    except (msgspec.ValidationError, msgspec.DecodeError):
        raise error from None  # what is wrong with it as today's estimate
    fields = {f: getattr(old, f) for f in old.__struct_fields__
              if f not in ("P", "information", "fused")}
    return Estimate(**fields, P_flat=flat(old.P), information_flat=flat(old.information),
                    fused=[FusedRef(a, b) for a, b in old.fused])


class Stamp(msgspec.Struct):
    """Who sent a bus message and where in its sequence (any kind: the rest is not read)."""

    sender: str
    seq: int
    run: str = ""


_stamp = msgspec.json.Decoder(Stamp)


def read_stamp(payload: bytes) -> Stamp | None:
    """Sender and sequence number of a bus message, or None (about a microsecond: the
    recorder reads them from every message for its status)."""
    try:
        return _stamp.decode(payload)
    except (msgspec.ValidationError, msgspec.DecodeError):
        return None


def kind_of_key(key: str) -> str | None:
    """Message kind of a bus key ``swarm/<run>/...`` (None for keys we do not know)."""
    parts = key.split("/")
    if len(parts) < 3 or parts[0] != "swarm":
        return None
    tail = parts[2:]
    if len(tail) == 3 and tail[0] == "uav" and tail[2] in ("rss", "waypoint", "tick"):
        return tail[2]
    if tail == ["fusion", "estimate"]:
        return "estimate"
    if tail == ["truth"]:
        return "truth"
    if tail == ["event"]:
        return "event"
    if tail == ["control"]:
        return "control"
    return None


def schema_name(kind: str) -> str:
    return SCHEMA_PREFIX + KINDS[kind].__name__


JSON_SCHEMA_DIALECT = "http://json-schema.org/draft-07/schema#"


def portable_schema(cls) -> dict:
    """The JSON Schema of a message class in a form every consumer reads: draft-07 declared,
    an object at the root, every ``$ref`` inlined (Foxglove does not follow a root ``$ref``)
    and tuples as arrays of fixed length (Foxglove and draft-07 validators do not know
    2020-12's ``prefixItems``)."""
    raw = msgspec.json.schema(cls)
    defs = raw.get("$defs", {})

    def plain(node):
        if isinstance(node, list):
            return [plain(v) for v in node]
        if not isinstance(node, dict):
            return node
        if "$ref" in node:
            return plain(defs[node["$ref"].rsplit("/", 1)[1]])
        out = {k: plain(v) for k, v in node.items() if k not in ("$defs",)}
        if out.get("type") == "object" and "properties" not in out:
            out["properties"] = {}  # a free-form map (detail, scenario, counts): Foxglove
            # types an object by its properties map, and an empty one is a valid map
        if "prefixItems" in out:
            items = out.pop("prefixItems")
            out.pop("items", None)
            if all(i == items[0] for i in items):  # homogeneous: one item schema
                out["items"] = items[0]
            else:  # draft-07's tuple form
                out["items"] = items
                out["additionalItems"] = False
        return out

    schema = plain(raw)
    return {"$schema": JSON_SCHEMA_DIALECT, **schema}


def json_schema(kind: str) -> bytes:
    return msgspec.json.encode(portable_schema(KINDS[kind]))


def all_finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


class Sender:
    """Stamps outgoing messages of one process with run, sender and a running sequence."""

    def __init__(self, run: str, sender: str):
        self.run = run
        self.sender = sender
        self.seq = 0

    def next(self) -> int:
        self.seq += 1
        return self.seq


RUN_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


def check_run_id(run_id: str) -> str:
    """A run id is one key chunk of ``swarm/<run>/``: no '/', no Zenoh wildcard."""
    if not isinstance(run_id, str) or not RUN_ID_RE.match(run_id):
        raise UsageError(f"--run-id {run_id!r}: use 1-64 letters, digits, '_', '-' or '.'")
    return run_id
