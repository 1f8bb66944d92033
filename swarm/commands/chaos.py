"""``swarm chaos``: seeded random fault schedules (``swarm.runtime.faults.chaos``), each run
for real with ``swarm run`` and checked (``swarm check``), with ``--replay-check`` twice."""

from __future__ import annotations

import json
import shlex
import shutil
import time
from pathlib import Path

from swarm.commands.bounded import run_bounded
from swarm.commands.chaos_report import print_chaos_table, print_reproductions
from swarm.commands.check import check_files, same_history, verdict_exit
from swarm.commands.options import (HelpFromKinds, add_fusion_loop, float_in, human,
                                    int_at_least, nonneg_int, positive_int)
from swarm.kernel.errors import Interrupted, SwarmError, UsageError
from swarm.kernel.interpreter import swarm_command
from swarm.kernel.events import detail_of

# -- swarm chaos -------------------------------------------------------------------------------


def chaos_kinds(args) -> list[str]:
    from swarm.runtime.faults import kinds as registry
    from swarm.runtime.faults.chaos import default_kinds

    known = registry.names()
    if args.hosts:
        from swarm.runtime.faults.chaos import host_kinds

        drawn = host_kinds()
        kinds = [k.strip() for k in (args.kinds or ",".join(drawn)).split(",") if k.strip()]
        bad = [k for k in kinds if k not in drawn]
        if bad or not kinds:
            raise UsageError(f"--kinds: over --hosts chaos draws {', '.join(drawn)}"
                             + (f", not {bad[0]!r}" if bad else ""))
        return kinds
    if args.kinds is not None:
        kinds = [k.strip() for k in args.kinds.split(",") if k.strip()]
        if not kinds:
            raise UsageError("--kinds is empty: name the kinds to draw from (or leave it out "
                             "for every kind this machine can inject)")
        bad = [k for k in kinds if k not in known]
        if bad:
            raise UsageError(f"--kinds: {bad[0]!r} is not one of {', '.join(known)}")
        for k in kinds:
            if not set(registry.get(k).targets) - {"host"}:
                raise UsageError(f"--kinds {k}: a fault of hosts, for chaos --hosts")
            if registry.get(k).realtime_only and not args.realtime:
                raise UsageError(f"--kinds {k} needs --realtime")
            why = registry.get(k).probe()
            if why is not None:
                raise UsageError(f"--kinds {k}: {why}")
        return kinds
    # what this machine can do, nothing else
    return [k for k in default_kinds(args.realtime, network_ok=True)
            if registry.get(k).probe() is None]


def recovery_times(files) -> list[float]:
    """Seconds from each heal to the healed UAV's next fused sample (or the next estimate,
    for the fusion and the recorder)."""
    from logs.analysis import history_of
    from logs.reader import read_pieces

    h = history_of(read_pieces(list(files)))
    ests = [(e.log_time, e.msg) for e in h.estimates()]
    out = []
    for e in h.of_kind("event"):
        ev = e.msg
        if ev.kind != "heal" or ev.sender != "launcher":
            continue
        d = detail_of(ev)
        targets = d.targets if d is not None else []
        for t_est, est in ests:
            if t_est <= e.log_time:
                continue
            uavs = [int(t[4:]) for t in targets if t.startswith("uav/")]
            if not uavs or any(r.uav_id in uavs for r in est.fused):
                out.append((t_est - e.log_time) / 1e9)
                break
    return out


def run_one(args, kinds, seed: int, out: Path) -> dict:
    """One chaos run: schedule, real `swarm run`, checker verdict, timeline."""
    from swarm.runtime.faults.schedule import to_toml

    out.mkdir(parents=True, exist_ok=True)
    entries = draw_schedule(args, kinds, seed)
    sched = out / "faults.toml"
    sched.write_text(to_toml(entries))
    run_id = f"chaos-{seed}"
    cmd = [*swarm_command(), "run", "--faults", str(sched), "--run-id", run_id,
           "--out", str(out), "--json", "--quiet", "--overwrite", "--no-check",
           *run_options(args, seed)]  # (the checker's verdict is taken below, once)
    t = time.perf_counter()
    p, stopped = run_bounded(cmd, args.run_timeout)
    row = {"seed": seed, "schedule": str(sched), "faults": len(entries),
           "kinds": sorted({e["kind"] for e in entries}), "wall_s": time.perf_counter() - t,
           "reproduce": reproduce_line(args, kinds, seed), "violations": [],
           "interrupted": stopped == "interrupted"}
    summary = None
    if p.stdout.strip():
        try:
            summary = json.loads(p.stdout)
        except ValueError:
            summary = None
    pieces = summary.get("pieces", []) if summary else [str(out / f"{run_id}.mcap")]
    pieces = [x for x in pieces if Path(x).exists()]
    row["mcap"] = pieces[0] if pieces else None
    row["pieces"] = pieces
    run_failure = how_the_run_failed(args, p, stopped)
    if run_failure:
        row["violations"].append(violation("run", run_failure))
    if pieces:
        judge_recording(row, pieces, out / f"{run_id}_timeline.png", out / "verdict.json")
    elif p.returncode == 0:
        row["violations"].append(violation("recording", "no recording was written"))
    row["lost"] = summary.get("lost") if summary else None
    if args.replay_check and not row["interrupted"]:
        replay_check(args, cmd, row, entries, out)
    row["status"] = "failed" if row["violations"] else "unknown" if row.get("unknown") else "ok"
    row["ok"] = row["status"] == "ok"
    return row


def draw_schedule(args, kinds, seed: int) -> list[dict]:
    """The seed's schedule, over this machine or over the cluster's hosts."""
    from swarm.runtime.faults.chaos import generate, generate_hosts

    if args.hosts:
        c = args.cluster
        return generate_hosts(seed, hosts=[h.name for h in c.hosts],
                              fusion_host=c.host_of("fusion").name, uavs=args.uavs,
                              steps=args.steps, kinds=kinds, replicas=len(c.fusion_hosts) > 1)
    return generate(seed, uavs=args.uavs, steps=args.steps, kinds=kinds,
                    realtime=args.realtime, replicas=args.fusion_replicas,
                    etcd_members=args.etcd_members)


def run_options(args, seed: int) -> list[str]:
    """The options of the run of one seed (besides its schedule and outputs)."""
    opts = ["--uavs", str(args.uavs), "--steps", str(args.steps), "--seed", str(seed),
            "--deadline", str(args.deadline), "--pace", str(args.pace)]
    if args.realtime:
        opts += ["--realtime", "--speed", str(args.speed)]
    if args.hosts:
        opts += ["--hosts", str(args.hosts)]
    if args.secure:
        opts.append("--secure")
    for cmd in args.uav_exec or ():
        opts += ["--uav-exec", cmd]
    if args.fusion_exec:
        opts += ["--fusion-exec", args.fusion_exec]
    if args.mutant:
        opts += ["--mutant", args.mutant]
    if args.fusion_replicas > 1:
        opts += ["--fusion-replicas", str(args.fusion_replicas), "--etcd-members",
                 str(args.etcd_members), "--lease-ttl", "2"]
    return opts


def reproduce_line(args, kinds, seed: int) -> str:
    """The command that runs this seed again, alone."""
    return f"swarm chaos --seed {seed} --runs 1 " + " ".join(
        [f"--uavs {args.uavs}", f"--steps {args.steps}", f"--kinds {','.join(kinds)}",
         f"--deadline {args.deadline}"]
        + (["--realtime", f"--speed {args.speed}"] if args.realtime else [])
        + ([f"--hosts {args.hosts}"] if args.hosts else [])
        + (["--secure"] if args.secure else [])
        + [f"--uav-exec {shlex.quote(c)}" for c in args.uav_exec or ()]
        + ([f"--fusion-exec {shlex.quote(args.fusion_exec)}"] if args.fusion_exec else [])
        + ([f"--mutant {args.mutant}"] if args.mutant else [])
        + ([f"--fusion-replicas {args.fusion_replicas} --etcd-members {args.etcd_members}"]
           if args.fusion_replicas > 1 else []))


def violation(check: str, text: str, key: str = "") -> dict:
    return {"check": check, "step": None, "key": key, "seq": None, "text": text}


def how_the_run_failed(args, p, stopped) -> str | None:
    """Why the run itself did not do what was asked (None: it did)."""
    if stopped == "timeout":
        return f"swarm run took longer than --run-timeout {args.run_timeout:g} s and was stopped"
    if stopped == "interrupted":
        return "interrupted (Ctrl-C): the run was stopped before its mission ended"
    if p.returncode != 0:
        last = (p.stderr.strip().splitlines() or [f"exit {p.returncode}"])[-1]
        return f"swarm run exited {p.returncode}: {last}"
    return None


def judge_recording(row: dict, pieces: list, timeline: Path, verdict_path: Path) -> None:
    """The checker's verdict on the run's recording, into ``row`` (and ``verdict_path``)."""
    try:
        verdict = check_files(pieces)
    except SwarmError as exc:  # a recording the checker cannot read is a failed run
        verdict = {"status": "failed", "ok": False, "unknown": [], "checks": [],
                   "violations": [violation("recording", str(exc), key=pieces[0])],
                   "warnings": []}
    verdict_path.write_text(json.dumps(verdict))
    row["violations"] += verdict["violations"]
    row["unknown"] = verdict["unknown"]
    row["warnings"] = verdict["warnings"]
    row["recovery_s"] = recovery_times(pieces)
    row["timeline"] = str(timeline) if timeline.exists() else None  # the run's own report


def replay_check(args, cmd: list[str], row: dict, entries: list[dict], out: Path) -> None:
    """The same seed and schedule once more, into ``out/again``: its history must be the
    first run's, step by step (a difference is a violation naming the first step and key).
    A schedule with a packet-level kind (its effect depends on packet timing) is run, but
    not held to it."""
    from logs.compare import describe
    from swarm.runtime.faults import kinds as registry

    timing = sorted({e["kind"] for e in entries if not registry.get(e["kind"]).reproducible})
    again = out / "again"
    i = cmd.index("--out")
    p, stopped = run_bounded(cmd[:i + 1] + [str(again)] + cmd[i + 2:], args.run_timeout)
    row["interrupted"] = stopped == "interrupted"
    first, second = row.get("pieces") or [], []
    if p.stdout.strip():
        try:
            second = [x for x in json.loads(p.stdout).get("pieces", []) if Path(x).exists()]
        except ValueError:
            second = []
    if timing:
        row["replay"] = f"not compared: {', '.join(timing)} depend on packet timing"
        return
    if not first or not second:
        row["replay"] = "FAILED"
        row["violations"].append({"check": "replay", "step": None, "key": "", "seq": None,
                                  "text": "the second run left no recording to compare"})
        return
    d = same_history(first, second)
    row["replay"] = "identical" if d is None else "DIFFERENT"
    if d is not None:
        row["violations"].append({"check": "replay", "step": d["step"], "key": d["key"],
                                  "seq": None, "text": f"run again, the history differs: "
                                                       f"{describe(d)}"[:400]})


def cmd_chaos(args) -> int:
    from swarm.commands.progress import progress_bar

    kinds = checked_session(args)
    out = claim_out(Path(args.out), args.overwrite)
    stream = human(args)
    print(f"swarm chaos: {args.runs} runs from seed {args.seed}, N={args.uavs}, "
          f"{args.steps} steps, kinds {','.join(kinds)}; results in {out}", file=stream)
    rows = []
    t0 = time.perf_counter()
    with progress_bar("chaos", total=args.runs, enabled=not args.quiet) as advance:
        for r in range(args.runs):
            seed = args.seed + r
            row = run_one(args, kinds, seed, out / f"run-{seed}")
            rows.append(row)
            advance(r + 1, info=f"seed {seed}: {row['status']}")
            if row["interrupted"]:
                break  # the interrupted run was stopped cleanly and checked: the summary
    if args.shrink:
        shrink_failures(rows, stream)
    wall = time.perf_counter() - t0
    status = ("failed" if any(r["status"] == "failed" for r in rows) else
              "unknown" if any(r["status"] == "unknown" for r in rows) else "ok")
    summary = {"status": status, "ok": status == "ok", "runs": rows, "kinds": kinds,
               "interrupted": bool(rows and rows[-1]["interrupted"]),
               "wall_s": wall, "runs_per_minute": 60.0 * len(rows) / wall if wall else None}
    from swarm.kernel.files import write_atomic

    write_atomic(out / "summary.json", json.dumps(summary, indent=1))
    print_chaos_table(rows, stream)
    print_reproductions(rows, stream)
    print(f"{sum(r['ok'] for r in rows)} of {len(rows)} runs passed in {wall:.0f} s; "
          f"{out / 'summary.json'}", file=stream)
    if args.json:
        print(json.dumps(summary))
    if rows and rows[-1]["interrupted"]:
        raise Interrupted()
    return verdict_exit(status)


def shrink_failures(rows: list[dict], stream) -> None:
    """Every failing seed shrunk to the faults it needs (``swarm shrink``), into its row."""
    from swarm.commands.shrink import shrink

    for row in rows:
        if row["status"] != "failed" or not row.get("pieces"):
            continue
        print(f"seed {row['seed']}: shrinking ...", file=stream, flush=True)
        try:
            row["shrunk"] = shrink(row["pieces"], Path(row["pieces"][0]).with_suffix(".shrink"),
                                   lambda text: print(f"  {text}", file=stream, flush=True))
        except SwarmError as exc:  # it does not reproduce, or is not the checker's finding
            row["shrunk"] = {"error": str(exc)}


def checked_session(args) -> list[str]:
    """The kinds a session of ``args`` draws, once its options are known to fit together."""
    if args.replay_check and args.realtime:
        raise UsageError("--replay-check needs lockstep: a real-time run's history depends on "
                         "its clocks")
    if args.hosts:
        from swarm.runtime.cluster import load

        if args.realtime:
            raise UsageError("--hosts chaos runs in lockstep (leave out --realtime)")
        args.cluster = load(args.hosts)
        args.uavs = len(args.cluster.uav_ids)  # the cluster's UAVs
    kinds = chaos_kinds(args)
    if not kinds:
        raise UsageError("no fault kind this machine can inject was asked for")
    return kinds


def claim_out(out: Path, overwrite: bool) -> Path:
    """The session's folder: refused when it holds an earlier session, unless replaced."""
    earlier = sorted(out.glob("run-*")) + [p for p in [out / "summary.json"] if p.exists()]
    if earlier and not overwrite:
        raise UsageError(f"{out} holds an earlier chaos session ({earlier[0].name}, ...): "
                         "another --out, or --overwrite to replace it")
    for p in earlier:  # replaced whole: no stale run beside a summary that omits it
        shutil.rmtree(p) if p.is_dir() else p.unlink()
    out.mkdir(parents=True, exist_ok=True)
    return out


def hosts_help(kinds) -> str:
    """``--hosts``'s help: the kinds chaos draws over a cluster, from the registry."""
    from swarm.runtime.faults.chaos import host_kinds

    return (f"runs over a cluster (swarm run --hosts), drawing {', '.join(host_kinds())}, "
            "each as it draws itself over hosts (partitions in Jepsen's shapes: isolated, "
            "halves, bridge)")


def add_parsers(sub) -> None:
    p = sub.add_parser("chaos", help="seeded random fault schedules, each run for real and "
                                     "checked")
    p.add_argument("--seed", type=nonneg_int, default=0, metavar="S",
                   help="run r uses seed S + r (schedule and mission)")
    p.add_argument("--runs", type=positive_int, default=5, metavar="R")
    p.add_argument("--steps", type=int_at_least(8), default=40, metavar="K")
    p.add_argument("--uavs", type=int_at_least(1, 60), default=3, metavar="N")
    p.add_argument("--kinds", metavar="K1,K2", help="fault kinds to draw from (default: every "
                                                    "kind this machine can inject)")
    p.add_argument("--out", default="runs/chaos", metavar="DIR")
    p.add_argument("--json", action="store_true", help="summary.json on stdout too")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an earlier chaos session's results in --out")
    p.add_argument("--replay-check", action="store_true",
                   help="run every seed twice and require the same history, step by step "
                        "(lockstep; kinds that depend on packet timing are not compared)")
    p.add_argument("--realtime", action="store_true", help="real-time runs (at_s/for_s)")
    p.add_argument("--hosts", metavar="CLUSTER.toml", action=HelpFromKinds,
                   help_of=hosts_help)
    p.add_argument("--shrink", action="store_true",
                   help="shrink every failing seed to the faults it needs (swarm shrink)")
    p.add_argument("--secure", action="store_true",
                   help="every run with --secure (TLS, a certificate per process, access "
                        "control; over --hosts too)")
    from swarm.commands.run import add_programs

    add_programs(p)
    p.add_argument("--fusion-replicas", type=int_at_least(1, 5), default=1, metavar="K",
                   help="runs with K fusion replicas (swarm run --fusion-replicas): the fusion "
                        "is hit as fusion/leader or fusion/standby")
    p.add_argument("--etcd-members", type=int, choices=(1, 3), default=1, metavar="M",
                   help="with replicas: 3 lets chaos hit etcd members too")
    p.add_argument("--speed", type=float_in(1.0, 1000.0), default=20.0, metavar="X")
    p.add_argument("--run-timeout", type=float_in(10.0, 86400.0), default=900.0, metavar="S",
                   help="a run that takes longer fails")
    add_fusion_loop(p)
    p.set_defaults(func=cmd_chaos, deadline=2.0)
