"""Monte Carlo: R missions on every core (``swarm sim --runs R``), and the sim JSON summary.

Run r uses seed ``seed + r``, so any run can be reproduced alone. Results come back in seed
order whatever the scheduling, so statistics are deterministic.
"""

from __future__ import annotations

import numpy as np

from fusion.metrics import MissionResult, per_step_stats, steps_to_converge
from swarm.sim.batch import batch_supported, run_missions
from swarm.sim.mission import run_mission


def _run_one(args) -> MissionResult:
    scenario, estimator, planner, seed, keep = args
    return run_mission(scenario, estimator, planner, seed, keep_positions=keep)


_PROGRESS_QUEUE = None  # set in pool workers: batched missions report every step there


def _set_progress_queue(queue) -> None:
    global _PROGRESS_QUEUE
    _PROGRESS_QUEUE = queue


def _run_batch(args, on_steps=None) -> list[MissionResult]:
    """A batch of missions; ``on_steps(n)`` (or the pool's queue) hears of every step."""
    scenario, seeds, keep = args
    queue = _PROGRESS_QUEUE
    tell = on_steps or (queue.put if queue is not None else None)
    on_step = None if tell is None else (lambda k: tell(len(seeds)))
    return run_missions(scenario, seeds, keep_positions=keep, on_step=on_step)


BATCH_CHUNK = 256  # most runs per batched task: amortises Python, bounds memory


def monte_carlo(scenario, estimator: str, planner: str, runs: int, workers: int | None = None,
                progress=None, keep_positions: bool = False,
                batched: bool | None = None) -> list[MissionResult]:
    """``runs`` missions with seeds seed, seed+1, ...; on every core (spawned workers).

    The paper's case (grid + fim, N <= 3) runs as batches of missions advanced together
    (``swarm.sim.batch``, bit for bit the same results); ``batched=False`` forces one
    mission at a time. Results come back in seed order whatever the scheduling, so
    statistics are deterministic. ``progress(done)`` is called with the runs done so far
    (fractional while batches are under way).
    """
    import os

    base = scenario.run.seed
    if batched is None:
        batched = batch_supported(scenario, estimator, planner)
    workers = workers or min(os.cpu_count() or 1, runs)
    seeds = [base + r for r in range(runs)]
    if batched:
        chunk = max(1, min(BATCH_CHUNK, -(-runs // workers)))
        jobs = [(scenario, seeds[i:i + chunk], keep_positions) for i in range(0, runs, chunk)]
    else:
        jobs = [(scenario, estimator, planner, s, keep_positions) for s in seeds]
    tally = Tally(runs, scenario.run.steps, base, progress)
    if workers <= 1 or len(jobs) == 1:
        for job in jobs:
            tally.collect(_run_batch(job, tally.stepped) if batched else _run_one(job))
            tally.report()
    else:
        run_in_pool(jobs, _run_batch if batched else _run_one, workers, tally)
    return tally.results


class Tally:
    """The results in seed order as they come, and the progress: runs done, or (while
    batches are under way) the steps advanced, a step of a batch of c runs counting c."""

    def __init__(self, runs: int, steps: int, base_seed: int, progress=None):
        self.runs, self.steps, self.base, self.progress = runs, steps, base_seed, progress
        self.results: list = [None] * runs
        self.finished = 0
        self.run_steps = 0

    def collect(self, out) -> None:
        for res in out if isinstance(out, list) else [out]:
            self.results[res.seed - self.base] = res
            self.finished += 1

    def stepped(self, n: int) -> None:
        self.run_steps += n
        self.report()

    def report(self) -> None:
        if self.progress:
            self.progress(max(self.finished,
                              min(self.run_steps / max(self.steps, 1), self.runs)))


def run_in_pool(jobs, work, workers: int, tally: Tally) -> None:
    """``work(job)`` for every job on spawned worker processes, progress as they go."""
    import multiprocessing as mp
    import queue as queue_mod

    ctx = mp.get_context("spawn")
    steps_queue = ctx.Queue()
    with ctx.Pool(min(workers, len(jobs)), initializer=_set_progress_queue,
                  initargs=(steps_queue,)) as pool:
        pending = [pool.apply_async(work, (job,)) for job in jobs]
        while pending:
            try:
                tally.run_steps += steps_queue.get(timeout=0.2)
                while True:
                    tally.run_steps += steps_queue.get_nowait()
            except queue_mod.Empty:
                pass
            still = []
            for job in pending:
                if job.ready():
                    tally.collect(job.get())  # a worker's exception surfaces here
                else:
                    still.append(job)
            pending = still
            tally.report()


def summary(scenario, estimator: str, planner: str, results: list[MissionResult],
            wall_s: float) -> dict:
    """The JSON summary (``swarm sim --json``) of a set of runs."""
    per_step = per_step_stats(results)
    final_err = np.array([r.errors[-1] for r in results])
    conv = np.array([steps_to_converge(r.errors) for r in results])
    return {
        "uavs": scenario.uavs.count, "runs": len(results), "steps": scenario.run.steps,
        "seed": scenario.run.seed, "estimator": estimator, "planner": planner,
        "per_step": per_step,
        "final": {"median_error_m": float(np.median(final_err)),
                  "p95_error_m": float(np.percentile(final_err, 95)),
                  "frac_within_100m": float(np.mean(final_err <= 100.0)),
                  "median_steps_to_100m": (float(np.median(conv)) if np.isfinite(np.median(conv))
                                           else None),
                  "clipped_commands": int(sum(r.clipped for r in results))},
        "wall_s": wall_s,
        **({"nuisance": nuisance_stats(scenario, results)} if results and results[0].nuisance
           and results[0].nuisance[-1] else {}),
    }


def nuisance_stats(scenario, results) -> dict:
    """At the last step, per channel parameter the estimator estimated: the true value (the
    sensors'), the median |posterior mean - true| and the mean posterior sd over the runs."""
    true = scenario.sensor_channel
    out = {}
    for name in results[0].nuisance[-1]:
        means = np.array([r.nuisance[-1][name][0] for r in results])
        sds = np.array([r.nuisance[-1][name][1] for r in results])
        v = getattr(true, name)
        out[name] = {"true": float(v), "median_abs_error": float(np.median(np.abs(means - v))),
                     "mean_sd": float(np.mean(sds)),
                     "z_rms": float(np.sqrt(np.mean(((means - v) / np.maximum(sds, 1e-12)) ** 2)))}
    return out
