"""A mission's life cycle on this machine: its files and lock, its bus link, its processes
and their supervisor, its faults; then its summary.

``Mission.run`` is the sequence of named steps below (the command ``swarm run`` parses the
arguments, builds one, runs it and prints its summary); the supervision of children (restarts
of a dead fusion or recorder) is ``swarm.runtime.supervisor.Supervisor``, the faults
``swarm.runtime.fault_setup``.
"""

from __future__ import annotations

import json
import signal
import sys
import time
from pathlib import Path

from swarm.kernel.messages import check_run_id
from swarm.runtime.ending import Ending
from swarm.runtime.run_files import RunFiles
from swarm.runtime.run_metrics import LiveMetrics
from swarm.runtime.run_options import check_options, run_options
from swarm.runtime.run_specs import programs_of
from swarm.runtime.run_summary import summarize
from swarm.runtime.uav_start import start_uavs

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def keeps_journal(name: str) -> bool:
    """The children that journal what they publish, kept when they die (UAVs, fusions)."""
    return name.startswith(("uav-", "fusion"))


class Mission:
    """One mission's processes on this machine (or against --connect), from claiming its
    files to its summary, made of components: its metrics (``live``), its fusion replicas
    (``replica_set``, with replicas), its end (``ending``). ``progress(title, total, enabled)`` is a context manager giving an
    ``advance(step, info=)`` (the command layer's progress bar); ``viewer(launcher, run_id,
    say)`` starts a viewer beside the run (``--view``)."""

    def __init__(self, args, scenario, progress, viewer=None):
        from swarm.kernel.keys import Keys
        from swarm.kernel.messages import Sender
        from swarm.runtime.launcher import new_run_id

        self.args = args
        self.sc = scenario
        self.progress = progress
        self.viewer = viewer
        self.summary = None  # after run(): the summary, when a recording was made
        self.goodbyes_due: set[str] = set()  # UAVs that exited cleanly (swarm.runtime.ending)
        check_options(args)
        self.run_id = check_run_id(args.run_id or new_run_id())
        self.files = RunFiles(Path(args.out), self.run_id)
        self.out = self.files.out
        self.mcap_path = self.files.mcap_path
        self.scen_path = self.files.scen_path
        self.log_path = self.files.log_path
        if args.faults and Path(args.faults).resolve() == self.scen_path.resolve():
            from swarm.kernel.errors import UsageError

            raise UsageError(f"--faults {args.faults}: that is where the run writes its "
                             "scenario: the schedule would be overwritten (another name)")
        self.journal_dir = self.out / f".{self.run_id}.journals"
        self.spec_dir = self.out / f".{self.run_id}.specs"
        self.keys = Keys(self.run_id)
        self.me = Sender(self.run_id, "launcher")
        self.human = sys.stderr if args.json else sys.stdout
        self.pieces: list[Path] = []
        self.session = self.watch = self.launcher = self.supervisor = None
        self.endpoints: list[str] = []
        self.journal: list = []  # (publisher, bytes) of every event and control we sent
        self.own_config = args.zenoh_config
        # --faults: the schedule (checked now, before anything starts), its nemesis, the
        # network namespaces of its network kinds, and the guardian that heals if we die
        self.schedule = self.nemesis = self.lab = self.guardian = None
        self.port = None
        if args.faults:
            from swarm.runtime.fault_setup import load_schedule

            self.schedule = load_schedule(args, self.sc)
        self.replicas = getattr(args, "fusion_replicas", 1) or 1
        self.replica_set = None  # with replicas: them and their etcd (swarm.runtime.replicas)
        self.ending = None  # once connected: the mission's end (swarm.runtime.ending)
        self.live = LiveMetrics(self.run_id, getattr(args, "metrics", None), self.human)
        self.truth = None
        self.first_step_s = None
        self.interrupted = False
        self.programs = programs_of(args, scenario, self.replicas)
        self.specs = None  # swarm.runtime.run_specs.RunSpecs, once the run's files exist

    # -- the sequence ---------------------------------------------------------------------------
    def run(self) -> int:
        """Every step in order. Nothing is written before the outputs are claimed (and, with
        --connect, the router reached); Ctrl-C or SIGTERM at any point stops the children and
        finishes the recording; the exit code says what happened (0 only when the mission
        completed and its report was written)."""
        self.t_start = time.perf_counter()
        self.files.claim(self.args.overwrite)
        self.exit_code = 0
        try:
            if self.args.connect:
                self.connect()  # an unreachable router: exit 2, nothing written
            self.write_run_files()
            self.announce()
            self.live.serve()
            if self.schedule is not None:
                self.prepare_faults()
            if not self.args.connect:
                self.start_router()
                self.connect()
            self.start_recorder(self.mcap_path)
            self.watch.wait_prefix("recorder/", 30.0, self.log_path)
            self.live.watch(self.watch, self.session, self.keys.recorder_status)
            if self.viewer is not None:
                self.viewer(self.launcher, self.run_id,
                            lambda text: print(text, file=self.human, flush=True))
            self.publish_truth()
            start_uavs(self.sc.uavs.count, spawn=self.spawn, uav_args=self.specs.uav,
                       launcher=self.launcher, watch=self.watch, supervisor=self.supervisor,
                       log_path=self.log_path, fork=getattr(self.args, "fork_uavs", False))
            self.start_fusion()
            self.follow_mission()
            self.goodbyes_due = self.ending.wind_down(self.nemesis)
        except KeyboardInterrupt as exc:
            self.interrupted = True
            self.exit_code = getattr(exc, "exit_code", 130)
        finally:
            self.shutdown()
        if self.mcap_path.exists():  # (stopped before the recorder made its file: none)
            self.summary = summarize(self)
        return self.exit_code

    # -- the steps ------------------------------------------------------------------------------
    def prepare_faults(self) -> None:
        from swarm.runtime.fault_setup import prepare

        prepare(self)

    def write_run_files(self) -> None:
        """The scenario every child reads, the log they write, and --secure's certificates."""
        from swarm.kernel.bus import free_port
        from swarm.kernel.scenario import to_toml
        from swarm.runtime.launcher import Launcher

        args = self.args
        self.scen_path.write_text(to_toml(self.sc))
        self.log_path.write_text("")
        self.journal_dir.mkdir(exist_ok=True)
        self.specs = self.make_specs(self.write_local_spec)
        if not args.connect:
            scheme = "tls" if args.secure else "tcp"
            self.endpoints = [f"{scheme}/127.0.0.1:{free_port()}"]
        self.launcher = Launcher(self.run_id, self.scen_path, self.log_path, self.endpoints,
                                 args.zenoh_config)
        if args.secure:
            from swarm.runtime.security import write_configs

            configs = write_configs(self.out / "certs" / self.run_id, self.run_id,
                                    list(range(1, self.sc.uavs.count + 1)), self.endpoints[0],
                                    injector=self.schedule is not None and
                                    self.schedule.any_kind("needs_injector"))
            configs.pop("_pki")
            self.launcher.configs = configs
            self.own_config = configs["launcher"]
        if self.supervisor is not None:  # connected first (--connect): these are its children
            self.supervisor.launcher = self.ending.launcher = self.launcher

    def make_specs(self, write):
        """The role specs of this run's UAVs and fusion, written by ``write``."""
        from swarm.runtime.run_specs import specs_for

        return specs_for(self.run_id, self.sc, self.args, write, self.programs, self.schedule)

    def write_local_spec(self, name: str, data: bytes) -> str:
        from swarm.kernel.files import write_atomic

        self.spec_dir.mkdir(exist_ok=True)
        return str(write_atomic(self.spec_dir / f"{name}.json", data))

    def spawn(self, name: str, *args: str):
        """A child of the run: in its own network namespace when the schedule has network
        faults, with its clock file when it has clock faults."""
        from agents.clock import CLOCK_FILE_ENV

        wrap = connect = None
        env = {}
        if self.lab is not None and name in self.lab.links:
            wrap = self.lab.exec_argv(name, [])
            connect = [self.lab.endpoint(name, self.port)]
        if keeps_journal(name):
            from swarm.kernel.journal import JOURNAL_ENV

            env[JOURNAL_ENV] = str(self.journal_dir / f"{name}.jsonl")
        if self.schedule is not None and self.schedule.any_kind("needs_clock_file") and \
                name.startswith("uav-"):
            from swarm.runtime.fault_setup import clock_file

            env[CLOCK_FILE_ENV] = str(clock_file(self.out, self.run_id, int(name[4:])))
        fork = name.startswith("uav-") and getattr(self.args, "fork_uavs", False)
        if self.specs is not None and self.specs.native(name):
            return self.spawn_native(name, args, wrap, connect, env)
        return self.launcher.spawn(name, *args, wrap=wrap, connect=connect, env=env, fork=fork)

    def spawn_native(self, name: str, args, wrap, connect, env):
        """A program that joins the bus itself: started bare, its spec in $SWARM_SPEC (the
        one ``args`` names, with the endpoints the launcher would have given it)."""
        from swarm.kernel.specs import SPEC_ENV

        path = self.specs.native_spec(name, args, list(connect or self.endpoints),
                                      self.launcher.config_of(name), env)
        return self.launcher.spawn(name, program=self.specs.native_argv(name), wrap=wrap,
                                   env={**env, SPEC_ENV: path})

    def control(self, action: str, at_step: int, **fields) -> None:
        self.voice.control(action, at_step, **fields)

    def announce(self) -> None:
        a, sc = self.args, self.sc
        mode = f"real time x{a.speed}" if a.realtime else "lockstep"
        print(f"swarm run {self.run_id}: {sc.uavs.count} UAVs, {sc.run.steps} steps, "
              f"{a.estimator}/{a.planner}, {mode}; recording to {self.mcap_path}",
              file=self.human, flush=True)
        if self.schedule is not None:
            from swarm.runtime.fault_setup import reproducibility_note

            note = reproducibility_note(self.schedule, a.realtime)
            if note:
                print(note, file=self.human, flush=True)

    def start_router(self) -> None:
        from swarm.runtime.launcher import wait_port

        if self.args.connect:
            return
        ep = self.endpoints[0]
        host, port = ep.split("/", 1)[1].rsplit(":", 1)
        self.port = int(port)
        listen = [ep, *self.args.listen] + [f"tcp/{a}:{port}" for a in (
            self.lab.listen_addresses() if self.lab is not None else [])]
        router = (self.launcher.spawn("router", "router", "--log-denials") if self.args.secure
                  else
                  self.launcher.spawn("router", "router",
                                      *[a for e in listen for a in ("--listen", e)],
                                      zenoh_args=False))
        wait_port(host, int(port), 15.0, router)

    def connect(self) -> None:
        """Our own session, the supervisor and the bus watch. On someone else's router, a run
        id that is already live there is refused (its tokens, estimates and recorder would be
        taken for ours)."""
        from swarm.kernel.bus import make_config, open_session, refuse_if_live
        from swarm.runtime.supervisor import Supervisor
        from swarm.runtime.voice import LauncherVoice
        from swarm.runtime.watch import BusWatch

        args = self.args
        if args.connect:
            self.endpoints = list(args.connect)
        connect = [] if args.secure else self.endpoints
        self.session = open_session(make_config("client", connect=connect,
                                                config_file=self.own_config),
                                    retries=3.0 if args.connect else 10.0)
        if args.connect:
            refuse_if_live(self.session, self.keys.tokens,
                           f"run id {self.run_id!r}")
        self.supervisor = Supervisor(self.launcher, restart_fusion=self.restart_fusion,
                                     restart_recorder=self.restart_recorder, event=self.event,
                                     restarts=args.restarts, log_path=self.log_path)
        self.voice = LauncherVoice(self.session, self.keys, self.step_now)
        self.journal, self.me = self.voice.journal, self.voice.me  # (what ending counts)
        self.watch = BusWatch(self.session, self.keys, check=self.supervisor.check_fatal,
                              journal=self.journal)
        self.ending = Ending(launcher=self.launcher, supervisor=self.supervisor,
                             voice=self.voice, watch=self.watch, session=self.session,
                             keys=self.keys, run_id=self.run_id)

    def step_now(self) -> int:
        est = self.watch.last_estimate if self.watch is not None else None
        return int(est.get("step", 0)) if est else 0

    def event(self, kind: str, text: str, step: int | None = None, **detail) -> None:
        """A launcher event, at ``step`` (default: the last step the fusion published)."""
        self.voice.event(kind, text, step, **detail)

    def start_recorder(self, path: Path, backfill: bool = False) -> None:
        """Piece ``path``'s recorder, from its spec (a replacement backfills after the rest)."""
        a = self.args
        self.spawn("recorder", *self.specs.recorder(
            self.service_path(path), security="tls-acl" if a.secure else "open",
            run_options=json.dumps(run_options(a)), backfill=backfill,
            continues=[self.service_path(p) for p in self.pieces] if backfill else (),
            faults_toml=Path(a.faults).read_text(encoding="utf-8") if a.faults else None))
        self.pieces.append(path)

    def service_path(self, path: Path) -> str:
        """Where the service that writes or reads ``path`` finds it (here: the path)."""
        return str(path)

    def restart_recorder(self, dead) -> None:
        """A new piece: the dead recorder's file is salvageable up to its last flush."""
        t_dead = time.time()
        self.start_recorder(self.out / f"{self.run_id}.{len(self.pieces) + 1}.mcap",
                            backfill=True)
        self.watch.forget("recorder/")
        self.watch.wait_prefix("recorder/", 30.0, self.log_path)
        self.voice.say_again()  # into the new piece too (the old one lost its last second)
        # said once the new recorder listens, so that the recording has it
        self.event("fault", f"recorder died (exit code {dead.proc.returncode}); recording "
                            f"goes on in piece {len(self.pieces)}",
                   child="recorder", code=dead.proc.returncode, seen_at=t_dead)

    def publish_truth(self) -> None:
        """The ground truth, once, kept in the journal: every new recorder piece gets the
        same message again from it (the fusion never reads it)."""
        from swarm.kernel.channel import draw_source

        self.truth = draw_source(self.sc.run.seed, self.sc.area)
        self.voice.truth(self.truth, self.sc)

    def start_fusion(self) -> None:
        if self.replicas > 1:
            self.replica_set = self.make_replica_set()
            self.replica_set.start()
            return
        self.spawn("fusion", *self.specs.fusion(expect=self.sc.uavs.count))

    def make_replica_set(self):
        """The replicas over this machine's etcd (a cluster's: its hosts')."""
        from swarm.runtime.replicas import LocalEtcd

        return self.replica_set_over(LocalEtcd(
            self.out / f".{self.run_id}.etcd", getattr(self.args, "etcd_members", 1) or 1,
            self.replicas, self.launcher, self.log_path, self.lab))

    def replica_set_over(self, layout):
        from swarm.runtime.replicas import ReplicaSet

        return ReplicaSet(
            self.replicas, layout, lease_ttl=self.args.lease_ttl, launcher=self.launcher,
            spawn=self.spawn, event=self.event, is_final=lambda: self.watch.final,
            fusion_args=lambda name, resume, replica: self.specs.fusion(
                name, expect=self.sc.uavs.count, resume=resume, replica=replica),
            run_id=self.run_id, log_path=self.log_path)

    def restart_fusion(self) -> None:
        self.spawn("fusion", *self.specs.fusion(resume=True))

    def follow_mission(self) -> None:
        """Until the final estimate (``swarm.runtime.follow``)."""
        from swarm.runtime.follow import follow

        a = self.args
        tend = [self.supervisor.tend, *([self.replica_set.tend] if self.replica_set else [])]
        follow(self.watch, tend, self.nemesis, progress=self.progress(
            f"run {self.run_id}", total=self.sc.run.steps, enabled=not a.quiet),
            truth=self.truth, stall_s=max(60.0, 3 * a.deadline), realtime=a.realtime,
            log_path=self.log_path, first_step=self.first_step, members=self.sc.uavs.count)

    def first_step(self) -> None:
        if self.first_step_s is None:
            self.first_step_s = time.perf_counter() - self.t_start

    def shutdown(self) -> None:
        """Heal what is still open, stop every child, remove the namespaces; the guardian is
        told all is done only then."""
        import shutil

        for sig in STOP_SIGNALS:
            signal.signal(sig, signal.SIG_IGN)  # a second Ctrl-C must not cut the cleanup short
        if self.nemesis is not None:
            self.nemesis.heal_all()
        self.live.stop_probe()
        if self.watch is not None:
            self.watch.close()
        if self.session is not None:
            self.session.close()
        if self.launcher is not None:
            self.launcher.shutdown()
        if self.lab is not None:
            self.lab.close()
        if self.replica_set is not None:
            self.replica_set.stop()
        shutil.rmtree(self.journal_dir, ignore_errors=True)
        shutil.rmtree(self.spec_dir, ignore_errors=True)
        if self.schedule is not None:
            from swarm.runtime.fault_setup import clock_dir

            shutil.rmtree(clock_dir(self.out, self.run_id), ignore_errors=True)
        try:
            self.collect()
        finally:
            if self.guardian is not None:
                self.guardian.write("done\n")
                self.guardian.close()
            self.files.release()

    def collect(self) -> None:
        """What the run left elsewhere, brought here (a cluster run: its recording)."""
