"""``swarm conform uav|fusion -- CMD...``: a conformance suite for other people's UAVs and
fusions, in the spirit of Autobahn|Testsuite and h2spec: the program runs through named
cases (a real ``swarm run`` each, with the built-in counterpart), and every requirement is
one row, MUST or SHOULD, pass, fail or unknown, with its evidence (the step, the message).
A JSON report and an HTML page; exit 0 only when every MUST passed (1: one failed, 3: one
could not be run here, e.g. a partition without root).
"""

from __future__ import annotations

import html
import json
import os
import shlex
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

from swarm.commands.options import human
from swarm.kernel.errors import SwarmError, Undecided, UsageError

STEPS = 10
TARGET = 2  # the UAV the program flies as (the others are built-in)


@dataclass(frozen=True)
class Case:
    name: str
    doc: str
    faults: str = ""  # a schedule (TOML), on the program's target
    realtime: bool = False
    root: bool = False  # needs root (network namespaces)


def cases(role: str) -> list[Case]:
    t = f"uav/{TARGET}" if role == "uav" else "fusion"
    msg = f"uav/{TARGET}"  # message faults act on a UAV's samples as the fusion gets them
    # the fusion drives the steps: its windows are in seconds, a UAV's in steps
    window = "until_step = 6" if role == "uav" else "for_s = 2.0"
    return [
        Case("clean", "a mission without faults"),
        Case("pause", f"{t} paused from step 4 ({window}; SIGSTOP, then SIGCONT)",
             f'[[fault]]\nkind = "pause"\ntarget = "{t}"\nstep = 4\n{window}\n'),
        Case("kill-restart", f"{t} killed at step 4, started again ({window}; from where "
                             "the fusion last saw it; a fusion from its journal)",
             f'[[fault]]\nkind = "kill"\ntarget = "{t}"\nstep = 4\n{window}\n'),
        Case("silent-partition", f"{msg}'s link cut silently for steps 4-6 (root)",
             f'[[fault]]\nkind = "partition"\ntarget = "{msg}"\nmode = "silent"\n'
             'step = 4\nuntil_step = 6\n', root=True),
        Case("duplicate-late", f"{msg}'s samples duplicated (steps 3-4) and late (steps 6-7)",
             f'[[fault]]\nkind = "duplicate"\ntarget = "{msg}"\nstep = 3\nuntil_step = 5\n\n'
             f'[[fault]]\nkind = "late"\ntarget = "{msg}"\nstep = 6\nuntil_step = 8\n'),
        Case("realtime-clock", f"real time (x20), {msg}'s clock 1.5 s ahead for 1 s",
             f'[[fault]]\nkind = "clock"\ntarget = "{msg}"\noffset_s = 1.5\nat_s = 2.0\n'
             'for_s = 1.0\n', realtime=True),
        Case("forged-input", f"samples forged on {msg}'s key (a jump, a spoof)",
             f'[[fault]]\nkind = "inject"\ntarget = "{msg}"\ninput = "jump"\ncount = 3\n'
             f'step = 4\n\n[[fault]]\nkind = "inject"\ntarget = "{msg}"\ninput = "spoofed"\n'
             'count = 3\nstep = 6\n'),
    ]


# requirement -> (level, role or "any", the invariants that are its evidence, the text)
REQUIREMENTS = [
    ("runs", "MUST", "any", (), "the mission completes with the program in place, nothing "
                               "lost, no protocol violation"),
    ("answers", "MUST", "uav", ("members_heard", "complete"), "answers every tick; its "
                                                              "samples are fused"),
    ("flies", "MUST", "uav", ("flew_waypoint", "speed_turn"), "flies the feasible waypoint "
                                                              "it is given, within speed and "
                                                              "turn limits"),
    ("separation", "MUST", "any", ("distance",), "keeps the distance limits (r_min, r_max)"),
    ("measures", "MUST", "uav", ("rss_plausible",), "measures plausibly: each sample and its "
                                                    "mean within 6 sigma of the channel model"),
    ("estimates", "MUST", "fusion", ("steps", "complete", "waypoints_recorded"),
     "one estimate per step, each step's waypoints given"),
    ("fuses", "MUST", "fusion", ("fused_once", "members_only", "acknowledged_recorded",
                                 "members_heard"),
     "fuses each sample at most once, only from members, every member heard"),
    ("membership", "MUST", "any", ("membership", "members_only"),
     "members follow the recorded liveliness"),
    ("verdict", "SHOULD", "any", None, "swarm check finds nothing unknown either"),
]


def requirements(role: str) -> list[tuple]:
    return [r for r in REQUIREMENTS if r[2] in (role, "any")]


def run_case(role: str, program: list[str], case: Case, out: Path) -> dict:
    """One case: a real run with the program in place, then its verdict."""
    from swarm.commands.bounded import run_bounded
    from swarm.kernel.interpreter import swarm_command

    run_id = f"conform-{role}-{case.name}-{uuid.uuid4().hex[:4]}"
    cmd = [*swarm_command(), "run", "--run-id", run_id, "--out", str(out), "--steps",
           str(STEPS), "--quiet", "--no-report", "--json", "--overwrite",
           *(["--uav-exec", f"{TARGET}:{shlex.join(program)}"] if role == "uav" else
             ["--fusion-exec", shlex.join(program)])]
    if case.faults:
        sched = out / f"{case.name}.toml"
        sched.write_text(case.faults)
        cmd += ["--faults", str(sched)]
    if case.realtime:
        cmd += ["--realtime", "--speed", "20"]
    elif case.faults:
        cmd += ["--pace", "0.05"]
    t = time.perf_counter()
    p, stopped = run_bounded(cmd, 300.0)
    summary = None
    try:
        summary = json.loads(p.stdout) if p.stdout.strip() else None
    except ValueError:
        pass
    last = (p.stderr.strip().splitlines() or [f"exit {p.returncode}"])[-1]
    return {"case": case.name, "doc": case.doc, "run_id": run_id, "exit": p.returncode,
            "stopped": stopped, "error": None if p.returncode == 0 else last,
            "summary": summary, "wall_s": round(time.perf_counter() - t, 2)}


def judge(role: str, result: dict) -> list[dict]:
    """One row per requirement of ``role`` for a case's result."""
    rows = []
    s = result["summary"] or {}
    check = s.get("check") or {}
    by_check = {}
    for v in check.get("violations", []):
        by_check.setdefault(v["check"], v)
    unknown = [u for u in check.get("unknown", [])]
    for name, level, _who, evidence, text in requirements(role):
        row = {"case": result["case"], "requirement": name, "level": level, "text": text}
        if name == "runs":  # (the checker's refutations are the other rows')
            refuted = (result["error"] or "").find("the checker refutes the run") >= 0
            ok = bool(s) and s.get("complete") and s.get("lost") == 0 and (
                result["exit"] == 0 or refuted)
            row.update(status="pass" if ok else "fail",
                       evidence="completed, lost 0" if ok else result["error"] or
                       f"lost {s.get('lost')}")
        elif not s:
            row.update(status="fail", evidence=result["error"] or "no summary")
        elif evidence is None:
            row.update(status="pass" if not unknown and check.get("status") == "ok" else
                       "fail", evidence="; ".join(unknown[:2]) or check.get("status", "?"))
        else:
            hit = next((by_check[e] for e in evidence if e in by_check), None)
            if hit is not None:
                row.update(status="fail", evidence=f"step {hit['step']} {hit['key']}: "
                                                   f"{hit['text']}")
            elif check.get("violation_count"):  # more than the summary kept: not ours
                row.update(status="pass", evidence="none of its invariants refuted")
            else:
                row.update(status="pass", evidence=f"{', '.join(evidence)}: ok")
        rows.append(row)
    return rows


def cmd_conform(args) -> int:
    role = args.role
    rest = list(args.program)
    if "--" in rest:  # options may stand between the role and the program's --
        cut = rest.index("--")
        _options().parse_args(rest[:cut], namespace=args)
        rest = rest[cut + 1:]
    program = rest
    if not program:
        raise UsageError("conform: give the program after --, e.g. swarm conform uav -- node "
                         "examples/uav.js")
    chosen = cases(role)
    if args.cases:
        names = {c.name for c in chosen}
        bad = [n for n in args.cases.split(",") if n not in names]
        if bad:
            raise UsageError(f"--cases: {bad[0]!r} is not a case ({', '.join(sorted(names))})")
        chosen = [c for c in chosen if c.name in args.cases.split(",")]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stream = human(args)
    rows = []
    for case in chosen:
        if case.root and os.geteuid() != 0:
            rows += [{"case": case.name, "requirement": n, "level": lv, "text": t,
                      "status": "unknown", "evidence": "not run: this case needs root "
                                                      "(network namespaces)"}
                     for n, lv, _w, _e, t in requirements(role)]
            print(f"{case.name}: not run (needs root)", file=stream, flush=True)
            continue
        print(f"{case.name}: {case.doc} ...", file=stream, flush=True)
        rows += judge(role, run_case(role, program, case, out))
    report = {"role": role, "program": program, "steps": STEPS, "rows": rows,
              "must_failed": sum(r["level"] == "MUST" and r["status"] == "fail" for r in rows),
              "must_unknown": sum(r["level"] == "MUST" and r["status"] == "unknown"
                                  for r in rows),
              "passed": sum(r["status"] == "pass" for r in rows)}
    report["ok"] = not report["must_failed"] and not report["must_unknown"]
    (out / "conform.json").write_text(json.dumps(report, indent=1))
    (out / "conform.html").write_text(html_report(report))
    print_rows(rows, stream)
    if args.json:
        print(json.dumps(report))
    print(f"report: {out / 'conform.json'}, {out / 'conform.html'}", file=stream)
    if report["must_failed"]:
        raise SwarmError(f"FAILED: {report['must_failed']} MUST requirement(s) not met "
                         f"(see {out / 'conform.html'})")
    if report["must_unknown"]:
        raise Undecided(f"UNKNOWN: {report['must_unknown']} MUST requirement(s) could not be "
                        "checked here")
    return 0


def print_rows(rows: list[dict], stream) -> None:
    from rich.markup import escape
    from rich.table import Table

    from swarm.kernel.terminal import console

    t = Table(title="conformance")
    for col in ("case", "requirement", "level", "result", "evidence"):
        t.add_column(col)
    for r in rows:
        word = {"pass": "pass", "fail": "FAIL", "unknown": "UNKNOWN"}[r["status"]]
        t.add_row(r["case"], r["requirement"], r["level"], word, escape(r["evidence"][:160]))
    console(stream, width=150).print(t)


def html_report(report: dict) -> str:
    colour = {"pass": "#2e7d32", "fail": "#c62828", "unknown": "#ef6c00"}
    body = "".join(
        f"<tr><td>{html.escape(r['case'])}</td><td>{html.escape(r['requirement'])}</td>"
        f"<td>{r['level']}</td><td style='color:{colour[r['status']]}'><b>{r['status']}</b>"
        f"</td><td>{html.escape(r['text'])}</td><td>{html.escape(r['evidence'])}</td></tr>"
        for r in report["rows"])
    verdict = "conforms" if report["ok"] else "does not conform"
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>swarm conform "
            f"{report['role']}</title><style>body{{font-family:sans-serif}} td,th{{padding:4px"
            f" 8px;border-bottom:1px solid #ddd;text-align:left}}</style></head><body>"
            f"<h1>swarm conform {report['role']}: {verdict}</h1><p><code>"
            f"{html.escape(shlex.join(report['program']))}</code>: {report['passed']} of "
            f"{len(report['rows'])} rows pass; MUST failed: {report['must_failed']}, MUST "
            f"unknown: {report['must_unknown']}</p><table><tr><th>case</th><th>requirement"
            f"</th><th>level</th><th>result</th><th>what</th><th>evidence</th></tr>{body}"
            f"</table></body></html>")


def _options(p=None):
    """conform's options, on its parser and on what stands before the program's --."""
    import argparse

    p = p or argparse.ArgumentParser(prog="swarm conform", add_help=False)
    p.add_argument("--cases", metavar="A,B", help="only these cases (default: all)")
    p.add_argument("--out", default="runs/conform", metavar="DIR")
    p.add_argument("--json", action="store_true", help="the report on stdout too")
    return p


def add_parsers(sub) -> None:
    import argparse

    p = sub.add_parser("conform", help="a conformance suite for a UAV or a fusion of "
                                       "another language (the stdio protocol v1)",
                       usage="swarm conform [--cases A,B] [--out DIR] [--json] {uav,fusion} "
                             "[--cases ...] -- CMD...")
    _options(p)
    p.add_argument("role", choices=("uav", "fusion"))
    p.add_argument("program", nargs=argparse.REMAINDER, help="-- then the program's command "
                                                             "line")
    p.set_defaults(func=cmd_conform)
