"""``swarm run``: the main job. Launch everything, follow the mission, check the recording.

``RunJob.run`` is the sequence of named steps below; the supervision of children (restarts
of a dead fusion or recorder) is ``swarm.runtime.supervisor.Supervisor``.
"""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import time
import zlib
from pathlib import Path

from swarm.commands.options import (add_fusion_loop, add_mission, add_output, add_realtime,
                                    add_run_id, add_zenoh, check_plugins, check_resources,
                                    load_scenario, nonneg_int)
from swarm.kernel.errors import SwarmError, UsageError
from swarm.kernel.messages import check_run_id

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class RunJob:
    """One ``swarm run``: the processes of a mission on this machine (or against --connect)."""

    def __init__(self, args):
        from swarm.kernel.messages import Keys, Sender
        from swarm.runtime.launcher import new_run_id

        self.args = args
        self.sc = load_scenario(args)
        check_plugins(args, self.sc)
        check_resources(self.sc, uav_processes=True)
        if args.view:
            from swarm.commands.view import check_view_ports

            check_view_ports(args)
        self.run_id = check_run_id(args.run_id or new_run_id())
        self.out = Path(args.out)
        self.mcap_path = self.out / f"{self.run_id}.mcap"
        self.scen_path = self.out / f"{self.run_id}.toml"
        self.log_path = self.out / f"{self.run_id}.log"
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
            from swarm.commands.run_faults import load_schedule

            self.schedule = load_schedule(args, self.sc)
        self.truth = None
        self.first_step_s = None
        self.interrupted = False
        self.common = ["--scenario", str(self.scen_path), "--run-id", self.run_id]
        self.mode = ["--realtime", "--speed", str(args.speed)] if args.realtime else []
        self.fusion_args = [*self.common, "--estimator", args.estimator, "--planner",
                            args.planner, "--deadline", str(args.deadline), "--pace",
                            str(args.pace), *self.mode,
                            *(["--converge-m", str(args.converge_m)] if args.converge_m else [])]
        if self.schedule is not None and self.schedule.barrier_steps and not args.realtime:
            self.fusion_args += ["--barrier-steps",
                                 ",".join(map(str, self.schedule.barrier_steps))]
        if self.schedule is not None and self.schedule.in_fusion:
            self.fusion_args += ["--message-faults", str(args.faults)]

    # -- the sequence ---------------------------------------------------------------------------
    def run(self) -> int:
        """Every step in order. Nothing is written before the outputs are claimed (and, with
        --connect, the router reached); Ctrl-C or SIGTERM at any point stops the children and
        finishes the recording; the exit code says what happened (0 only when the mission
        completed and its report was written)."""
        self.t_start = time.perf_counter()
        self.claim_outputs()
        self.exit_code = 0
        try:
            if self.args.connect:
                self.connect()  # an unreachable router: exit 2, nothing written
            self.write_run_files()
            self.announce()
            if self.schedule is not None:
                self.prepare_faults()
            if not self.args.connect:
                self.start_router()
                self.connect()
            self.start_recorder(self.mcap_path)
            self.watch.wait_prefix("recorder/", 30.0, self.log_path)
            if self.args.view:
                from swarm.commands.view import start_viewer

                start_viewer(self.launcher, self.run_id, self.args,
                             lambda text: print(text, file=self.human, flush=True))
            self.publish_truth()
            self.start_uavs()
            self.start_fusion()
            self.follow_mission()
            self.wind_down()
        except KeyboardInterrupt as exc:
            self.interrupted = True
            self.exit_code = getattr(exc, "exit_code", 130)
        finally:
            self.shutdown()
        if not self.mcap_path.exists():  # stopped before the recorder made its file
            print(f"interrupted before the recording started: nothing recorded in {self.out}",
                  file=self.human)
            return self.exit_code
        summary = self.summarize()
        self.print_summary(summary)
        if summary.get("report_error"):
            raise SwarmError(f"report not written: {summary['report_error']}")
        if not self.interrupted:
            self.check_promises(summary)
        return self.exit_code

    def check_promises(self, summary: dict) -> None:
        """Exit 0 promises "complete" and "lost 0": a run that cannot keep them fails, with
        one line that says what was lost."""
        if summary["lost"]:
            who = ", ".join(f"{k} {v['lost']}" for k, v in sorted(summary["loss"].items())
                            if v.get("lost"))
            raise SwarmError(f"data lost: {summary['lost']} message(s) sent are not in the "
                             f"recording ({who}); see {summary['mcap']}")
        if not summary["complete"]:
            raise SwarmError(f"recording not complete: {summary['recording_problem']}")
        if self.nemesis is not None and self.nemesis.failures:
            raise SwarmError(f"a fault was not healed: {self.nemesis.failures[0]}")

    # -- the steps ------------------------------------------------------------------------------
    def outputs(self) -> list[Path]:
        """Every file a run with this id writes into --out (what --overwrite replaces)."""
        r, out = self.run_id, self.out
        fixed = [out / f"{r}{suffix}" for suffix in (".mcap", ".toml", ".log", ".png",
                                                     "_timeline.png", "_summary.txt")]
        pieces = sorted(p for p in out.glob(f"{r}.*.mcap") if p.name[len(r) + 1:-5].isdigit())
        return [p for p in fixed if p.exists()] + pieces

    def claim_outputs(self) -> None:
        """Take the run id in --out for this process (a lock that goes with the process, so
        two runs at once cannot interleave one file) and refuse to overwrite an earlier run's
        files unless --overwrite. Writes nothing but the lock."""
        import fcntl

        args = self.args
        if args.secure and args.connect:
            raise UsageError("--secure makes its own router and certificates; it cannot "
                             "--connect (give each process a --zenoh-config instead)")
        self.out.mkdir(parents=True, exist_ok=True)
        self.lock = open(self.out / f".{self.run_id}.lock", "a+")
        os.set_inheritable(self.lock.fileno(), False)
        try:
            fcntl.flock(self.lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.lock.close()  # another run's lock: not ours to remove
            self.lock = None
            raise UsageError(f"run id {self.run_id!r} is in use by another swarm run writing "
                             f"to {self.out}") from None
        existing = self.outputs()
        recorded = [p for p in existing if p.suffix == ".mcap"]
        if recorded and not args.overwrite:
            self.release_outputs()
            raise UsageError(f"{recorded[0]} exists: run {self.run_id!r} was already recorded "
                             f"in {self.out} (another --run-id, or --overwrite to replace it)")
        for p in existing:  # without a recording: what a run that failed to start left
            p.unlink()

    def write_run_files(self) -> None:
        """The scenario every child reads, the log they write, and --secure's certificates."""
        from swarm.kernel.bus import free_port
        from swarm.kernel.scenario import to_toml
        from swarm.runtime.launcher import Launcher

        args = self.args
        self.scen_path.write_text(to_toml(self.sc))
        self.log_path.write_text("")
        if not args.connect:
            scheme = "tls" if args.secure else "tcp"
            self.endpoints = [f"{scheme}/127.0.0.1:{free_port()}"]
        self.launcher = Launcher(self.run_id, self.scen_path, self.log_path, self.endpoints,
                                 args.zenoh_config)
        if args.secure:
            from swarm.runtime.security import write_configs

            configs = write_configs(self.out / "certs" / self.run_id, self.run_id,
                                    list(range(1, self.sc.uavs.count + 1)), self.endpoints[0])
            configs.pop("_pki")
            self.launcher.configs = configs
            self.own_config = configs["launcher"]
        if self.supervisor is not None:  # connected first (--connect): it supervises these
            self.supervisor.launcher = self.launcher

    def prepare_faults(self) -> None:
        """The guardian first (it heals if we die from here on), then the namespaces of the
        network faults, then the nemesis."""
        from swarm.commands.run_faults import RunFaultHost, clock_dir
        from swarm.runtime.faults import kinds as registry
        from swarm.runtime.faults import guardian
        from swarm.runtime.faults.nemesis import Nemesis
        from swarm.runtime.faults.netns import Lab

        prefix = ""
        if any(f.network for f in self.schedule.faults):
            prefix = namespace_prefix(self.run_id)
        self.guardian = guardian.start(prefix)
        if prefix:
            names = ["recorder", "fusion"] + [f"uav-{j}" for j in range(1, self.sc.uavs.count + 1)]
            relayed = any(registry.get(k).relayed for k in self.schedule.kinds)
            self.lab = Lab(prefix, names, seed=zlib.crc32(self.run_id.encode()),
                           relayed=relayed).create()
        if "clock" in self.schedule.kinds:
            clock_dir(self.out, self.run_id).mkdir(exist_ok=True)
        self.nemesis = Nemesis(self.schedule, RunFaultHost(self), self.args.realtime)

    def clock_file(self, uav_id: int) -> Path:
        from swarm.commands.run_faults import clock_dir

        return clock_dir(self.out, self.run_id) / f"uav-{uav_id}.offset"

    def spawn(self, name: str, *args: str):
        """A child of the run: in its own network namespace when the schedule has network
        faults, with its clock file when it has clock faults."""
        from agents.clock import CLOCK_FILE_ENV

        wrap = connect = None
        env = {}
        if self.lab is not None and name in self.lab.links:
            wrap = self.lab.exec_argv(name, [])
            connect = [self.lab.endpoint(name, self.port)]
        if self.schedule is not None and "clock" in self.schedule.kinds and \
                name.startswith("uav-"):
            env[CLOCK_FILE_ENV] = str(self.clock_file(int(name[4:])))
        return self.launcher.spawn(name, *args, wrap=wrap, connect=connect, env=env)

    def control(self, action: str, at_step: int, **fields) -> None:
        from swarm.kernel.messages import Control, encode

        data = encode(Control(run=self.run_id, sender="launcher", step=0, seq=self.me.next(),
                              t_wall=time.time(), action=action, at_step=at_step, **fields))
        self.journal.append((self.pub_control, data))
        self.pub_control.put(data)

    def announce(self) -> None:
        a, sc = self.args, self.sc
        mode = f"real time x{a.speed}" if a.realtime else "lockstep"
        print(f"swarm run {self.run_id}: {sc.uavs.count} UAVs, {sc.run.steps} steps, "
              f"{a.estimator}/{a.planner}, {mode}; recording to {self.mcap_path}",
              file=self.human, flush=True)
        if self.schedule is not None:
            from swarm.runtime.faults import kinds as registry

            timing = sorted(k for k in self.schedule.kinds if not registry.get(k).reproducible)
            if timing or a.realtime:
                why = ("a real-time run's history depends on its clocks" if a.realtime else
                       f"{', '.join(timing)} depend{'s' if len(timing) == 1 else ''} on packet "
                       "timing (drop, duplicate, reorder, late: the reproducible kinds)")
                print(f"note: this schedule is not reproducible step for step: {why}",
                      file=self.human, flush=True)

    def start_router(self) -> None:
        from swarm.runtime.launcher import wait_port

        if self.args.connect:
            return
        ep = self.endpoints[0]
        host, port = ep.split("/", 1)[1].rsplit(":", 1)
        self.port = int(port)
        listen = [ep] + [f"tcp/{a}:{port}" for a in (self.lab.listen_addresses()
                                                     if self.lab is not None else [])]
        router = (self.launcher.spawn("router", "router") if self.args.secure else
                  self.launcher.spawn("router", "router",
                                      *[a for e in listen for a in ("--listen", e)],
                                      zenoh_args=False))
        wait_port(host, int(port), 15.0, router)

    def connect(self) -> None:
        """Our own session, the supervisor and the bus watch. On someone else's router, a run
        id that is already live there is refused (its tokens, estimates and recorder would be
        taken for ours)."""
        from swarm.kernel.bus import make_config, open_session, refuse_if_live, reliable_publisher
        from swarm.runtime.supervisor import Supervisor
        from swarm.runtime.watch import BusWatch

        args = self.args
        if args.connect:
            self.endpoints = list(args.connect)
        connect = [] if args.secure else self.endpoints
        self.session = open_session(make_config("client", connect=connect,
                                                config_file=self.own_config),
                                    retries=3.0 if args.connect else 10.0)
        if args.connect:
            refuse_if_live(self.session, f"{self.keys.prefix}/alive/**",
                           f"run id {self.run_id!r}")
        self.supervisor = Supervisor(self.launcher, restart_fusion=self.restart_fusion,
                                     restart_recorder=self.restart_recorder, event=self.event,
                                     restarts=args.restarts, log_path=self.log_path)
        self.watch = BusWatch(self.session, self.keys, check=self.supervisor.check_fatal,
                              journal=self.journal)
        self.pub_truth = reliable_publisher(self.session, self.keys.truth)
        self.pub_event = reliable_publisher(self.session, self.keys.event)
        self.pub_control = reliable_publisher(self.session, self.keys.control)

    def event(self, kind: str, text: str, **detail) -> None:
        from swarm.kernel.messages import Event, encode

        data = encode(Event(run=self.run_id, sender="launcher", step=0, seq=self.me.next(),
                            t_wall=time.time(), kind=kind, text=text, detail=detail))
        self.journal.append((self.pub_event, data))  # republished into a new recorder piece
        self.pub_event.put(data)

    def start_recorder(self, path: Path, backfill: bool = False) -> None:
        a = self.args
        earlier = [x for p in self.pieces for x in ("--continues", str(p))]
        self.spawn("recorder", "record", *self.common, "--output", str(path),
                   "--estimator", a.estimator, "--planner", a.planner,
                   *(["--backfill", *earlier] if backfill else []),
                   *(["--faults", str(a.faults)] if a.faults else []))
        self.pieces.append(path)

    def restart_recorder(self, dead) -> None:
        """A new piece: the dead recorder's file is salvageable up to its last flush."""
        t_dead = time.time()
        self.start_recorder(self.out / f"{self.run_id}.{len(self.pieces) + 1}.mcap",
                            backfill=True)
        self.watch.forget("recorder/")
        self.watch.wait_prefix("recorder/", 30.0, self.log_path)
        # what we said before goes into the new piece too (the old one lost its last second)
        for pub, data in list(self.journal):
            pub.put(data)
        # said once the new recorder listens, so that the recording has it
        self.event("fault", f"recorder died (exit code {dead.proc.returncode}); recording "
                            f"goes on in piece {len(self.pieces)}",
                   child="recorder", code=dead.proc.returncode, seen_at=t_dead)

    def publish_truth(self) -> None:
        """The ground truth, once, kept in the journal: every new recorder piece gets the
        same message again from it (the fusion never reads it)."""
        from swarm.kernel.channel import draw_source
        from swarm.kernel.messages import Truth, encode

        sc = self.sc
        self.truth = draw_source(sc.run.seed, sc.area)
        data = encode(Truth(run=self.run_id, sender="launcher", step=0, seq=self.me.next(),
                            t_wall=time.time(),
                            source=(float(self.truth[0]), float(self.truth[1])),
                            seed=sc.run.seed, scenario=sc.to_dict()))
        self.journal.append((self.pub_truth, data))
        self.pub_truth.put(data)

    def start_uavs(self) -> None:
        n = self.sc.uavs.count
        for j in range(1, n + 1):
            self.spawn(f"uav-{j}", "uav", "--id", str(j), *self.common, *self.mode)
        self.watch.wait_alive([f"uav/{j}" for j in range(1, n + 1)], 30.0 + 0.5 * n,
                              self.log_path)

    def start_fusion(self) -> None:
        self.spawn("fusion", "fusion", *self.fusion_args, "--expect", str(self.sc.uavs.count))

    def restart_fusion(self) -> None:
        self.spawn("fusion", "fusion", *self.fusion_args, "--resume")

    def follow_mission(self) -> None:
        """Until the final estimate: supervise, show progress, fail on a stalled mission."""
        from swarm.commands.progress import progress_bar

        a = self.args
        with progress_bar(f"run {self.run_id}", total=self.sc.run.steps,
                          enabled=not a.quiet) as advance:
            last_progress = time.monotonic()
            last_step = -1
            while not self.watch.final:
                self.watch.pump(0.1)
                if self.supervisor.tend():
                    last_progress = time.monotonic()
                if self.nemesis is not None:
                    self.drive_nemesis()
                est = self.watch.last_estimate
                if est and est.get("step", 0) != last_step:
                    last_step = est["step"]
                    last_progress = time.monotonic()
                    if self.nemesis is not None:
                        self.nemesis.on_estimate(last_step)
                    if last_step >= 1 and self.first_step_s is None:
                        self.first_step_s = time.perf_counter() - self.t_start
                    err = math.dist(est["estimate"], self.truth)
                    advance(last_step, info=f"members {len(est.get('members', []))}  "
                                            f"error {err:8.1f} m")
                if time.monotonic() - last_progress > max(60.0, 3 * a.deadline):
                    raise SwarmError(f"no progress for {time.monotonic() - last_progress:.0f} s "
                                     f"at step {last_step}; see {self.log_path}")

    def drive_nemesis(self) -> None:
        """Barriers the fusion waits at, the schedule's clock, real time's t0."""
        n = self.nemesis
        while self.watch.barriers:
            n.on_barrier(self.watch.barriers.pop(0))
        est = self.watch.last_estimate
        if n.t0 is None and est and self.args.realtime and est.get("t0_wall"):
            n.t0 = float(est["t0_wall"])
        n.tick()

    def wind_down(self) -> None:
        """Mission over: the UAVs and the fusion finish by themselves; then wait until the
        recorder has every sender's goodbye (nothing still in flight)."""
        from swarm.runtime.watch import recorder_status

        if self.nemesis is not None:
            from swarm.commands.run_faults import check_schedule_done

            self.nemesis.heal_all(mission_over=True)  # windows open at the end: said so
            check_schedule_done(self.nemesis)
        end = time.monotonic() + 15.0
        while time.monotonic() < end and any(c.alive for c in self.launcher.children
                                             if c.name not in ("router", "recorder", "viewer")):
            time.sleep(0.05)
        self.final_backfill()
        self.event("bye", f"launcher done: {self.run_id}", sent=self.me.seq + 1)
        expected = {"launcher", "fusion"} | {
            f"uav/{c.name[4:]}" for c in self.launcher.children
            if c.name.startswith("uav-") and c.proc.poll() == 0}
        status_key = f"{self.keys.prefix}/recorder/status"
        end = time.monotonic() + 10.0
        while time.monotonic() < end:
            st = recorder_status(self.session, status_key)
            if st is not None and expected <= set(st.get("byes", [])):
                break
            time.sleep(0.1)

    def final_backfill(self, timeout: float = 15.0) -> None:
        """After a run with faults: the recorder records what anyone kept and it missed (a
        message lost live while it was cut off), and we wait until it has."""
        from swarm.runtime.watch import recorder_status

        if self.nemesis is None:
            return
        key = f"{self.keys.prefix}/recorder/status"
        st = recorder_status(self.session, key)
        if st is None:
            return  # no recorder answers: the loss count will say what is missing
        done = st.get("backfills", 0)
        self.control("backfill", 0)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            st = recorder_status(self.session, key)
            if st is not None and st.get("backfills", 0) > done and not st.get("queued"):
                return
            time.sleep(0.1)

    def shutdown(self) -> None:
        """Heal what is still open, stop every child, remove the namespaces; the guardian is
        told all is done only then."""
        import shutil

        for sig in STOP_SIGNALS:
            signal.signal(sig, signal.SIG_IGN)  # a second Ctrl-C must not cut the cleanup short
        if self.nemesis is not None:
            self.nemesis.heal_all()
        if self.watch is not None:
            self.watch.close()
        if self.session is not None:
            self.session.close()
        if self.launcher is not None:
            self.launcher.shutdown()
        if self.lab is not None:
            self.lab.close()
        if self.schedule is not None:
            from swarm.commands.run_faults import clock_dir

            shutil.rmtree(clock_dir(self.out, self.run_id), ignore_errors=True)
        if self.guardian is not None:
            self.guardian.write("done\n")
            self.guardian.close()
        self.release_outputs()

    def release_outputs(self) -> None:
        """The run id's lock file goes (unlinked while still held, so no other run of this
        id can have taken it meanwhile)."""
        lock = getattr(self, "lock", None)
        if lock is not None:
            Path(lock.name).unlink(missing_ok=True)
            lock.close()
            self.lock = None

    def summarize(self) -> dict:
        wall = time.perf_counter() - self.t_start
        pieces = [p for p in self.pieces or [self.mcap_path] if p.exists()]
        summary = run_summary(pieces, self.sc, self.args, wall, self.first_step_s,
                              self.interrupted)
        if not self.args.no_report:
            from logs.run_report import report_recording

            try:
                from logs.reader import read_pieces

                # every piece: a recorder killed early leaves most of the run in later ones
                rec = read_pieces(pieces)
                rec.path = self.mcap_path
                summary["report"] = [str(p) for p in report_recording(rec, self.out,
                                                                       json_mode=True)]
            except (OSError, SwarmError) as exc:  # said, and the exit code is not 0
                summary["report_error"] = str(exc)
        return summary

    def print_summary(self, summary: dict) -> None:
        if self.args.json:
            print(json.dumps(summary))
        print_run_summary(summary, self.human)


def run_summary(pieces: list[Path], sc, args, wall: float, first_step_s, interrupted: bool) -> dict:
    from fusion.metrics import per_step_stats, steps_to_converge
    from logs.analysis import events_of, loss_report, members_of, result_of, trace_of
    from logs.reader import read_pieces

    mcap_path = pieces[0]
    rec = read_pieces(pieces)
    res = result_of(rec)
    loss = loss_report(rec)
    per = per_step_stats([res]) if res is not None else []
    out = {"uavs": sc.uavs.count, "runs": 1, "steps": sc.run.steps, "seed": sc.run.seed,
           "estimator": args.estimator, "planner": args.planner, "per_step": per,
           "final": ({"median_error_m": per[-1]["median_error_m"],
                      "frac_within_100m": per[-1]["frac_within_100m"],
                      "median_steps_to_100m": (lambda s: s if math.isfinite(s) else None)(
                          steps_to_converge(res.errors))} if per else {}),
           "wall_s": wall, "first_step_s": first_step_s, "mcap": str(mcap_path),
           "messages": len(rec.messages), "lost": loss["lost"], "loss": loss["senders"],
           "members": members_of(rec), "events": events_of(rec),
           "complete": whole(rec), "recording_problem": rec.problem,
           "pieces": [str(p) for p in pieces],
           "interrupted": interrupted, "mode": "realtime" if args.realtime else "lockstep"}
    if res is not None:
        out["truth"] = [float(v) for v in res.truth]
    if getattr(args, "trace", False):
        out["trace"] = trace_of(rec)
    return out


def namespace_prefix(run_id: str) -> str:
    """The names of a run's namespaces: from its run id, unless another run of the same id
    (a second chaos session) holds them now; then salted with this process's id."""
    from swarm.runtime.faults.netns import leftovers

    prefix = f"sw{zlib.crc32(run_id.encode()) % 16**6:06x}"
    if leftovers(prefix):
        prefix = f"sw{zlib.crc32(f'{run_id}:{os.getpid()}'.encode()) % 16**6:06x}"
    return prefix


def whole(rec) -> bool:
    """Nothing of the recording is unreadable and its last piece was finished (a piece cut
    by its recorder's death is continued by the next one; what it lost shows as lost)."""
    last = rec.pieces[-1] if rec.pieces else rec
    return not rec.damaged and last.footer_seen


def print_run_summary(s: dict, stream) -> None:
    from rich.markup import escape

    from swarm.kernel.terminal import console

    c = console(stream)
    if s["per_step"]:
        from swarm.commands.progress import summary_table

        summary_table(s, stream)
    kinds = {}
    for e in s["events"]:
        kinds[e["kind"]] = kinds.get(e["kind"], 0) + 1
    c.print(escape(f"recording {s['mcap']}: {s['messages']} messages, lost {s['lost']}, "
                   f"{'complete' if s['complete'] else 'NOT complete'}; members {s['members']}; "
                   f"events {kinds}; first step after {s['first_step_s'] or float('nan'):.2f} s"))
    for p in s.get("report", []):
        c.print(escape(f"wrote {p}"))
    if s.get("interrupted"):
        c.print("interrupted: the recording above was finished cleanly")


def cmd_run(args) -> int:
    return RunJob(args).run()


def add_parsers(sub) -> None:
    from swarm.commands.view import add_view_options

    p = sub.add_parser("run", help="the main job: router, recorder, fusion and N UAV processes")
    add_view_options(p)
    add_mission(p)
    add_output(p)
    add_zenoh(p)
    add_run_id(p)
    add_realtime(p)
    add_fusion_loop(p)
    p.add_argument("--secure", action="store_true",
                   help="TLS on every link, a certificate per process, access control")
    p.add_argument("--restarts", type=nonneg_int, default=3, metavar="R",
                   help="restart a dead fusion up to R times; it resumes where it died")
    p.add_argument("--trace", action="store_true", help="add the per-step trace to --json")
    p.add_argument("--no-report", action="store_true", help="skip the report PNG")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the files of an earlier run with the same id in --out")
    p.add_argument("--faults", metavar="FILE.toml",
                   help="a fault schedule: kill, stop, pause, partition, loss, bandwidth, "
                        "delay, clock, inject (see README); every fault healed by the end")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_run)
