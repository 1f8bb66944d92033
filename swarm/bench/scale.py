"""``swarm bench --only scale``: the swarm's size against this machine. For N UAV processes
in lockstep: the first fused step, the mean step time, each UAV process's and the whole
run's memory (PSS, from ``/proc/PID/smaps_rollup``, sampled while it runs), nothing lost;
and one plan of the det-FIM planner at that N in process. N = 10 and 100 (quick), then 300
and 1000 on swarm/scenarios/swarm-1000.toml's layout; the UAVs forked from the zygote past 50
(``--uav-start auto``), and N = 100 also exec'd, for the memory it saves.
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
import time

from swarm.bench.core import (REFERENCE_MACHINE, Target, as_recording, benchmark,
                               fusion_step_from_recording, recorder_lag_from_recording, result,
                               step_time_from_recording, timeit, uav_inbound_from_recording)
from swarm.bench.bare_swarm import bare_swarm
from swarm.bench.planning import planner_requests
from swarm.bench.runtime import rss_pss_mb, run_processes
from swarm.kernel.interpreter import swarm_command


def measured_run(n: int, steps: int, out: str, uav_start: str = "auto",
                 floor: bool = False) -> dict:
    """A lockstep run of ``n`` UAVs: its summary, with the largest total PSS seen while it
    ran (sampled every 0.3 s: the UAVs are up long before the first step) and each UAV's
    PSS at that moment; with ``floor``, a bare subscriber's lag beside it ("bare": see
    ``swarm.bench.bare_lag``; None if it could not listen)."""
    from swarm.bench.bare_lag import BareSubscriber
    from swarm.bench.planning import scale_scenario
    from swarm.kernel.scenario import to_toml

    run_id = f"bench-scale-{n}-{os.urandom(2).hex()}"
    scenario = os.path.join(out, f"{run_id}.scenario.toml")
    with open(scenario, "w") as fh:
        fh.write(to_toml(scale_scenario(n)))
    result_path = os.path.join(out, f"{run_id}.json")  # a file, not a pipe: the summary of
    bare = BareSubscriber(out, run_id) if floor else None
    started, machine = time.monotonic(), machine_cpu()
    said = os.path.join(out, f"{run_id}.err")  # (its one line, if it fails)
    try:
        with open(result_path, "w") as sink, open(said, "w") as err:  # (files, not pipes:
            p = subprocess.Popen([*swarm_command(), "run", "--uavs", str(n),  # hundreds of
                                  "--steps", str(steps), "--out", out, "--run-id", run_id,
                                  "--scenario", scenario, "--uav-start", uav_start, "--json",
                                  "--quiet", "--no-report", *(bare.listen if bare else [])],
                                 stdout=sink, stderr=err)  # UAVs fill a pipe nobody reads yet)
        best, cpu = watch_run(p, run_id)
    finally:
        floor_lag = bare.stop() if bare else None
    lived = time.monotonic() - started  # (the run's own wall_s leaves out its summary)
    busy = busy_share(machine, machine_cpu())
    by_role: dict[str, float] = {}
    for role, seconds in cpu.values():
        by_role[role] = by_role.get(role, 0.0) + seconds
    with open(result_path) as fh:
        summary = json.loads(fh.read() or "{}")
    if not summary:  # (a run that lost data still has one: its row says what was lost)
        raise RuntimeError(f"swarm run --uavs {n} failed (exit {p.returncode}): "
                           f"{last_line(said) or 'it said nothing'}")
    return {**summary, "pss": best, "exit": p.returncode, "cpu_s": by_role,
            "bottleneck": bottleneck(cpu, lived, busy), "bare": floor_lag,
            "said": last_line(said) if p.returncode else ""}


def last_line(path: str) -> str:
    with open(path, errors="replace") as fh:
        lines = [line.strip() for line in fh if line.strip()]
    return lines[-1][:300] if lines else ""


def lost_by(summary: dict, most: int = 10) -> dict:
    """Whose messages a run lost (the senders that lost most, at most ``most``): a row that
    says "lost 48" says whose."""
    losers = sorted(((v["lost"], sender) for sender, v in (summary.get("loss") or {}).items()
                     if v.get("lost")), reverse=True)
    return {sender: n for n, sender in losers[:most]}


def watch_run(p, run_id: str) -> tuple[dict, dict]:
    """(the largest total PSS seen and each UAV's then, {pid: (role, CPU s)}) of the run
    ``p`` while it runs."""
    best: dict = {"total": 0.0, "uav": []}
    cpu: dict[int, tuple[str, float]] = {}  # pid -> (role, CPU seconds so far)
    pss_due = 0.0
    while p.poll() is None:
        t = time.monotonic()
        procs = run_processes(run_id)
        for pid in procs:  # (the largest reading: one that exits meanwhile reads 0)
            cpu[pid] = (procs[pid], max(cpu.get(pid, ("", 0.0))[1], cpu_seconds(pid)))
        if t >= pss_due:
            pss = {pid: rss_pss_mb(pid)[1] for pid in procs}
            total = sum(pss.values())
            if total > best["total"]:
                best = {"total": total, "processes": len(procs),
                        "uav": [v for pid, v in pss.items() if procs[pid] == "uav"]}
            # memory, not timing, is measured here; reading a thousand processes' smaps is
            # work of its own: sampled no more than a third of the time
            pss_due = time.monotonic() + 2.0 * (time.monotonic() - t)
        # (CPU: a process's last reading before it exits is what counts; the scan of /proc
        # is work beside the measured run too, held to a third of the time like the PSS)
        time.sleep(max(0.3, 2.0 * (time.monotonic() - t)))
    return best, cpu


def machine_cpu() -> tuple[int, int] | None:
    """(busy, all) clock ticks of every core so far (/proc/stat), None if unreadable."""
    try:
        with open("/proc/stat") as fh:
            ticks = [int(v) for v in fh.readline().split()[1:9]]
    except (OSError, ValueError):
        return None
    idle = ticks[3] + ticks[4]  # idle, iowait
    return sum(ticks) - idle, sum(ticks)


def busy_share(before, after) -> float | None:
    """How busy the machine's cores were between two ``machine_cpu`` readings."""
    if before is None or after is None or after[1] <= before[1]:
        return None
    return (after[0] - before[0]) / (after[1] - before[1])


def bottleneck(cpu: dict, wall_s: float | None, busy: float | None = None) -> str:
    """Where a run's time went, in a line: how busy the machine's cores were over the run
    (``busy``, from /proc/stat: the kernel's loopback work and processes that came and went
    count, which the processes' own readings in ``cpu`` missed: a 1000-UAV start with no
    idle core read as 44 % busy), and its busiest single process (a lockstep step waits on
    the slowest of the few that every step passes through; the many UAVs share what is
    left)."""
    if not cpu or not wall_s:
        return "unknown: no CPU readings"
    cores = os.cpu_count() or 1
    total = sum(sec for _role, sec in cpu.values())
    role, sec = max(cpu.values(), key=lambda rs: rs[1])
    uavs = sum(sec for r, sec in cpu.values() if r == "uav")
    if busy is None:  # (the processes' own readings miss the kernel's network work)
        busy = total / (wall_s * cores)
    # (no verdict: the wall time holds the start, the steps and the check after the run,
    # which is one process on one core)
    return (f"cores {busy:.0%} busy over the run; "
            f"busiest process: the {role}, {sec / wall_s:.0%} of a core; the UAVs together "
            f"{uavs / total:.0%} of the CPU")


def cpu_seconds(pid: int) -> float:
    """User + system CPU time a process has used so far (/proc/PID/stat), 0 once gone."""
    try:
        fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@benchmark("scale")
def bench_scale(quick: bool):
    rows = []
    with tempfile.TemporaryDirectory() as out:
        for n, how in ((10, "auto"), (100, "exec"), (100, "auto")) + (
                () if quick else ((300, "auto"), (1000, "auto"))):
            rows += scale_rows(n, how, out)
        if not quick:  # as far as this machine's memory reaches, the rest said
            fits, too_big = largest_that_fits(LARGER)
            rows += [result(f"scale_first_step_N{n}", None, "s", target=(
                f"unknown: not run, {n} forked UAVs need about {need / 1e9:.1f} GB, more "
                f"than swarm run allows of the {have / 1e9:.1f} GB available"))
                for n, need, have in too_big]
            if fits:  # (past the targets: a run that fails is a row that says so)
                try:
                    rows += scale_rows(fits, "auto", out)
                except RuntimeError as exc:
                    rows.append(result(f"scale_first_step_N{fits}", None, "s", met=False,
                                       target=f"not met: {exc}"))
            rows += [montecarlo_row(100, 8, 20, out), montecarlo_row(1000, 2, 10, out)]
    return rows


LARGER = (3000, 2000)  # past 1000 UAVs, the largest of these the memory check lets run


def largest_that_fits(sizes) -> tuple[int | None, list]:
    """(the largest of ``sizes`` whose forked run this machine's memory holds, by swarm run's
    own check, [(size, bytes needed, bytes available)] of those larger)."""
    from swarm.bench.planning import scale_scenario
    from swarm.kernel.resources import MEMORY_SHARE, available_memory, memory_needed

    have = available_memory()
    too_big = []
    for n in sorted(sizes, reverse=True):
        need = memory_needed(scale_scenario(n), uav_processes="fork")
        if need <= MEMORY_SHARE * have:
            return n, too_big
        too_big.append((n, need, have))
    return None, too_big


def floor_row(tag: str, rec, lag, bare):
    """The recorder's p95 lag against a bare subscriber's in the same run: the recorder's own
    part of it (the rest is the machine's: the router, the kernel, the senders' scheduling),
    if the bare subscriber heard every sample and estimate the recording holds."""
    recorded = len(rec.by_topic("/rss")) + len(rec.by_topic("/fusion/estimate"))
    name = f"scale_recorder_lag_vs_bare_{tag}"
    if not bare or not bare.get("p95_ms") or bare["messages"] < recorded:
        heard = bare["messages"] if bare else 0
        return result(name, None, "x", target=f"unknown: the bare subscriber heard {heard} "
                      f"of the {recorded} samples and estimates recorded")
    return result(name, lag[1] * 1e3 / bare["p95_ms"], "x a bare subscriber's p95",
                  target=Target("<=", 1.25, " (the recorder's own part of its lag)",
                                on="value"),
                  bare_p95_ms=bare["p95_ms"], bare_median_ms=bare["median_ms"],
                  recorder_p95_ms=lag[1] * 1e3)


FLOOR_STEPS = 10


def swarm_floor_rows(tag: str, n: int, bare: dict | None, step_s, first_step_s) -> list:
    """The run's step and start against ``n`` bare processes' on this machine, measured just
    before it (``swarm.bench.bare_swarm``: one message in and one out a step, nothing else):
    the floor any lockstep swarm of ``n`` Python processes on Zenoh stands on here, and what
    the run adds to it (the estimator, the plan, the recorder, the UAVs' own work)."""
    names = (f"scale_floor_step_{tag}", f"scale_step_vs_floor_{tag}",
             f"scale_first_step_vs_floor_{tag}")
    if bare is None:
        why = f"unknown: {n} bare processes could not be measured here"
        return [result(name, None, "x", target=why) for name in names]
    return [result(names[0], bare["step_s"], "s/step", target=(
                f"({n} bare processes, one message in and one out a step: this machine's "
                f"floor; they came up in {bare['up_s']:.1f} s)"), up_s=bare["up_s"]),
            result(names[1], step_s / bare["step_s"], "x the floor's step",
                   target=Target("<=", 1.5, " (what the swarm adds to the floor)", on="value"),
                   step_s=step_s, floor_step_s=bare["step_s"]),
            result(names[2], first_step_s / bare["up_s"], "x the floor's start",
                   target=Target("<=", 1.5, " (the first fused step against the bare "
                                 "processes all answering)", on="value"),
                   first_step_s=first_step_s, floor_up_s=bare["up_s"])]


def page_row(n: int, mcap: str, frames):
    """The viewer's page drawing each step of the N-UAV run (headless Chromium)."""
    from swarm.bench.page import page_render_times

    got = page_render_times(mcap, frames)
    if got is None:
        return result(f"scale_page_update_N{n}", None, "ms", target="unknown: no chromium here")
    return result(f"scale_page_update_N{n}", got["p95_ms"], "ms (p95)",
                  target=Target("<=", 50, " ms (N=1000)", on="value", holds_on=REFERENCE_MACHINE) if n == 1000 else "",
                  median_ms=got["median_ms"], max_ms=got["max_ms"], updates=got["count"])


def montecarlo_row(n: int, runs: int, steps: int, out: str):
    """``swarm sim --runs R`` at N UAVs on both cores: its wall time, and the per-step
    statistics it gives as at small N."""
    from swarm.bench.planning import scale_scenario
    from swarm.kernel.scenario import to_toml

    scenario = os.path.join(out, f"mc-{n}.toml")
    with open(scenario, "w") as fh:
        fh.write(to_toml(scale_scenario(n)))
    t = time.perf_counter()
    p = subprocess.run([*swarm_command(), "sim", "--uavs", str(n), "--runs",
                        str(runs), "--steps", str(steps), "--scenario", scenario, "--json",
                        "--quiet"], capture_output=True, text=True)
    took = time.perf_counter() - t
    if p.returncode != 0:
        raise RuntimeError(f"swarm sim --uavs {n} --runs {runs} failed: {p.stderr[-300:]}")
    res = json.loads(p.stdout)
    final = res["per_step"][-1]
    return result(f"scale_montecarlo_N{n}", took, "s", target=f"({runs} runs x {steps} steps, "
                  f"{os.cpu_count()} workers)", runs=res["runs"], steps=len(res["per_step"]),
                  s_per_run_step=took / (runs * steps),
                  final_median_error_m=final["median_error_m"])


PLAN_TIME_TARGETS = {100: Target("<=", 10, " ms (N=100)", on="value", holds_on=REFERENCE_MACHINE),
                     1000: Target("<=", 150, " ms (N=1000)", on="value",
                                  holds_on=REFERENCE_MACHINE)}


def mark_unwhole(rows: list, s: dict) -> None:
    """No figure of a run that lost data, did not complete or failed is met, and its first
    row says so (its ``lost_by`` says whose)."""
    if s["lost"] == 0 and s["complete"] and s["exit"] == 0:
        return
    for i, row in enumerate(rows):
        row["met"] = False if row["met"] is not None or i == 0 else None
        row["target"] = (f"not met: the run lost {s['lost']} messages (complete "
                         f"{s['complete']}, exit {s['exit']}: {s.get('said') or '-'}); "
                         + row["target"])


def scale_rows(n: int, how: str, out: str) -> list:
    from fusion.planners.fim_planner import plan_fim

    start = "fork" if how == "fork" or (how == "auto" and n > 50) else "exec"
    floor = start == "fork" and n >= 300  # (a bare subscriber beside the recorder)
    bare = bare_swarm(n, FLOOR_STEPS, out) if floor else None  # (alone, before the run)
    s = measured_run(n, 8 if n < 1000 else 20, out, how, floor=floor)
    tag = f"N{n}" + ("_exec" if start == "exec" and n > 50 else "")
    uav = s["pss"]["uav"]
    per_uav = sum(uav) / len(uav) if uav else None
    big = 300 <= n <= 1000  # (the targets are at N = 1000; past it: how far it goes)
    rec = as_recording(s["mcap"])  # (read once: four figures come from it)
    lag = recorder_lag_from_recording(rec)
    step_s = step_time_from_recording(rec)
    inbound = uav_inbound_from_recording(rec)
    rows = [result(f"scale_first_step_{tag}", s["first_step_s"], "s",
                   target=Target("<=", 10, " s (N=1000)", on="value",
                                 holds_on=REFERENCE_MACHINE) if big else "",
                   lost=s["lost"], lost_by=lost_by(s), complete=s["complete"], exit=s["exit"],
                   uav_start=start),
            result(f"scale_step_time_{tag}", step_s, "s/step",
                   target=Target("<=", 0.3, " s (N=1000)", on="value",
                                 holds_on=REFERENCE_MACHINE) if big else ""),
            result(f"scale_fusion_step_{tag}", fusion_step_from_recording(rec) * 1e3,
                   "ms (last sample sent to estimate sent, median)",
                   target=Target("<=", 300, " ms (N=1000)", on="value", holds_on=REFERENCE_MACHINE) if big else ""),
            result(f"scale_recorder_lag_{tag}", lag[1] * 1e3, "ms (p95, sent to recorded)",
                   target=Target("<=", 100, " ms (N=1000)", on="value",
                                 holds_on=REFERENCE_MACHINE) if big else
                   "(the recorder's receive times trail the senders' by this)",
                   median_ms=lag[0] * 1e3),
            result(f"scale_uav_inbound_{tag}", inbound[0] / inbound[1], "x the estimate",
                   target=Target("<=", 0.1, " (what a UAV hears a step, O(1) in N)",
                                 on="value") if big else "",
                   bytes_per_uav_step=inbound[0], estimate_bytes=inbound[1]),
            result(f"scale_pss_per_uav_{tag}", per_uav, "MB",
                   target=Target("<=", 12, " MB (N=1000)", on="value") if start == "fork"
                   else "(exec: each UAV a fresh interpreter)",
                   total_pss_mb=s["pss"]["total"], processes=s["pss"].get("processes")),
            result(f"scale_cpu_s_{tag}", sum(s["cpu_s"].values()), "CPU s",
                   target="(where the machine's time went, by role)",
                   bottleneck=s["bottleneck"],
                   **{f"{role}_s": round(v, 2) for role, v in sorted(s["cpu_s"].items())})]
    mark_unwhole(rows, s)
    if floor:
        rows += [floor_row(tag, rec, lag, s["bare"]),
                 *swarm_floor_rows(tag, n, bare, step_s, s["first_step_s"])]
    if n in (100, 1000) and start == "fork":
        rows.append(page_row(n, s["mcap"], s["steps"] + 1))
    if start == "fork" or n <= 50:
        req = planner_requests(n, 1)[0]
        took = timeit(lambda: plan_fim(req), 1 if n > 100 else 3)
        rows.append(result(f"scale_plan_time_N{n}", took * 1e3, "ms/plan",
                           target=PLAN_TIME_TARGETS.get(n, "")))
    return rows
