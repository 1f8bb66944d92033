"""A fault schedule (``swarm run --faults FILE.toml``): what to do to which process, when, and
until when. Pure: parsing and validation, no processes.

```toml
[[fault]]
step = 8             # lockstep: applied before step 8 is fused (real time: at_s = 12.5)
kind = "kill"
target = "uav/2"     # uav/J, a list of them, "uav/*", "fusion", "recorder", "router"
until_step = 14      # windowed kinds end here (or for_s); a kill with until_step restarts then
```

Every entry is checked before anything starts; a bad one is a ``UsageError`` naming the entry
and the field. Times: in lockstep an entry has ``step`` (and ``until_step`` or ``for_s``); in
real time ``at_s`` (seconds after the mission's t0) and ``for_s``. The fusion drives lockstep
steps, so a window on the fusion (or the router, without which nothing moves) is given in
seconds (``for_s``): its steps would never come.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from swarm.kernel import toml_files
from swarm.kernel.errors import UsageError
from swarm.kernel.filekeys import FileKey
from swarm.runtime.faults import kinds as registry
from swarm.runtime.faults.kinds.base import is_number, target_class

CORE_TARGETS = ("fusion", "recorder", "router")
REPLICA_TARGETS = ("fusion/leader", "fusion/standby")  # with --fusion-replicas: who, when
TIME_FIELDS = ("step", "until_step", "at_s", "for_s")
ENTRY_KEYS = {  # of every [[fault]] table, besides its kind's own (swarm reference files)
    "kind": FileKey("string", "the fault kind (its own keys below)"),
    "target": FileKey("string or list of strings",
                      "uav/J, a list of them, uav/*, fusion, recorder, router; over hosts "
                      "host/NAME; with replicas fusion/leader, fusion/standby, etcd/J"),
    "step": FileKey("integer", "lockstep: the fault applies before this step", None),
    "until_step": FileKey("integer", "lockstep: its window ends before this step", None),
    "at_s": FileKey("number", "real time: seconds after the fusion's t0 it applies", None),
    "for_s": FileKey("number", "seconds its window lasts (either mode)", None),
}


@dataclass(frozen=True)
class Fault:
    """One entry of the schedule, targets expanded to process names (uav/J, fusion, ...)."""

    index: int  # 1-based position in the file, as errors and events name it
    kind: str
    targets: tuple[str, ...]
    step: int | None = None
    until_step: int | None = None
    at_s: float | None = None
    for_s: float | None = None
    params: dict = field(default_factory=dict)
    raw: dict = field(default_factory=dict)  # the entry as written (carried by its events)

    @property
    def windowed(self) -> bool:
        return self.until_step is not None or self.for_s is not None

    @property
    def network(self) -> bool:
        return registry.get(self.kind).network

    def describe(self) -> str:
        when = (f"step {self.step}" if self.step is not None else f"{self.at_s:g} s")
        end = (f" until step {self.until_step}" if self.until_step is not None else
               f" for {self.for_s:g} s" if self.for_s is not None else "")
        extra = "".join(f" {k}={v}" for k, v in self.params.items())
        return f"{self.kind} {','.join(self.targets)}{extra} at {when}{end}"


@dataclass(frozen=True)
class Schedule:
    faults: tuple[Fault, ...]
    source: str = "faults"
    text: str = ""  # the file as read, recorded in the MCAP metadata

    @property
    def kinds(self) -> set[str]:
        return {f.kind for f in self.faults}

    @property
    def in_fusion(self) -> bool:
        """Some of its kinds are applied by the fusion (it gets their faults)."""
        return self.any_kind("in_fusion")

    def any_kind(self, capability: str) -> bool:
        """Some fault of it is of a kind with ``capability`` (an attribute of ``FaultKind``:
        ``needs_clock_file``, ``needs_injector``, ...)."""
        return registry.any_with(capability, self.kinds)

    @property
    def barrier_steps(self) -> list[int]:
        """Lockstep steps before which the fusion waits for the scheduler."""
        steps = set()
        for f in self.faults:
            steps.add(f.step)
            if f.until_step is not None:
                steps.add(f.until_step)
        return sorted(s for s in steps if s is not None)


def _fail(source: str, i: int, kind, field_name: str, what: str):
    label = f"fault {i}" + (f" ({kind})" if isinstance(kind, str) else "")
    raise UsageError(f"{source}: {label}: {field_name} {what}")


def expand_targets(target, uavs: int, source: str, i: int, kind, hosts=(),
                   field_name: str = "target") -> tuple[str, ...]:
    """``uav/J``, a list of them, ``uav/*`` (every UAV of the mission), a core process, or
    (a run over a cluster) ``host/NAME`` and ``host/*``."""
    items = target if isinstance(target, list) else [target]
    if not items:
        _fail(source, i, kind, field_name, "is an empty list")
    out: list[str] = []
    for t in items:
        if not isinstance(t, str):
            _fail(source, i, kind, field_name, f"must be a string or a list of strings, not "
                                               f"{t!r}")
        if t.startswith("host/"):
            if not hosts:
                _fail(source, i, kind, field_name, f"{t!r}: host targets need a cluster "
                                                   "(swarm run --hosts FILE)")
            if t == "host/*":
                out += [f"host/{h}" for h in hosts]
            elif t[5:] in hosts:
                out.append(t)
            else:
                _fail(source, i, kind, field_name, f"{t!r} is not a host of the cluster "
                                                   f"({', '.join(hosts)})")
        elif t == "uav/*":
            out += [f"uav/{j}" for j in range(1, uavs + 1)]
        elif t in CORE_TARGETS or t in REPLICA_TARGETS:
            out.append(t)
        elif t == "etcd" and field_name == "peers":
            out.append(t)  # every member of the replicas' etcd (a partition's peers)
        elif t.startswith("etcd/") and t[5:].isdigit() and 1 <= int(t[5:]) <= 9:
            out.append(f"etcd/{int(t[5:])}")  # a member of the replicas' etcd
        elif t.startswith("uav/") and t[4:].isdigit() and 1 <= int(t[4:]) <= uavs:
            out.append(f"uav/{int(t[4:])}")
        else:
            tail = "recorder, router or host/NAME" if hosts else "recorder or router"
            _fail(source, i, kind, field_name, f"{t!r} is not uav/1..uav/{uavs}, uav/*, "
                                               f"fusion, {tail}")
    if len(set(out)) != len(out):
        _fail(source, i, kind, field_name, "names a process twice")
    return tuple(out)


def parse(data: dict, *, uavs: int, steps: int, realtime: bool, source: str = "faults",
          text: str = "", hosts: tuple[str, ...] = ()) -> Schedule:
    """A validated schedule from the TOML's data (``[[fault]]`` tables)."""
    if not isinstance(data, dict) or set(data) - {"fault"}:
        extra = sorted(set(data) - {"fault"}) if isinstance(data, dict) else []
        raise UsageError(f"{source}: unknown key {extra[0]!r} (a schedule is [[fault]] tables)"
                         if extra else f"{source}: not a fault schedule")
    entries = data.get("fault", [])
    if not isinstance(entries, list):
        raise UsageError(f"{source}: 'fault' must be an array of tables ([[fault]])")
    if not entries:  # a run "with faults" that has none would pass for a tested one
        raise UsageError(f"{source}: no [[fault]] entry: an empty schedule tests nothing "
                         "(leave --faults out for a run without faults)")
    faults = []
    for i, e in enumerate(entries, 1):
        if not isinstance(e, dict):
            _fail(source, i, None, "entry", "must be a table")
        kind = e.get("kind")
        if kind is None:
            _fail(source, i, None, "kind", "is missing")
        known = registry.names()
        if kind not in known:
            _fail(source, i, None, "kind", f"{kind!r} is not one of {', '.join(known)}")
        spec = registry.get(kind)
        allowed = {*ENTRY_KEYS, *(q.name for q in spec.params)}
        for k in e:
            if k not in allowed:
                _fail(source, i, kind, k, f"is not a field of a {kind} fault")
        if "target" not in e:
            _fail(source, i, kind, "target", "is missing")
        targets = expand_targets(e["target"], uavs, source, i, kind, hosts)
        params = _params(e, kind, source, i, uavs, hosts)
        times = _times(e, kind, targets, source, i, steps=steps, realtime=realtime)
        _kind_rules(kind, targets, times, realtime, source, i)
        broken = registry.get(kind).param_rules(targets, params)
        if broken is not None:
            _fail(source, i, kind, *broken)
        faults.append(Fault(index=i, kind=kind, targets=targets, params=params, raw=dict(e),
                            **times))
    _refuse_overlaps(faults, source, realtime)
    return Schedule(tuple(faults), source, text)


def _span(f: Fault, target: str, realtime: bool) -> tuple[float, float]:
    """When ``f`` holds ``target``: [start, end) in steps (lockstep) or seconds (real
    time). A for_s window in lockstep holds at least the step it starts at; a kill or stop
    without a window holds a UAV to the end, a core process not at all (the supervisor
    restarts it at once)."""
    start = f.at_s if realtime else f.step
    if f.until_step is not None:
        return start, f.until_step
    if f.for_s is not None:
        return start, start + (f.for_s if realtime else 1)
    return start, (math.inf if target.startswith("uav/") else start)


def _footprint(f: Fault, target: str) -> set[str]:
    """What ``f`` acts on through ``target``: the process, its link for a link fault, and
    every link for a link fault on the router."""
    if not registry.get(f.kind).network:
        return {target}
    return {target, "link:*" if target == "router" else f"link:{target}"}


def _shared(fa: set[str], fb: set[str]) -> set[str]:
    """What two footprints have in common ("link:*" shares every link)."""
    links_a = {x for x in fa if x.startswith("link:")}
    links_b = {x for x in fb if x.startswith("link:")}
    every = "link:*" in links_a | links_b and links_a and links_b
    return (fa & fb) | ({"link:*"} if every else set())


def _refuse_overlaps(faults: list[Fault], source: str, realtime: bool) -> None:
    """Two windows on one process (or link) at once would end each other early (the first
    heal undoes both): refused, naming both entries."""
    held = [(f, _span(f, t, realtime), _footprint(f, t)) for f in faults for t in f.targets
            if registry.get(f.kind).window != "never"]
    for n, (a, (a0, a1), fa) in enumerate(held):
        for b, (b0, b1), fb in held[n + 1:]:
            common = _shared(fa, fb)
            if common and a is not b and a0 < b1 and b0 < a1:
                what = sorted(x for x in common if not x.startswith("link:")) or ["a link"]
                unit = "s" if realtime else "step"
                raise UsageError(f"{source}: faults {a.index} ({a.kind}) and {b.index} "
                                 f"({b.kind}) both hold {what[0]} at {unit} {max(a0, b0):g}: "
                                 "one fault per process at a time (end one window before "
                                 "the next starts)")


def _params(e: dict, kind: str, source: str, i: int, uavs: int, hosts=()) -> dict:
    out = registry.get(kind).defaults()
    for q in registry.get(kind).params:
        v = e.get(q.name)
        if v is None:
            if q.required:
                _fail(source, i, kind, q.name, "is missing")
            continue
        if q.type == "targets":  # a list of the run's targets, checked as targets are
            out[q.name] = list(expand_targets(v, uavs, source, i, kind, hosts, q.name))
            continue
        why = q.problem(v)
        if why is not None:
            _fail(source, i, kind, q.name, why)
        out[q.name] = v
    return out


def _times(e: dict, kind: str, targets, source: str, i: int, *, steps: int,
           realtime: bool) -> dict:
    step, until, at_s, for_s = (e.get(k) for k in TIME_FIELDS)
    if realtime:
        if step is not None or until is not None:
            _fail(source, i, kind, "step" if step is not None else "until_step",
                  "is a lockstep time; a real-time run takes at_s and for_s")
        if at_s is None:
            _fail(source, i, kind, "at_s", "is missing (seconds after the mission starts)")
        if not is_number(at_s) or at_s < 0:
            _fail(source, i, kind, "at_s", f"must be a number of seconds >= 0, got {at_s!r}")
    else:
        if at_s is not None:
            _fail(source, i, kind, "at_s", "is a real-time time; a lockstep run takes step "
                                           "(and until_step or for_s)")
        if step is None:
            _fail(source, i, kind, "step", "is missing")
        if not is_number(step, integer=True) or not 1 <= step <= steps:
            _fail(source, i, kind, "step", f"must be a step of the mission (1..{steps}), "
                                           f"got {step!r}")
        if until is not None:
            if not is_number(until, integer=True):
                _fail(source, i, kind, "until_step", f"must be an integer, got {until!r}")
            if until <= step:
                _fail(source, i, kind, "until_step", f"{until} ends the window before it "
                                                     f"starts (step {step})")
            if until > steps:
                _fail(source, i, kind, "until_step", f"{until} is past the mission's last "
                                                     f"step ({steps})")
            if any(t in ("fusion", "router") or t.startswith(("fusion/", "etcd/"))
                   for t in targets) and \
                    registry.get(kind).window != "never":
                _fail(source, i, kind, "until_step", "cannot end a window on the "
                      f"{'fusion' if 'fusion' in targets else 'router'}: it drives the "
                      "steps (give for_s, in seconds)")
    if for_s is not None:
        if until is not None:
            _fail(source, i, kind, "for_s", "and until_step both end the window: give one")
        if not is_number(for_s) or not 0 < for_s <= 3600:
            _fail(source, i, kind, "for_s", f"must be a number of seconds in (0, 3600], "
                                            f"got {for_s!r}")
    return {"step": step, "until_step": until, "at_s": at_s, "for_s": for_s}


def _kind_rules(kind: str, targets, times: dict, realtime: bool, source: str, i: int) -> None:
    spec = registry.get(kind)
    windowed = times["until_step"] is not None or times["for_s"] is not None
    end_field = "until_step" if times["until_step"] is not None else "for_s"
    if spec.window == "required" and not windowed:
        _fail(source, i, kind, "until_step" if not realtime else "for_s",
              "is missing: every fault of this kind is healed when its window ends")
    if spec.window == "never" and windowed:
        _fail(source, i, kind, end_field, spec.no_window_reason or "is not for this kind")
    if spec.realtime_only and not realtime:
        _fail(source, i, kind, "kind", spec.realtime_only)
    if spec.lockstep_only and realtime:
        _fail(source, i, kind, "kind", spec.lockstep_only)
    if any(target_class(t) not in spec.targets for t in targets):
        _fail(source, i, kind, "target", spec.target_rule or
              f"a {kind} fault is for {', '.join(spec.targets)}")
    broken = spec.rules(tuple(targets), windowed, realtime)
    if broken is not None:
        _fail(source, i, kind, *broken)


def load(path, *, uavs: int, steps: int, realtime: bool, hosts: tuple[str, ...] = ()) -> Schedule:
    """Read and validate a schedule file (every error one line, exit 2); ``hosts``: the
    cluster's host names (a run over several machines)."""
    from pathlib import Path

    p = Path(path)
    text = toml_files.read_text(p, "fault schedule", UsageError)
    data = toml_files.parse(text, str(p), UsageError)
    return parse(data, uavs=uavs, steps=steps, realtime=realtime, source=str(p), text=text,
                 hosts=hosts)


def to_toml(faults: list[dict]) -> str:
    """A schedule file from entries (the chaos generator's output): stable, byte for byte."""
    lines = []
    for e in faults:
        lines.append("[[fault]]")
        for k, v in e.items():
            lines.append(f"{k} = {toml_files.literal(v)}")
        lines.append("")
    return "\n".join(lines)
