"""``swarm bench`` rows of the distributed runtime: fusion replicas (failover time, the cost
of standbys) and, as root, a lab of three hosts over ssh against one machine. Every figure is
a ratio or a time measured in the same bench run, from the recordings' own timestamps."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from swarm.bench.core import REFERENCE_MACHINE, Target, benchmark, result, run_json, \
    step_time_from_recording


def leader_fault_and_estimates(mcap: str):
    """The log time of the first fault on fusion/leader (None: none) and every estimate,
    as (log time, decoded), of a recording."""
    from logs.reader import read_recording

    rec = read_recording(mcap)
    fault = next((m.log_time for m in rec.by_topic("/event")
                  if b'"fusion/leader"' in m.data and b'"kind":"fault"' in m.data), None)
    ests = [(m.log_time, json.loads(m.data)) for m in rec.by_topic("/fusion/estimate")]
    return fault, ests


def failover_s(mcap: str) -> float | None:
    """From the fault on fusion/leader to the first estimate of a newer term."""
    fault, ests = leader_fault_and_estimates(mcap)
    if fault is None:
        return None
    before = max((e["term"] for t, e in ests if t <= fault), default=0)
    after = [t for t, e in ests if t > fault and e["term"] > before]
    return (after[0] - fault) / 1e9 if after else None


def next_step_gap_s(mcap: str) -> float | None:
    """From the lost leader's last estimate to its successor's first estimate of a later
    step: how long the swarm went without a new step (the issue's measure of a failover)."""
    fault, ests = leader_fault_and_estimates(mcap)
    if fault is None:
        return None
    old = [(t, e) for t, e in ests if t <= fault]
    if not old:
        return None
    t_last, last = max(old, key=lambda te: te[0])
    later = [t for t, e in ests if t > fault and e["term"] > last["term"]
             and e["step"] > last["step"]]
    return (later[0] - t_last) / 1e9 if later else None


def standby_cost(out: str, steps: int, reps: int) -> dict:
    """The step time of 3 replicas against 1 fusion, ``reps`` pairs run one after the
    other (a busy machine's slow spells land on both sides); the row's ratio the median
    of the pairs' ratios."""
    import statistics

    ones, threes, ratios, lost = [], [], [], 0
    for i in range(reps):
        one = run_json("--steps", str(steps), "--out", out, "--run-id", f"bench-rep1-{i}")
        three = run_json("--steps", str(steps), "--out", out, "--run-id", f"bench-rep3-{i}",
                         "--fusion-replicas", "3")
        ones.append(step_time_from_recording(one["mcap"]))
        threes.append(step_time_from_recording(three["mcap"]))
        ratios.append(threes[-1] / ones[-1])
        lost += three["lost"]
    return result("lockstep_step_time_2_standbys", statistics.median(threes) * 1e3, "ms/step",
                  baseline=statistics.median(ones) * 1e3, ratio=statistics.median(ratios),
                  target=Target("<=", 1.1, "x one fusion"), lost=lost, steps=steps,
                  repetitions=reps, ratios=ratios)


@benchmark("replicas")
def bench_replicas(quick: bool):
    rows = []
    with tempfile.TemporaryDirectory() as out:
        rows.append(standby_cost(out, *((8, 1) if quick else (150, 3))))
        faults = Path(out) / "kill-leader.toml"
        faults.write_text('[[fault]]\nstep = 5\nkind = "kill"\ntarget = "fusion/leader"\n')
        for ttl in (("2",) if quick else ("2", "3")):
            s = run_json("--steps", "12", "--out", out, "--run-id", f"bench-fo{ttl}",
                          "--fusion-replicas", "2", "--lease-ttl", ttl, "--faults",
                          str(faults))
            took = failover_s(s["mcap"])
            rows.append(result(f"failover_leader_sigkill_ttl{ttl}", took, "s",
                               baseline=float(ttl), ratio=(took / float(ttl)) if took else None,
                               target=Target("<=", float(ttl) + 10.0,
                                             " s (lease TTL + one step deadline)", on="value"),
                               lost=s["lost"]))
            gap = next_step_gap_s(s["mcap"])  # (a standby deposes a leader gone from the bus)
            rows.append(result(f"failover_next_step_gap_ttl{ttl}", gap, "s",
                               baseline=float(ttl), ratio=(gap / float(ttl)) if gap else None,
                               target=Target("<=", 1.0, " s, the lease unchanged", on="value",
                                             holds_on=REFERENCE_MACHINE),
                               lost=s["lost"]))
    return rows


@benchmark("hosts")
def bench_hosts(quick: bool):
    """Three hosts (network namespaces, an sshd each, reached over ssh) against this machine:
    start-up and lockstep step time; needs root (a lab)."""
    if os.geteuid() != 0:
        return [result("hosts_lab", None, "", target="needs root (a lab of namespaces)")]
    from swarm.runtime.hostlab import HostLab

    steps = 15 if quick else 40
    rows = []
    with tempfile.TemporaryDirectory() as out:
        lab = HostLab(Path(out) / "lab", 3)
        try:
            cluster = lab.up()
            local = run_json("--steps", str(steps), "--out", out, "--run-id", "bench-local")
            hosts = run_json("--hosts", str(cluster), "--steps", str(steps), "--out", out,
                              "--run-id", "bench-hosts")
            rows.append(result("hosts_3_first_step", hosts["first_step_s"], "s",
                               baseline=local["first_step_s"],
                               ratio=hosts["first_step_s"] / local["first_step_s"],
                               target="(3 hosts over ssh vs one machine)"))
            th = step_time_from_recording(hosts["mcap"])
            tl = step_time_from_recording(local["mcap"])
            rows.append(result("hosts_3_lockstep_step_time", th * 1e3, "ms/step",
                               baseline=tl * 1e3, ratio=th / tl,
                               target="(3 hosts over ssh vs one machine)", lost=hosts["lost"]))
        finally:
            lab.down()
    return rows
