"""Role specs: one typed spec per role of a run (UAV, fusion, recorder, router), what the
service needs to run. The mission writes each process's spec to a file and starts the
service with ``--spec FILE`` (a process in another language gets the same file, through
``SWARM_SPEC``); the flags of ``swarm uav`` / ``swarm fusion`` / ... build the same spec
for people who start services by hand. One contract, defaults written once (here).

A spec is JSON (``write_spec`` / ``read_spec``); the scenario travels inside it whole (every
section, as the recording has it), so a spec file is all a service reads.
"""

from __future__ import annotations

import msgspec

from swarm.kernel.errors import UsageError

SPEC_ENV = "SWARM_SPEC"  # a native process's spec: the path of its JSON file
DEFAULT_DEADLINE_S = 10.0  # a step's samples are waited for this long (lockstep)
DEFAULT_LEASE_TTL_S = 3.0  # the leader's lease of fusion replicas: a failover takes ~this
LEASE_TTL_RANGE_S = (1.0, 30.0)  # etcd grants whole seconds, at least one; past 30 s a lost
# leader would stall the mission longer than the launcher waits for progress (60 s)


class Bus(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    """How a process joins the bus: Zenoh endpoints, or a whole Zenoh config file (TLS,
    access control: ``--secure``), which wins."""

    connect: list[str] = []
    listen: list[str] = []
    zenoh_config: str | None = None


class Time(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    """The mission's clock (``swarm.kernel.timemode``): lockstep (the fusion's estimates
    tick) or real time (each step at t0 + (k - 1) T / speed)."""

    realtime: bool = False
    speed: float = 1.0
    pace_s: float = 0.0  # lockstep: at most one step per pace_s (demo pacing)


class UavSpec(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    """One UAV: its id, where it starts, the scenario it flies and measures in."""

    role: str = "uav"
    run_id: str
    uav_id: int
    scenario: dict  # every section, as ``Scenario.to_dict`` gives it
    bus: Bus = msgspec.field(default_factory=Bus)
    time: Time = msgspec.field(default_factory=Time)
    start: tuple[float, float] | None = None  # default: the scenario's start of this id
    heading: float | None = None  # radians, counter-clockwise from +x (default: to the centre)
    source: tuple[float, float] | None = None  # the truth it measures (default: the seed's)
    journal: str | None = None  # where it keeps what it published (a restart reads it)
    clock_file: str | None = None  # a clock fault's offset (real time)
    exec: list[str] | None = None  # a program in another language (the stdio protocol)
    mutant: str | None = None  # a planted bug of the built-in (swarm mutants: a testing aid)


class Replica(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    """One fusion replica of several: elected through etcd, fenced by its lease's term."""

    etcd: str  # the members' client URLs, comma-separated
    replica: int = 1
    lease_ttl_s: float = DEFAULT_LEASE_TTL_S
    etcd_tls: tuple[str, str, str] | None = None  # (CA, certificate, key): https members


class FusionSpec(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    """The fusion: what it estimates and plans with, how it gathers a step."""

    role: str = "fusion"
    run_id: str
    scenario: dict
    estimator: str = "grid"
    planner: str = "fim"
    bus: Bus = msgspec.field(default_factory=Bus)
    time: Time = msgspec.field(default_factory=Time)
    expect: int = 0  # UAVs to wait for before step 1 (lockstep equals swarm sim)
    deadline_s: float = DEFAULT_DEADLINE_S
    converge_m: float | None = None
    wait_recorder_s: float = 0.0
    resume: bool = False  # a restarted fusion: from its journal and the UAVs' histories
    barrier_steps: list[int] = []  # lockstep: the fault scheduler's barriers
    message_faults: list[dict] = []  # what each message fault does (message_faults.from_entries)
    replica: Replica | None = None
    journal: str | None = None
    exec: list[str] | None = None  # a program in another language (the stdio protocol)
    mutant: str | None = None  # a planted bug of the built-in (swarm mutants: a testing aid)


class RecorderSpec(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    role: str = "recorder"
    run_id: str | None  # None: every run on the bus (swarm/**)
    scenario: dict
    output: str
    bus: Bus = msgspec.field(default_factory=Bus)
    estimator: str = "grid"
    planner: str = "fim"
    security: str = "open"
    faults_toml: str | None = None  # the schedule, kept in the recording
    backfill: bool = False
    continues: list[str] = []  # the run's earlier pieces
    publish_truth: bool = False
    foxglove: bool = True
    overwrite: bool = False
    run_options: str = "{}"  # what the run was asked beyond scenario and schedule (JSON)


class RouterSpec(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    role: str = "router"
    bus: Bus = msgspec.field(default_factory=Bus)
    lease_s: float | None = None
    log_denials: bool = False


SPECS = {"uav": UavSpec, "fusion": FusionSpec, "recorder": RecorderSpec, "router": RouterSpec}


def encode_spec(spec) -> bytes:
    return msgspec.json.format(msgspec.json.encode(spec), indent=1)


def write_spec(spec, path) -> None:
    """The spec as its process will read it (written whole: never half a file)."""
    from swarm.kernel.files import write_atomic

    write_atomic(path, encode_spec(spec).decode())


def read_spec(path, role: str):
    """The spec in ``path`` for ``role``: one line naming the file and the field otherwise."""
    try:
        data = open(path, "rb").read()
    except OSError as exc:
        raise UsageError(f"--spec {path}: {exc.strerror or exc}") from None
    try:
        spec = msgspec.json.decode(data, type=SPECS[role])
    except (msgspec.ValidationError, msgspec.DecodeError) as exc:
        raise UsageError(f"--spec {path}: not a {role} spec: {exc}") from None
    if spec.role != role:
        raise UsageError(f"--spec {path}: a spec of a {spec.role}, not of a {role}")
    return spec


def json_schema(role: str) -> dict:
    """The JSON Schema of a role's spec (the protocol page shows it)."""
    return msgspec.json.schema(SPECS[role])
