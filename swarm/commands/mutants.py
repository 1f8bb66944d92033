"""``swarm mutants``: planted bugs the checker must catch (a testing aid).

Each mutant is the built-in UAV or fusion with one small thing wrong (``agents.mutants``,
``fusion.mutants``); this runs each in a real mission under the faults it needs (seeded:
seed S is the mission's seed and the fault's step), until ``swarm check`` fails the run or
the seeds run out, and reports per mutant: caught or survived, by which invariant, at which
seed and step, and the mutation score. A survivor is a finding: an invariant to strengthen
(or add), never a mutant to weaken.
"""

from __future__ import annotations

import json
import random
import time
from dataclasses import dataclass
from pathlib import Path

from swarm.commands.options import human, positive_int
from swarm.kernel.errors import SwarmError


@dataclass(frozen=True)
class Mutant:
    name: str
    doc: str
    faults: str = ""  # a schedule template; {step} is drawn from the seed
    options: tuple[str, ...] = ()  # more of swarm run's options (replicas...)
    scenario: str = ""  # a scenario file (TOML) it needs
    steps: int = 14


CATALOGUE = (
    Mutant("turn-limit", "the fusion commands headings past the turn limit"),
    Mutant("speed", "the fusion commands waypoints two steps ahead"),
    Mutant("separation", "the fusion plans without the distance limits, and says nothing",
           scenario="[uavs]\nr_min_m = 1500.0\n"),
    Mutant("hold-last", "the fusion fuses a silent member's last sample again",
           '[[fault]]\nkind = "pause"\ntarget = "uav/2"\nstep = {step}\n'
           'until_step = {until}\n'),
    Mutant("non-member", "the fusion takes a UAV without a token for a member",
           '[[fault]]\nkind = "inject"\ntarget = "uav/2"\ninput = "unknown_sender"\n'
           'count = 2\nstep = {step}\n'),
    Mutant("seq-reuse", "a restarted UAV numbers its messages from 1 again",
           '[[fault]]\nkind = "kill"\ntarget = "uav/2"\nstep = {step}\nuntil_step = {until}\n'),
    Mutant("two-estimates", "the fusion publishes two different estimates of step 3"),
    Mutant("after-end", "a UAV sends a sample after the mission's end"),
    Mutant("stale-term", "a UAV obeys an order of a stale term (no fence)",
           '[[fault]]\nkind = "inject"\ntarget = "uav/2"\ninput = "stale_waypoint"\n'
           'count = 1\nstep = {step}\n'),
    Mutant("unfenced-leader", "a deposed leader keeps publishing without checking its fence",
           '[[fault]]\nkind = "pause"\ntarget = "fusion/leader"\nstep = {step}\n'
           'for_s = 5.0\n',
           options=("--fusion-replicas", "2", "--lease-ttl", "2", "--pace", "0.3")),
    Mutant("biased-sensor", "the UAVs' sensors read 5 dB high", steps=20),
    Mutant("ignores-waypoints", "a UAV loiters whatever it is told, and says nothing"),
)


def mutant_case(m: Mutant, seed: int, out: Path) -> list[str]:
    """``swarm run``'s options for mutant ``m`` at ``seed`` (files written into ``out``)."""
    rng = random.Random(f"{m.name}/{seed}")
    step = rng.randint(3, 5)
    opts = ["--mutant", m.name, "--seed", str(seed), "--steps", str(m.steps), *m.options]
    if m.faults:
        f = out / f"{m.name}-{seed}.toml"
        f.write_text(m.faults.format(step=step, until=step + 2))
        opts += ["--faults", str(f)]
        if "--pace" not in m.options:
            opts += ["--pace", "0.05"]
    if m.scenario:
        sc = out / f"{m.name}-scenario.toml"
        sc.write_text(m.scenario)
        opts += ["--scenario", str(sc)]
    return opts


def hunt(m: Mutant, seeds: int, out: Path, stream) -> dict:
    """Mutant ``m`` under seeds 1..``seeds`` until the checker catches it."""
    from swarm.commands.bounded import run_bounded
    from swarm.kernel.interpreter import swarm_command

    row = {"name": m.name, "doc": m.doc, "caught": False, "by": None, "seed": None,
           "step": None, "runs": 0, "text": None}
    for seed in range(1, seeds + 1):
        run_id = f"mutant-{m.name}-{seed}"
        cmd = [*swarm_command(), "run", "--run-id", run_id, "--out", str(out), "--quiet",
               "--no-report", "--json", "--overwrite", *mutant_case(m, seed, out)]
        p, stopped = run_bounded(cmd, 300.0)
        row["runs"] += 1
        try:
            summary = json.loads(p.stdout) if p.stdout.strip() else {}
        except ValueError:
            summary = {}
        violations = (summary.get("check") or {}).get("violations") or []
        if violations:
            v = violations[0]
            row.update(caught=True, by=v["check"], seed=seed, step=v["step"], text=v["text"],
                       mcap=summary.get("mcap"), pieces=summary.get("pieces"))
            break
        last = (p.stderr.strip().splitlines() or [""])[-1]
        row["text"] = last or f"seed {seed}: every invariant held"
    word = (f"caught by {row['by']} (seed {row['seed']}, step {row['step']})"
            if row["caught"] else f"SURVIVED {row['runs']} seed(s): {row['text']}")
    print(f"{m.name}: {word}", file=stream, flush=True)
    return row


def cmd_mutants(args) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stream = human(args)
    chosen = [m for m in CATALOGUE if not args.only or m.name in args.only.split(",")]
    if not chosen:
        raise SwarmError(f"--only {args.only}: no such mutant "
                         f"({', '.join(m.name for m in CATALOGUE)})")
    t = time.perf_counter()
    rows = [hunt(m, args.seeds, out, stream) for m in chosen]
    score = sum(r["caught"] for r in rows) / len(rows)
    report = {"mutants": rows, "score": score, "seeds": args.seeds,
              "wall_s": round(time.perf_counter() - t, 1)}
    (out / "mutants.json").write_text(json.dumps(report, indent=1))
    if args.json:
        print(json.dumps(report))
    print(f"mutation score {score:.2f}: {sum(r['caught'] for r in rows)} of {len(rows)} "
          f"caught ({out / 'mutants.json'})", file=stream)
    if score < 1.0:
        survivors = ", ".join(r["name"] for r in rows if not r["caught"])
        raise SwarmError(f"mutants survived: {survivors} (a finding: strengthen the checker)")
    return 0


def add_parsers(sub) -> None:
    p = sub.add_parser("mutants", help="planted bugs the checker must catch (a testing aid): "
                                       "each run until caught, the mutation score")
    p.add_argument("--seeds", type=positive_int, default=3, metavar="N",
                   help="seeds tried per mutant before it counts as survived (default 3)")
    p.add_argument("--only", metavar="A,B", help="only these mutants")
    p.add_argument("--out", default="runs/mutants", metavar="DIR")
    p.add_argument("--json", action="store_true", help="the report on stdout too")
    p.set_defaults(func=cmd_mutants)
