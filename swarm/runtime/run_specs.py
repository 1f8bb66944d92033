"""The role specs of one run's processes (``swarm.kernel.specs``), made once and written where
each process reads them: the mission's spec folder here, or a host's run directory (a cluster
run). A service is started as ``swarm uav --spec FILE`` / ``swarm fusion --spec FILE``; how
it reaches the bus (endpoints, its network namespace's link, --secure's configuration) is
the launcher's, given on the same command line, and wins over the spec's.

``--uav-exec``, ``--fusion-exec`` (and the scenario's or the cluster file's ``[exec]``) put
a program of another language in a UAV's or the fusion's place: its spec carries the
program's command line, and the service is its adapter (the stdio protocol v1).
"""

from __future__ import annotations

import shlex
from dataclasses import dataclass, field
from typing import Callable

from swarm.kernel.errors import UsageError
from swarm.kernel.specs import FusionSpec, RecorderSpec, Replica, Time, UavSpec, encode_spec

NATIVE = "native:"  # a program that joins the bus itself ($SWARM_SPEC): no adapter


@dataclass
class Programs:
    """Which UAVs and fusion are programs of another language (argv lists), and which speak
    the native protocol themselves."""

    uav: list[str] | None = None  # every UAV without its own
    uavs: dict[int, list[str]] = field(default_factory=dict)  # UAV J's own
    fusion: list[str] | None = None
    native: set[str] = field(default_factory=set)  # child names started bare

    def of_uav(self, j: int) -> list[str] | None:
        return self.uavs.get(j, self.uav)

    @property
    def any(self) -> bool:
        return bool(self.uav or self.uavs or self.fusion)


def parse_programs(uav_exec=(), fusion_exec=None, defaults: dict | None = None,
                   uavs: int = 0, source: str = "--uav-exec") -> Programs:
    """``--uav-exec 'CMD'`` (every UAV), ``--uav-exec '3:CMD'`` (UAV 3; repeatable),
    ``--fusion-exec 'CMD'``; ``defaults`` (the scenario's or cluster file's ``[exec]``:
    ``uav``, ``fusion``, ``uav/J``) fill in what the flags leave. A command starting
    ``native:`` joins the bus itself. One line naming the flag for a bad one."""
    p = Programs()
    entries = [(k, v, "[exec]") for k, v in (defaults or {}).items()]
    entries += [("uav", v, source) for v in uav_exec or ()]
    if fusion_exec:
        entries.append(("fusion", fusion_exec, "--fusion-exec"))
    for key, text, where in entries:
        if key == "uav" and where == source and ":" in text.split()[0] and \
                text.split(":", 1)[0].isdigit():
            j, text = text.split(":", 1)
            key = f"uav/{int(j)}"
        native = text.strip().startswith(NATIVE)
        argv = shlex.split(text.strip()[len(NATIVE):] if native else text)
        if not argv:
            raise UsageError(f"{where}: {text!r} is no command")
        if key == "fusion":
            p.fusion = argv
            if native:
                p.native.add("fusion")
        elif key == "uav":
            p.uav = argv
            if native:
                p.native.add("uav")
        elif key.startswith("uav/") and key[4:].isdigit():
            j = int(key[4:])
            if uavs and not 1 <= j <= uavs:
                raise UsageError(f"{where}: uav {j}: the run has UAVs 1..{uavs}")
            p.uavs[j] = argv
            if native:
                p.native.add(f"uav-{j}")
        else:
            raise UsageError(f"{where}: {key!r} is not uav, uav/J or fusion")
    return p


@dataclass
class RunSpecs:
    """Makes and writes the specs of a mission's UAVs and fusion. ``write(name, data)``
    puts a spec where its process will read it and returns that path."""

    run_id: str
    scenario: object
    args: object  # the run's options (time mode, fusion loop, estimator and planner)
    write: Callable[[str, bytes], str]
    programs: Programs = field(default_factory=Programs)
    barrier_steps: tuple[int, ...] = ()
    message_faults: list = field(default_factory=list)
    uav_mutant: str | None = None  # a planted bug (swarm mutants: a testing aid)
    fusion_mutant: str | None = None

    def time(self) -> Time:
        a = self.args
        return Time(realtime=bool(a.realtime), speed=float(a.speed), pace_s=float(a.pace))

    def uav(self, j: int) -> list[str]:
        """The command line (after ``swarm``) of UAV ``j``."""
        from swarm.kernel.channel import draw_source
        from swarm.kernel.scenario import start_position

        sc = self.scenario
        start = start_position(sc, j)
        spec = UavSpec(run_id=self.run_id, uav_id=j, scenario=sc.to_dict(), time=self.time(),
                       start=start, heading=sc.start_heading(start),
                       source=tuple(float(v) for v in draw_source(sc.run.seed, sc.area)),
                       exec=self.programs.of_uav(j), mutant=self.uav_mutant)
        # (the id on the command line too: what ps, swarm lab status and people read)
        return ["uav", "--id", str(j), "--spec", self.write(f"uav-{j}", encode_spec(spec))]

    def fusion(self, name: str = "fusion", *, expect: int = 0, resume: bool = False,
               replica: Replica | None = None) -> list[str]:
        a = self.args
        spec = FusionSpec(run_id=self.run_id, scenario=self.scenario.to_dict(),
                          estimator=a.estimator, planner=a.planner, time=self.time(),
                          expect=expect, deadline_s=float(a.deadline), converge_m=a.converge_m,
                          resume=resume, barrier_steps=list(self.barrier_steps),
                          message_faults=list(self.message_faults), replica=replica,
                          exec=self.programs.fusion, mutant=self.fusion_mutant)
        return ["fusion", "--spec", self.write(name, encode_spec(spec))]

    def recorder(self, output: str, *, security: str, run_options: str, backfill: bool = False,
                 continues=(), faults_toml: str | None = None) -> list[str]:
        """The command line of the run's recorder writing ``output`` (a new piece after
        ``continues``, which it reads first, when it replaces a dead one: ``backfill``)."""
        a = self.args
        spec = RecorderSpec(run_id=self.run_id, scenario=self.scenario.to_dict(),
                            output=output, estimator=a.estimator, planner=a.planner,
                            security=security, faults_toml=faults_toml, backfill=backfill,
                            continues=list(continues), run_options=run_options)
        return ["record", "--spec", self.write("recorder", encode_spec(spec))]

    def native(self, name: str) -> bool:
        """Whether child ``name`` is a program that joins the bus itself."""
        kind = name.split("-")[0]
        return name in self.programs.native or (kind == "uav" and "uav" in
                                                self.programs.native and
                                                int(name[4:]) not in self.programs.uavs)

    def native_argv(self, name: str) -> list[str]:
        if name.startswith("uav-"):
            return self.programs.of_uav(int(name[4:]))
        return self.programs.fusion

    def native_spec(self, name: str, args, connect: list[str], zenoh_config, env) -> str:
        """The spec ``args`` names, rewritten for a node that joins the bus itself: the
        endpoints (or --secure's config), its journal and clock file; its path."""
        from swarm.kernel.specs import Bus, read_spec

        path = args[list(args).index("--spec") + 1]
        spec = read_spec(path, name.split("-")[0])
        spec.bus = Bus(connect=connect, zenoh_config=zenoh_config)
        spec.journal = env.get("SWARM_JOURNAL")
        if hasattr(spec, "clock_file"):
            spec.clock_file = env.get("SWARM_CLOCK_FILE")
        return self.write(name, encode_spec(spec))


def specs_for(run_id: str, scenario, args, write, programs: Programs, schedule) -> RunSpecs:
    """A mission's specs: its schedule's barriers (lockstep) and message faults in the
    fusion's."""
    entries = []
    if schedule is not None and schedule.in_fusion:
        from swarm.kernel import toml_files
        from swarm.runtime.faults.kinds.message import fusion_entries

        path = args.faults
        entries = fusion_entries(list(toml_files.parse(
            toml_files.read_text(path, "fault schedule", UsageError), str(path),
            UsageError).get("fault", [])))
    barriers = tuple(schedule.barrier_steps) if (
        schedule is not None and not args.realtime) else ()
    mutant = getattr(args, "mutant", None)
    role = mutant_role(mutant) if mutant else None
    return RunSpecs(run_id, scenario, args, write, programs, barriers, entries,
                    uav_mutant=mutant if role == "uav" else None,
                    fusion_mutant=mutant if role == "fusion" else None)


def mutant_role(name: str) -> str:
    """Whether a planted bug is the UAV's or the fusion's (one line for an unknown one)."""
    from agents.mutants import MUTANTS as UAV
    from fusion.mutants import MUTANTS as FUSION

    if name in UAV:
        return "uav"
    if name in FUSION:
        return "fusion"
    raise UsageError(f"--mutant {name}: no such mutant ({', '.join(sorted({*UAV, *FUSION}))})")


def programs_of(args, scenario, replicas: int, more: dict | None = None):
    """--uav-exec / --fusion-exec (over the scenario's [exec], and ``more``: a cluster
    file's): the UAVs and fusion that are programs of other languages."""
    programs = parse_programs(getattr(args, "uav_exec", None) or (),
                              getattr(args, "fusion_exec", None),
                              {**scenario.exec.entries(), **(more or {})},
                              scenario.uavs.count)
    if programs.fusion and replicas > 1:
        raise UsageError("--fusion-exec with --fusion-replicas: a program of another "
                         "language runs as the one fusion (replicas are the built-in's)")
    return programs
