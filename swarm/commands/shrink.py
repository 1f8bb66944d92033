"""``swarm shrink RECORDING...``: a failed run shrunk to its cause.

A failing chaos seed hands over every fault it drew; the one that matters is usually one
of them, on fewer steps. The recording holds what the run was (its scenario and seed, its
schedule, its options: ``swarm.runtime.run_options``), so this re-runs it in lockstep with
ever smaller schedules, as Hypothesis' shrinker does: each reduction is accepted only if the
run still fails the same invariant, and the result is the smallest failing case found,
never one that passes. The reductions, in order: drop faults (delta debugging), shorten the
windows, narrow the targets, shorten the mission. A failure that needs no fault shrinks to
none and says so; one that does not reproduce says so (exit 3).
"""

from __future__ import annotations

import json
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from swarm.commands.options import human
from swarm.kernel.errors import Undecided, UsageError


@dataclass
class Case:
    """What a re-run is: its schedule entries and the mission's steps."""

    faults: list[dict]
    steps: int


@dataclass
class Shrinker:
    recorded: dict  # scenario TOML, options, the invariant to fail
    work: Path
    say: object = print
    runs: int = 0
    log: list = field(default_factory=list)

    def fails(self, case: Case) -> bool:
        """Whether a lockstep re-run of ``case`` fails the recorded invariant."""
        from swarm.commands.bounded import run_bounded
        from swarm.kernel.interpreter import swarm_command
        from swarm.runtime.faults.schedule import to_toml

        self.runs += 1
        run_id = f"shrink-{self.runs}-{uuid.uuid4().hex[:4]}"
        cmd = [*swarm_command(), "run", "--run-id", run_id, "--out", str(self.work), "--quiet",
               "--no-report", "--json", "--overwrite", "--scenario",
               str(self.recorded["scenario_path"]), "--steps", str(case.steps),
               *self.recorded["options"]]
        if case.faults:
            f = self.work / f"{run_id}.faults.toml"  # (<run>.toml is the run's scenario)
            f.write_text(to_toml(case.faults))
            cmd += ["--faults", str(f)]
        p, _stopped = run_bounded(cmd, 600.0)
        try:
            summary = json.loads(p.stdout) if p.stdout.strip() else {}
        except ValueError:
            summary = {}
        names = {v["check"] for v in (summary.get("check") or {}).get("violations") or []}
        return self.recorded["invariant"] in names

    def accept(self, what: str, case: Case) -> None:
        self.log.append(what)
        self.say(f"shrink: {what} (run {self.runs})")

    # -- the reductions -------------------------------------------------------------------
    def drop_faults(self, case: Case) -> Case:
        """Delta debugging (ddmin) over the faults: the complement of a chunk first, then
        the chunk itself, the chunks halved when neither fails."""
        faults, n = list(case.faults), 2
        while len(faults) >= 2:
            size = max(1, len(faults) // n)
            chunks = [faults[i:i + size] for i in range(0, len(faults), size)]
            reduced = False
            for i, chunk in enumerate(chunks):
                rest = [f for c in chunks[:i] + chunks[i + 1:] for f in c]
                for trial in (rest, chunk):
                    if len(trial) < len(faults) and self.fails(Case(trial, case.steps)):
                        self.accept(f"{len(faults)} -> {len(trial)} fault(s)", case)
                        faults, reduced = trial, True
                        break
                if reduced:
                    break
            if reduced:
                n = max(n - 1, 2)
            elif size == 1:
                break
            else:
                n = min(n * 2, len(faults))
        return Case(faults, case.steps)

    def shorten_windows(self, case: Case) -> Case:
        faults = [dict(f) for f in case.faults]
        for f in faults:
            if isinstance(f.get("until_step"), int) and f["until_step"] > f["step"] + 1:
                for until in (f["step"] + 1, (f["step"] + f["until_step"]) // 2):
                    trial = [dict(g, until_step=until) if g is f else g for g in faults]
                    if until < f["until_step"] and self.fails(Case(trial, case.steps)):
                        self.accept(f"fault at step {f['step']}: window to step {until}", case)
                        f["until_step"] = until
                        break
            if isinstance(f.get("for_s"), (int, float)) and f["for_s"] > 0.5:
                trial = [dict(g, for_s=f["for_s"] / 2) if g is f else g for g in faults]
                if self.fails(Case(trial, case.steps)):
                    self.accept(f"fault at step {f['step']}: for {f['for_s'] / 2:g} s", case)
                    f["for_s"] = f["for_s"] / 2
        return Case(faults, case.steps)

    def narrow_targets(self, case: Case) -> Case:
        faults = [dict(f) for f in case.faults]
        for f in faults:
            targets = f.get("target")
            if isinstance(targets, list) and len(targets) > 1:
                for one in targets:
                    trial = [dict(g, target=one) if g is f else g for g in faults]
                    if self.fails(Case(trial, case.steps)):
                        self.accept(f"fault at step {f['step']}: target {one} only", case)
                        f["target"] = one
                        break
        return Case(faults, case.steps)

    def shorten_mission(self, case: Case, failing_step: int) -> Case:
        """The mission cut to the failing step (a step after every fault's end at least)."""
        ends = [max(f.get("step") or 0, f.get("until_step") or 0) for f in case.faults]
        low = max([failing_step, *[e + 1 for e in ends], 2])
        steps = case.steps
        for trial in (low, (low + steps) // 2):
            if trial < steps and self.fails(Case(case.faults, trial)):
                self.accept(f"mission {steps} -> {trial} steps", case)
                return Case(case.faults, trial)
        return case


def recorded_run(files, work: Path) -> dict:
    """What the recording says the run was, and the invariant it failed."""
    from logs.checks import check
    from logs.reader import read_pieces
    from swarm.kernel import toml_files

    rec = read_pieces(list(files))
    meta = rec.metadata
    verdict = check(rec).as_dict()
    if not verdict["violations"]:
        raise UsageError(f"{files[0]}: the checker refutes nothing in it ({verdict['status']}): "
                         "nothing to shrink")
    first = verdict["violations"][0]
    scenario = meta.get("swarm.scenario", {}).get("toml")
    if not scenario:
        raise UsageError(f"{files[0]}: no scenario recorded: the run cannot be made again")
    text = meta.get("swarm.faults", {}).get("toml") or ""
    faults = list(toml_files.parse(text, "the recorded schedule", UsageError).get("fault", []))
    if any("at_s" in f for f in faults):
        raise UsageError("shrink re-runs in lockstep: a real-time schedule (at_s) cannot be "
                         "replayed step for step")
    work.mkdir(parents=True, exist_ok=True)
    path = work / "scenario.toml"
    path.write_text(scenario)
    run = meta.get("swarm.run", {})
    return {"scenario_path": path, "options": options_of(json.loads(run.get("options", "{}"))),
            "invariant": first["check"], "text": first["text"],
            "step": first["step"] or 1, "faults": faults, "steps": int(run.get("steps", 1))}


def options_of(o: dict) -> list[str]:
    """``swarm run``'s options from what the recording kept of them (always lockstep)."""
    out = ["--estimator", o.get("estimator", "grid"), "--planner", o.get("planner", "fim"),
           "--deadline", str(o.get("deadline", 10.0)), "--pace", str(o.get("pace", 0.0))]
    if (o.get("fusion_replicas") or 1) > 1:
        out += ["--fusion-replicas", str(o["fusion_replicas"]), "--etcd-members",
                str(o.get("etcd_members") or 1), "--lease-ttl", str(o.get("lease_ttl") or 3)]
    for cmd in o.get("uav_exec") or ():
        out += ["--uav-exec", cmd]
    if o.get("fusion_exec"):
        out += ["--fusion-exec", o["fusion_exec"]]
    if o.get("mutant"):
        out += ["--mutant", o["mutant"]]
    return out


def shrink(files, work: Path, say) -> dict:
    """The smallest failing case found for the run recorded in ``files``."""
    rec = recorded_run(files, work)
    s = Shrinker(rec, work, say)
    case = Case(rec["faults"], rec["steps"])
    say(f"shrink: the run fails {rec['invariant']} at step {rec['step']}: {rec['text']}")
    if not s.fails(case):
        raise Undecided(f"UNKNOWN: the failure does not reproduce (a lockstep re-run of the "
                        f"recorded schedule passes {rec['invariant']}): nothing to shrink")
    if case.faults and s.fails(Case([], case.steps)):
        s.accept(f"{len(case.faults)} -> 0 faults: the failure needs none", case)
        case = Case([], case.steps)
    for step in (s.drop_faults, s.shorten_windows, s.narrow_targets):
        case = step(case) if case.faults else case
    case = s.shorten_mission(case, rec["step"])
    return {"invariant": rec["invariant"], "faults": case.faults, "steps": case.steps,
            "runs": s.runs, "reductions": s.log, "needs_no_fault": not case.faults}


def cmd_shrink(args) -> int:
    from swarm.runtime.faults.schedule import to_toml

    stream = human(args)
    work = Path(args.work) if args.work else Path(args.files[0]).with_suffix(".shrink")
    out = shrink(args.files, work, lambda text: print(text, file=stream, flush=True))
    toml = to_toml(out["faults"])
    if args.out:
        Path(args.out).write_text(toml)
    print(f"shrunk in {out['runs']} runs: fails {out['invariant']} with "
          f"{len(out['faults'])} fault(s) in {out['steps']} steps" +
          (" (it needs no fault)" if out["needs_no_fault"] else ""), file=stream)
    print(toml or "# no fault: the failure needs none", file=stream)
    if args.json:
        print(json.dumps(out))
    return 0


def add_parsers(sub) -> None:
    p = sub.add_parser("shrink", help="shrink a failed run's schedule to what makes it fail "
                                      "(re-runs in lockstep)")
    p.add_argument("files", nargs="+", metavar="RECORDING.mcap", help="the run (its pieces)")
    p.add_argument("--out", metavar="FILE.toml", help="write the shrunk schedule here")
    p.add_argument("--work", metavar="DIR", help="where the re-runs go (default: beside it)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=cmd_shrink)
