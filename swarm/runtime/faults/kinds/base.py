"""What a fault kind is: one class per kind, in a module of its own, like a Jepsen nemesis
package. The class declares everything the rest of the code base asks about the kind: its
parameters, targets, window rule, probe, injection and heal, how chaos draws it (on one machine
and over a cluster), how the timeline draws it, and its capabilities (the class attributes
below: ``scope``, ``cluster``, ``cluster_only``, ``realtime_only``, ``needs_clock_file``, ...).

No code that runs faults names a kind outside this package: the schedule's validation
(``swarm.runtime.faults.schedule``), chaos (``chaos``), the nemesis (``nemesis``), a run's set
up (``swarm.runtime.fault_setup``, ``hosts_mission``, ``cluster_faults``), the fusion's message
faults (``message.fusion_entries``) and the commands' help ask the registry (``get(name)``,
``kinds_with(capability)``, ``kinds_where(test)``); the timeline reads the lane a kind's fault
puts its targets in from the fault's event. (Readers of recordings, ``logs/`` and
``swarm/view``, know the kinds a recording names, older ones too.)
``tests/fault/test_kind_names.py`` keeps it so.

Adding a kind: a module in this package (or one named in ``$SWARM_FAULT_KINDS``) with a
``FaultKind`` subclass decorated ``@register``, setting the attributes and hooks it needs;
then an effect test in ``tests/fault/test_kinds.py``. That is all when the kind acts through
what the ``FaultHost`` already offers and needs only capabilities that exist. A kind that
needs more adds it once, where it belongs: a new way to act on processes, links or hosts is
a method of the ``FaultHost`` protocol (``swarm.runtime.faults.host``) and of both its
implementations (``fault_setup.RunFaultHost``, ``cluster_faults.ClusterFaultHost``); a new
need of a run's set up (a file, a probe, a helper process) is a capability declared here
and asked where that set up is done; a new thing the fusion does to samples is a field of
``swarm.kernel.message_faults.MessageFault``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

TARGET_CLASSES = ("uav", "fusion", "recorder", "router")  # and "host" (a cluster run)


def is_number(v, integer: bool = False) -> bool:
    """A finite number (an int when ``integer``), never a bool."""
    if isinstance(v, bool):
        return False
    if integer:
        return isinstance(v, int)
    return isinstance(v, (int, float)) and math.isfinite(v)


@dataclass(frozen=True)
class Param:
    """A typed parameter of a kind: ``number`` or ``integer`` within [lo, hi] (``lo_open``:
    lo excluded; ``nonzero``: 0 refused), or one of ``choices``."""

    name: str
    doc: str
    type: str = "number"  # number, integer, choice, targets (a list of the run's targets)
    required: bool = False
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    nonzero: bool = False
    choices: tuple = ()
    default: object = None
    unit: str = ""

    def problem(self, v) -> str | None:
        """Why ``v`` is not a valid value (None: it is), as the schedule's error says it."""
        if self.type == "choice":
            return None if v in self.choices else f"{v!r} is not one of {', '.join(self.choices)}"
        ok = is_number(v, integer=self.type == "integer")
        if ok and self.lo is not None:
            ok = v > self.lo if self.lo_open else v >= self.lo
        if ok and self.hi is not None:
            ok = (abs(v) if self.nonzero else v) <= self.hi
        if ok and self.nonzero:
            ok = v != 0
        return None if ok else f"must be {self.describe()}, got {v!r}"

    def describe(self) -> str:
        if self.type == "targets":
            return "a list of targets (host/NAME, uav/J)"
        if self.type == "choice":
            return f"one of {', '.join(self.choices)}"
        what = "an integer" if self.type == "integer" else "a number"
        unit = f" {self.unit}" if self.unit else ""
        if self.nonzero:
            return f"a non-zero number of{unit or ' seconds'} in [-{self.hi:g}, {self.hi:g}]"
        left = "(" if self.lo_open else "["
        return f"{what} in {left}{self.lo:g}, {self.hi:g}]{unit}"


class FaultKind:
    """The base of every kind. A subclass sets the class attributes and overrides the hooks
    it needs; ``apply``/``heal`` act through the run's ``FaultHost``
    (``swarm.runtime.faults.host``) and return the liveliness waits (role id, present) that
    must hold before the step goes on (lockstep)."""

    name: ClassVar[str]
    doc: ClassVar[str] = ""
    params: ClassVar[tuple[Param, ...]] = ()
    window: ClassVar[str] = "optional"  # "required" (healed when it ends), "optional", "never"
    no_window_reason: ClassVar[str] = ""  # what the schedule says to a window on a "never" kind
    targets: ClassVar[tuple[str, ...]] = TARGET_CLASSES  # the target classes it accepts
    target_rule: ClassVar[str] = ""  # the schedule's error for a target it does not accept
    # what it acts on: a "process" (signals), a "link" (each process in its own network
    # namespace; over --hosts the hosts' links), a "machine" (a host of the cluster), or a
    # "message" (a UAV's samples as they enter the fusion)
    scope: ClassVar[str] = "process"
    realtime_only: ClassVar[str] = ""  # non-empty: why lockstep cannot have it
    lockstep_only: ClassVar[str] = ""  # non-empty: why real time cannot have it
    in_fusion: ClassVar[bool] = False  # applied by the fusion (``message_effect``)
    relayed: ClassVar[bool] = False  # needs every link through a relay (delay)
    hits_core: ClassVar[bool] = False  # chaos may draw the fusion or the recorder as target
    cluster: ClassVar[bool] = False  # works over --hosts (the cluster's FaultHost does it)
    cluster_only: ClassVar[bool] = False  # acts on machines: only over --hosts
    downs_host: ClassVar[bool] = False  # over --hosts: every swarm process of its host dies
    hosts_rank: ClassVar[int | None] = None  # chaos --hosts draws it, in this order (None: not)
    hits_leader: ClassVar[bool] = False  # chaos --hosts, replicas: it may hit the leader's host
    needs_clock_file: ClassVar[bool] = False  # the UAVs read a clock offset from a file
    needs_netem: ClassVar[bool] = False  # over --hosts, its hosts are probed for netem first
    needs_injector: ClassVar[bool] = False  # starts ``swarm inject`` (--secure: a certificate)
    reproducible: ClassVar[bool] = True  # same seed, same history in lockstep
    rank: ClassVar[int] = 100  # where chaos's list of kinds has it (then by name)
    restarts: ClassVar[bool] = False  # its heal starts processes again (never past the end)
    silences: ClassVar[bool] = False  # a UAV target stays a member but sends nothing (pause)
    lane: ClassVar[str | None] = "degraded"  # timeline: dead, paused, cut, degraded; None: a mark
    color: ClassVar[str] = "#fb8c00"  # timeline: the band of its windows

    @property
    def network(self) -> bool:
        """It acts on links: a local run puts each process in its own network namespace."""
        return self.scope == "link"

    @property
    def on_hosts(self) -> bool:
        """Over --hosts it acts on hosts (their links, or the machines): its targets are
        host/NAME, or fusion/leader and fusion/standby (that replica's host, asked when the
        fault applies)."""
        return self.scope in ("link", "machine")

    @property
    def traits(self) -> list[str]:
        """What a reader of a recording needs to know of the kind (its fault events say
        it: the checker and the viewer may not ask this registry): ``ends_process`` (a
        process it hits is gone), ``forges`` (it puts forged messages on the targets' keys),
        ``instant`` (a moment, no window)."""
        return [t for t, has in (("ends_process", self.lane == "dead"),
                                 ("forges", self.needs_injector),
                                 ("instant", self.window == "never")) if has]

    # -- the schedule ---------------------------------------------------------------------
    def defaults(self) -> dict:
        return {p.name: p.default for p in self.params if p.default is not None}

    def rules(self, targets: tuple[str, ...], windowed: bool, realtime: bool):
        """Extra rules of this kind: (field, what is wrong) or None."""
        return None

    def param_rules(self, targets: tuple[str, ...], params: dict):
        """Rules between this kind's parameters and its targets: (field, what) or None."""
        return None

    # -- this machine ---------------------------------------------------------------------
    def probe(self) -> str | None:
        """Why this machine cannot inject this kind (None: it can)."""
        return None

    # -- injection ------------------------------------------------------------------------
    def apply(self, host, fault, target: str, state) -> list[tuple[str, bool]]:
        """Inject ``fault`` on ``target``. ``state`` (the nemesis's record of the open
        fault) takes helper processes in ``state.procs``: the fault is over when they end."""
        raise NotImplementedError

    def heal(self, host, fault, target: str) -> list[tuple[str, bool]]:
        return []

    def needs_backfill(self, fault) -> bool:
        """Whether, once healed, the recorder must be asked for what it missed meanwhile."""
        return any(t in ("recorder", "router") for t in fault.targets)

    # -- the fusion (``in_fusion`` kinds) ---------------------------------------------------
    def message_effect(self, params: dict) -> dict:
        """What the fusion does to a sample this fault holds, given the fault's parameters
        (defaults filled in): fields of ``swarm.kernel.message_faults.MessageFault``."""
        raise NotImplementedError(f"fault kind {self.name}: in_fusion without message_effect")

    # -- chaos ----------------------------------------------------------------------------
    def draw(self, rng, period_s: float) -> dict:
        """The parameters of a random fault of this kind (chaos), from ``rng``."""
        return {}

    def draw_over_hosts(self, rng, hosts: list[str], uavs: int) -> dict:
        """Chaos over a cluster (``hosts_rank``): the target (and parameters) of a random
        fault of this kind, from ``rng``. By default a host of the cluster."""
        return {"target": f"host/{rng.choice(hosts)}"}


def target_class(target: str) -> str:
    if target.startswith(("uav/", "host/", "fusion/", "etcd/")):
        return target.split("/", 1)[0]
    return target


def host_name(target: str) -> str:
    """``host/NAME`` -> NAME."""
    return target[5:]


def uav_id(target: str) -> int:
    return int(target[4:])


def child_name(target: str) -> str:
    """Schedule target -> launcher child name (uav/2 -> uav-2)."""
    return target.replace("/", "-")
