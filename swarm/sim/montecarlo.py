"""Monte Carlo: R missions on every core (``swarm sim --runs R``), and the sim JSON summary.

Run r uses seed ``seed + r``, so any run can be reproduced alone. Results come back in seed
order whatever the scheduling, so statistics are deterministic.

The batched path runs its batches on threads of this process: its time is in compiled
kernels that release the GIL, and a thread starts at once where a spawned interpreter takes
~0.4 s to import numpy and the fusion (a third of a 100-run Monte Carlo). One mission at a
time is Python and numpy throughout, so those run on spawned processes.
"""

from __future__ import annotations

import numpy as np

from fusion.metrics import MissionResult, per_step_stats, steps_to_converge
from swarm.sim.batch import batch_supported, run_missions
from swarm.sim.mission import run_mission


def _run_one(args) -> MissionResult:
    scenario, estimator, planner, seed, keep = args
    return run_mission(scenario, estimator, planner, seed, keep_positions=keep)


def _run_batch(args, on_steps) -> list[MissionResult]:
    """A batch of missions; ``on_steps(n)`` hears of every step (n: the batch's runs)."""
    scenario, seeds, keep = args
    return run_missions(scenario, seeds, keep_positions=keep,
                        on_step=lambda k: on_steps(len(seeds)))


BATCH_CHUNK = 256  # most runs per batched task: amortises Python, bounds memory


def monte_carlo(scenario, estimator: str, planner: str, runs: int, workers: int | None = None,
                progress=None, keep_positions: bool = False,
                batched: bool | None = None) -> list[MissionResult]:
    """``runs`` missions with seeds seed, seed+1, ...; on every core.

    The paper's case (grid + fim, N <= 3) runs as batches of missions advanced together
    (``swarm.sim.batch``, bit for bit the same results), one thread per core;
    ``batched=False`` forces one mission at a time. Results come back in seed order whatever
    the scheduling, so statistics are deterministic. ``progress(done)`` is called (from this
    thread) with the runs done so far (fractional while batches are under way).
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
    elif batched:
        run_on_threads(jobs, workers, tally)
    else:
        run_in_pool(jobs, _run_one, workers, tally)
    return tally.results


class Tally:
    """The results in seed order as they come, and the progress: runs done, or (while
    batches are under way) the steps advanced, a step of a batch of c runs counting c."""

    def __init__(self, runs: int, steps: int, base_seed: int, progress=None):
        import threading

        self.runs, self.steps, self.base, self.progress = runs, steps, base_seed, progress
        self.results: list = [None] * runs
        self.finished = 0
        self.run_steps = 0
        self._lock = threading.Lock()  # batches on threads count their steps here

    def collect(self, out) -> None:
        for res in out if isinstance(out, list) else [out]:
            self.results[res.seed - self.base] = res
            self.finished += 1

    def stepped(self, n: int) -> None:
        self.run_steps += n
        self.report()

    def count_steps(self, n: int) -> None:
        """``stepped`` from another thread: counted, reported by the thread that waits."""
        with self._lock:
            self.run_steps += n

    def report(self) -> None:
        if self.progress:
            self.progress(max(self.finished,
                              min(self.run_steps / max(self.steps, 1), self.runs)))


class Stopped(Exception):
    """The thread that waits for the batches gave up on them (an error, Ctrl-C)."""


def run_on_threads(jobs, workers: int, tally: Tally) -> None:
    """Batches on ``workers`` threads of this process, progress reported from this one.
    When it stops waiting (an error, Ctrl-C), the batches under way end at their next step
    and those not started never start."""
    import threading
    from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait

    stop = threading.Event()

    def stepped(n: int) -> None:
        if stop.is_set():
            raise Stopped
        tally.count_steps(n)

    with ThreadPoolExecutor(min(workers, len(jobs)), thread_name_prefix="montecarlo") as pool:
        pending = {pool.submit(_run_batch, job, stepped) for job in jobs}
        try:
            while pending:
                done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                for job in done:
                    tally.collect(job.result())  # a batch's exception surfaces here
                tally.report()
        finally:
            stop.set()
            for job in pending:
                job.cancel()


def run_in_pool(jobs, work, workers: int, tally: Tally) -> None:
    """``work(job)`` for every job on spawned worker processes, progress as they go."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    with ctx.Pool(min(workers, len(jobs))) as pool:
        pending = [pool.apply_async(work, (job,)) for job in jobs]
        while pending:
            pending[0].wait(0.2)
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
