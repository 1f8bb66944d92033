"""``swarm run``: the main job. Launch everything, follow the mission, check the recording."""

from __future__ import annotations

import json
import re
import sys
import time
from pathlib import Path

import numpy as np

from swarm.errors import SwarmError, UsageError

RUN_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


def check_run_id(run_id: str) -> str:
    if not RUN_ID_RE.match(run_id):
        raise UsageError(f"--run-id {run_id!r}: use 1-64 letters, digits, '_', '-' or '.'")
    return run_id


class _Watch:
    """The launcher's view of the bus: estimates, events and tokens, through an Inbox."""

    def __init__(self, session, keys):
        from swarm.bus import Inbox

        self.inbox = Inbox()
        self.session = session
        self.keys = keys
        self.alive: set[str] = set()
        self.last_estimate: dict | None = None
        self.final = False
        self._subs = [
            session.declare_subscriber(keys.estimate, self.inbox.callback("est")),
            session.liveliness().declare_subscriber(f"{keys.prefix}/alive/**",
                                                    self.inbox.callback("alive"), history=True),
        ]

    def pump(self, timeout: float) -> None:
        item = self.inbox.get(timeout)
        while item is not None:
            tag, key, payload, deleted, _ = item
            if tag == "alive":
                role_id = key.split("/alive/", 1)[1]
                (self.alive.discard if deleted else self.alive.add)(role_id)
            elif tag == "est":
                try:
                    est = json.loads(payload)
                except ValueError:
                    est = None
                if isinstance(est, dict) and est.get("sender") == "fusion":
                    self.last_estimate = est
                    if est.get("step", 0) >= 1 and est.get("step") == est.get("mission_steps"):
                        self.final = True
            item = self.inbox.get(0)

    def wait_alive(self, names: list[str], timeout: float, launcher) -> None:
        end = time.monotonic() + timeout
        while not set(names) <= self.alive:
            if time.monotonic() > end:
                missing = sorted(set(names) - self.alive)
                raise SwarmError(f"timed out waiting for {', '.join(missing[:5])} to come up "
                                 f"(see {launcher.log_path})")
            _check_children(launcher)
            self.pump(0.05)

    def wait_prefix(self, prefix: str, timeout: float, launcher) -> None:
        end = time.monotonic() + timeout
        while not any(a.startswith(prefix) for a in self.alive):
            if time.monotonic() > end:
                raise SwarmError(f"timed out waiting for {prefix}* (see {launcher.log_path})")
            _check_children(launcher)
            self.pump(0.05)

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


def _interrupt_on_signals() -> None:
    """SIGINT, SIGTERM and SIGHUP all mean: stop the mission, keep the recording.

    Installed explicitly: a launcher started in the background of a script inherits SIGINT
    ignored, and Python would then never raise KeyboardInterrupt.
    """
    import signal

    def handler(signum, frame):
        raise KeyboardInterrupt

    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, handler)


def _check_children(launcher) -> None:
    for c in launcher.died():
        if c.name in ("router", "recorder", "fusion"):
            raise SwarmError(f"{c.name} died (exit code {c.proc.returncode}); see "
                             f"{launcher.log_path}")


def _recorder_status(session, key: str) -> dict | None:
    try:
        for reply in session.get(key, timeout=1.0):
            if reply.ok is not None:
                return json.loads(reply.ok.payload.to_bytes())
    except Exception:
        return None
    return None


def run_main(args) -> int:
    from swarm.bus import free_port, make_config, open_session, reliable_publisher
    from swarm.channel import draw_source
    from swarm.cli import load_scenario
    from swarm.launcher import Launcher, new_run_id, wait_port
    from swarm.messages import Event, Keys, Sender, Truth, encode
    from swarm.progress import progress_bar
    from swarm.scenario import to_toml

    sc = load_scenario(args)
    run_id = check_run_id(args.run_id or new_run_id())
    _interrupt_on_signals()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    mcap_path = out / f"{run_id}.mcap"
    scen_path = out / f"{run_id}.toml"
    log_path = out / f"{run_id}.log"
    scen_path.write_text(to_toml(sc))
    log_path.write_text("")
    if args.connect:
        endpoints = list(args.connect)
    else:
        endpoints = [f"{'tls' if args.secure else 'tcp'}/127.0.0.1:{free_port()}"]
    launcher = Launcher(run_id, scen_path, log_path, endpoints, args.zenoh_config)
    own_config = args.zenoh_config
    if args.secure:
        if args.connect:
            raise UsageError("--secure makes its own router and certificates; it cannot "
                             "--connect (give each process a --zenoh-config instead)")
        from swarm.security import write_configs

        configs = write_configs(out / "certs" / run_id, run_id, list(range(1, sc.uavs.count + 1)),
                                endpoints[0])
        configs.pop("_pki")
        launcher.configs = configs
        own_config = configs["launcher"]
    common = ["--scenario", str(scen_path), "--run-id", run_id]
    mode = ["--realtime", "--speed", str(args.speed)] if args.realtime else []
    keys = Keys(run_id)
    me = Sender(run_id, "launcher")
    n = sc.uavs.count
    t_start = time.perf_counter()
    pieces: list[Path] = []
    session = watch = None
    interrupted = False
    first_step_s = None
    human = sys.stderr if args.json else sys.stdout
    print(f"swarm run {run_id}: {n} UAVs, {sc.run.steps} steps, {args.estimator}/{args.planner}, "
          f"{'real time x' + str(args.speed) if args.realtime else 'lockstep'}; recording to "
          f"{mcap_path}", file=human, flush=True)
    try:
        if not args.connect:
            router = (launcher.spawn("router", "router") if args.secure else
                      launcher.spawn("router", "router", "--listen", endpoints[0],
                                     zenoh_args=False))
            host, port = endpoints[0].split("/", 1)[1].rsplit(":", 1)
            wait_port(host, int(port), 15.0, router)
        session = open_session(make_config("client", connect=[] if args.secure else endpoints,
                                           config_file=own_config))
        watch = _Watch(session, keys)
        pub_truth = reliable_publisher(session, keys.truth)
        pub_event = reliable_publisher(session, keys.event)

        def event(kind, text, **detail):
            pub_event.put(encode(Event(run=run_id, sender="launcher", step=0, seq=me.next(),
                                       t_wall=time.time(), kind=kind, text=text, detail=detail)))

        def start_recorder(path, backfill=False):
            launcher.spawn("recorder", "record", *common, "--output", str(path),
                           "--estimator", args.estimator, "--planner", args.planner,
                           *(["--backfill"] if backfill else []))
            pieces.append(path)

        start_recorder(mcap_path)
        watch.wait_prefix("recorder/", 30.0, launcher)
        truth = draw_source(sc.run.seed, sc.area)

        def publish_truth():  # every piece of a recording carries the truth
            pub_truth.put(encode(Truth(run=run_id, sender="launcher", step=0, seq=me.next(),
                                       t_wall=time.time(),
                                       source=(float(truth[0]), float(truth[1])),
                                       seed=sc.run.seed, scenario=sc.to_dict())))

        publish_truth()
        for j in range(1, n + 1):
            launcher.spawn(f"uav-{j}", "uav", "--id", str(j), *common, *mode)
        watch.wait_alive([f"uav/{j}" for j in range(1, n + 1)], 30.0 + 0.5 * n, launcher)
        fusion_args = [*common, "--estimator", args.estimator, "--planner", args.planner,
                       "--deadline", str(args.deadline), "--pace", str(args.pace), *mode,
                       *(["--converge-m", str(args.converge_m)] if args.converge_m else [])]
        launcher.spawn("fusion", "fusion", *fusion_args, "--expect", str(n))
        uav_dead_seen = set()
        restarts = 0
        with progress_bar(f"run {run_id}", total=sc.run.steps,
                          enabled=not args.quiet) as advance:
            last_progress = time.monotonic()
            last_step = -1
            while not watch.final:
                watch.pump(0.1)
                fusion = launcher.find_last("fusion")
                if fusion.proc.poll() is not None and not fusion.expected_exit:
                    if restarts >= args.restarts:
                        raise SwarmError(f"fusion died (exit code {fusion.proc.returncode}) "
                                         f"after {restarts} restart(s); see {log_path}")
                    restarts += 1
                    fusion.expected_exit = True
                    event("fault", f"fusion died (exit code {fusion.proc.returncode}); "
                                   f"restart {restarts} resumes from the UAVs' histories",
                          child="fusion", code=fusion.proc.returncode, restart=restarts)
                    launcher.spawn("fusion", "fusion", *fusion_args, "--resume")
                    last_progress = time.monotonic()
                recorder = launcher.find_last("recorder")
                if recorder.proc.poll() is not None and not recorder.expected_exit:
                    # A new piece: the dead recorder's file is salvageable up to its last flush.
                    recorder.expected_exit = True
                    t_dead = time.time()
                    start_recorder(out / f"{run_id}.{len(pieces) + 1}.mcap", backfill=True)
                    watch.alive = {a for a in watch.alive if not a.startswith("recorder/")}
                    watch.wait_prefix("recorder/", 30.0, launcher)
                    # said once the new recorder listens, so that the recording has it
                    event("fault", f"recorder died (exit code {recorder.proc.returncode}); "
                                   f"recording goes on in piece {len(pieces)}",
                          child="recorder", code=recorder.proc.returncode, seen_at=t_dead)
                    publish_truth()
                _check_children(launcher)
                for c in launcher.died():
                    if c.name.startswith("uav-") and c.name not in uav_dead_seen:
                        uav_dead_seen.add(c.name)
                        event("fault", f"{c.name} exited with code {c.proc.returncode}",
                              child=c.name, code=c.proc.returncode)
                est = watch.last_estimate
                if est and est.get("step", 0) != last_step:
                    last_step = est["step"]
                    last_progress = time.monotonic()
                    if last_step >= 1 and first_step_s is None:
                        first_step_s = time.perf_counter() - t_start
                    err = float(np.linalg.norm(np.array(est["estimate"]) - truth))
                    advance(last_step, info=f"members {len(est.get('members', []))}  "
                                            f"error {err:8.1f} m")
                if time.monotonic() - last_progress > max(60.0, 3 * args.deadline):
                    raise SwarmError(f"no progress for {time.monotonic() - last_progress:.0f} s "
                                     f"at step {last_step}; see {log_path}")
        # Mission over: the UAVs and the fusion finish by themselves.
        end = time.monotonic() + 15.0
        while time.monotonic() < end and any(c.alive for c in launcher.children
                                             if c.name not in ("router", "recorder")):
            time.sleep(0.05)
        event("bye", f"launcher done: {run_id}", sent=me.seq + 1)
        expected = {"launcher", "fusion"} | {
            f"uav/{c.name[4:]}" for c in launcher.children
            if c.name.startswith("uav-") and c.proc.poll() == 0}
        status_key = f"{keys.prefix}/recorder/status"
        end = time.monotonic() + 10.0
        while time.monotonic() < end:
            st = _recorder_status(session, status_key)
            if st is not None and expected <= set(st.get("byes", [])):
                break
            time.sleep(0.1)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        import signal

        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, signal.SIG_IGN)  # a second Ctrl-C must not cut the cleanup short
        if watch is not None:
            watch.close()
        if session is not None:
            session.close()
        launcher.shutdown()
    wall = time.perf_counter() - t_start
    summary = run_summary(pieces or [mcap_path], sc, args, wall, first_step_s, interrupted)
    if not args.no_report and mcap_path.exists():
        try:
            from logs.run_report import report_recording

            summary["report"] = [str(p) for p in report_recording(mcap_path, out, json_mode=True)]
        except Exception as exc:  # the report is a convenience; the recording is what counts
            summary["report_error"] = str(exc)
    if args.json:
        print(json.dumps(summary))
    _print_run_summary(summary, human)
    if interrupted:
        return 130
    return 0


def run_summary(pieces: list[Path], sc, args, wall: float, first_step_s, interrupted: bool) -> dict:
    from logs.analysis import events_of, loss_report, members_of, result_of, trace_of
    from logs.reader import read_pieces
    from swarm.mission import per_step_stats, steps_to_converge

    mcap_path = pieces[0]
    rec = read_pieces(pieces)
    res = result_of(rec)
    loss = loss_report(rec)
    per = per_step_stats([res]) if res is not None else []
    out = {"uavs": sc.uavs.count, "runs": 1, "steps": sc.run.steps, "seed": sc.run.seed,
           "estimator": args.estimator, "planner": args.planner, "per_step": per,
           "final": ({"median_error_m": per[-1]["median_error_m"],
                      "frac_within_100m": per[-1]["frac_within_100m"],
                      "median_steps_to_100m": (lambda s: s if np.isfinite(s) else None)(
                          steps_to_converge(res.errors))} if per else {}),
           "wall_s": wall, "first_step_s": first_step_s, "mcap": str(mcap_path),
           "messages": len(rec.messages), "lost": loss["lost"], "loss": loss["senders"],
           "members": members_of(rec), "events": events_of(rec), "complete": rec.complete,
           "pieces": [str(p) for p in pieces],
           "interrupted": interrupted, "mode": "realtime" if args.realtime else "lockstep"}
    if res is not None:
        out["truth"] = [float(v) for v in res.truth]
    if getattr(args, "trace", False):
        out["trace"] = trace_of(rec)
    return out


def _print_run_summary(s: dict, stream) -> None:
    from rich.console import Console

    from rich.markup import escape

    c = Console(file=stream)
    if s["per_step"]:
        from swarm.progress import summary_table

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
