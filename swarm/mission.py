"""The mission in one process (``swarm sim``): UAV kinematics + sensor + fusion engine.

Step k = 1..K: every UAV measures at its current pose (noise a pure function of seed, id,
k), the engine fuses the samples, then plans the waypoints the UAVs fly to for step k+1.
Run r of a Monte Carlo uses seed ``seed + r``, so any run can be reproduced alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from agents.kinematics import follow
from fusion.engine import FusionEngine, Sample
from fusion.estimators import nees
from fusion.fim import accumulate, trace_of_inverse
from swarm.channel import draw_source, measure


@dataclass
class MissionResult:
    """Per-step arrays of one run (index i is step i + 1)."""

    seed: int
    truth: np.ndarray
    estimates: np.ndarray  # (K, 2)
    covariances: np.ndarray  # (K, 2, 2)
    errors: np.ndarray  # (K,) |estimate - truth|
    sqrt_trace_p: np.ndarray  # (K,)
    nees: np.ndarray  # (K,)
    pcrlb_trace: np.ndarray  # (K,) trace of the inverse of the information at the truth
    uav_positions: list[dict[int, tuple[float, float]]] = field(default_factory=list)
    clipped: int = 0

    def trace(self) -> list[dict]:
        """The ``--trace`` records of DESIGN.md: floats exactly as computed."""
        return [{"step": i + 1,
                 "estimate": [float(v) for v in self.estimates[i]],
                 "P": [[float(v) for v in row] for row in self.covariances[i]],
                 "uavs": {str(j): [float(p[0]), float(p[1])] for j, p in pos.items()}}
                for i, pos in enumerate(self.uav_positions)]


def pcrlb_prior(area) -> np.ndarray:
    """Prior information of a source uniform in the disc, Gaussian-approximated: (R^2/4 I)^-1."""
    return np.eye(2) * (4.0 / area.radius_m ** 2)


def run_mission(scenario, estimator: str, planner: str, seed: int | None = None,
                keep_positions: bool = True, on_step=None) -> MissionResult:
    seed = scenario.run.seed if seed is None else seed
    ch = scenario.channel
    truth = draw_source(seed, scenario.area)
    engine = FusionEngine(scenario, estimator, planner, seed)
    poses = {j: (p, scenario.start_heading(p)) for j, p in scenario.start_positions().items()}
    steps = scenario.run.steps
    est = np.zeros((steps, 2))
    cov = np.zeros((steps, 2, 2))
    j_true = pcrlb_prior(scenario.area)
    pcrlb = np.zeros(steps)
    positions_log = []
    clipped = 0
    limits = engine.limits
    for i in range(steps):
        k = i + 1
        samples = [Sample(j, pos, head, measure(seed, j, k, truth, pos, ch))
                   for j, (pos, head) in poses.items()]
        engine.update(k, samples)
        est[i] = engine.estimate
        cov[i] = engine.covariance
        upos = np.array([s.position for s in samples])
        j_true = accumulate(j_true, truth, upos, ch.path_loss_exponent, ch.d0_m, ch.sigma_db)
        pcrlb[i] = trace_of_inverse(j_true)
        if keep_positions:
            positions_log.append({j: pos for j, (pos, _) in poses.items()})
        commands = engine.plan(k, samples)
        for j, cmd in commands.items():
            pos, head = poses[j]
            new_pos, new_head, problem = follow(pos, head, cmd.waypoint, cmd.heading,
                                                limits.step_m, limits.max_turn_rad)
            clipped += problem is not None
            poses[j] = (new_pos, new_head)
        if on_step is not None:
            on_step(k)
    return mission_result(seed, truth, est, cov, pcrlb, positions_log, clipped)


def mission_result(seed, truth, estimates, covariances, pcrlb_trace, uav_positions=(),
                   clipped: int = 0) -> MissionResult:
    """A MissionResult from per-step estimates (K, 2) and covariances (K, 2, 2): the true
    error, the filter's claim sqrt(trace P) and the NEES derived from them."""
    truth = np.asarray(truth, float)
    est = np.asarray(estimates, float)
    cov = np.asarray(covariances, float)
    return MissionResult(
        seed=seed, truth=truth, estimates=est, covariances=cov,
        errors=np.linalg.norm(est - truth[None, :], axis=1),
        sqrt_trace_p=np.sqrt(np.maximum(np.trace(cov, axis1=1, axis2=2), 0.0)),
        nees=np.asarray(nees(est, cov, truth[None, :])),
        pcrlb_trace=np.asarray(pcrlb_trace, float), uav_positions=list(uav_positions),
        clipped=clipped)


def per_step_stats(results: list[MissionResult]) -> list[dict]:
    """The per-step statistics of DESIGN.md's JSON summary over a set of runs."""
    err = np.stack([r.errors for r in results])
    stp = np.stack([r.sqrt_trace_p for r in results])
    ne = np.stack([r.nees for r in results])
    pc = np.stack([r.pcrlb_trace for r in results])
    out = []
    for i in range(err.shape[1]):
        e = err[:, i]
        out.append({
            "step": i + 1,
            "median_error_m": float(np.median(e)),
            "p95_error_m": float(np.percentile(e, 95)),
            "rmse_true_m": float(math.sqrt(np.mean(e * e))),
            "sqrt_trace_p_m": float(np.mean(stp[:, i])),
            "pcrlb_m": float(math.sqrt(np.mean(pc[:, i]))),
            "nees": float(np.mean(ne[:, i])),
            "frac_within_100m": float(np.mean(e <= 100.0)),
        })
    return out


def steps_to_converge(errors: np.ndarray, threshold_m: float = 100.0) -> float:
    """First step from which the error stays under the threshold to the end (inf if never)."""
    above = np.flatnonzero(errors > threshold_m)
    if len(above) == 0:
        return 1.0
    if above[-1] == len(errors) - 1:
        return math.inf
    return float(above[-1] + 2)


def _run_one(args) -> MissionResult:
    scenario, estimator, planner, seed, keep = args
    return run_mission(scenario, estimator, planner, seed, keep_positions=keep)


_PROGRESS_QUEUE = None  # set in pool workers: batched missions report every step there


def _set_progress_queue(queue) -> None:
    global _PROGRESS_QUEUE
    _PROGRESS_QUEUE = queue


def _run_batch(args, on_steps=None) -> list[MissionResult]:
    """A batch of missions; ``on_steps(n)`` (or the pool's queue) hears of every step."""
    from swarm.batch_mission import run_missions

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
    (``swarm.batch_mission``, bit for bit the same results); ``batched=False`` forces one
    mission at a time. Results come back in seed order whatever the scheduling, so
    statistics are deterministic. ``progress(done)`` is called with the runs done so far
    (fractional while batches are under way).
    """
    import multiprocessing as mp
    import os
    import queue as queue_mod

    from swarm.batch_mission import batch_supported

    base = scenario.run.seed
    if batched is None:
        batched = batch_supported(scenario, estimator, planner)
    workers = workers or min(os.cpu_count() or 1, runs)
    seeds = [base + r for r in range(runs)]
    if batched:
        chunk = max(1, min(BATCH_CHUNK, -(-runs // workers)))
        jobs = [(scenario, seeds[i:i + chunk], keep_positions) for i in range(0, runs, chunk)]
        work = _run_batch
    else:
        jobs = [(scenario, estimator, planner, s, keep_positions) for s in seeds]
        work = _run_one
    results: list[MissionResult | None] = [None] * runs
    finished = 0
    run_steps = 0  # steps advanced by batched runs so far: a step of a batch of c runs adds c

    def collect(out):
        nonlocal finished
        for res in out if isinstance(out, list) else [out]:
            results[res.seed - base] = res
            finished += 1

    def report():
        if progress:
            progress(max(finished, min(run_steps / max(scenario.run.steps, 1), runs)))

    def stepped(n):
        nonlocal run_steps
        run_steps += n
        report()

    if workers <= 1 or len(jobs) == 1:
        for job in jobs:
            collect(_run_batch(job, stepped) if batched else work(job))
            report()
        return results  # type: ignore[return-value]
    ctx = mp.get_context("spawn")
    steps_queue = ctx.Queue()
    with ctx.Pool(min(workers, len(jobs)), initializer=_set_progress_queue,
                  initargs=(steps_queue,)) as pool:
        pending = [pool.apply_async(work, (job,)) for job in jobs]
        while pending:
            try:
                run_steps += steps_queue.get(timeout=0.2)
                while True:
                    run_steps += steps_queue.get_nowait()
            except queue_mod.Empty:
                pass
            still = []
            for job in pending:
                if job.ready():
                    collect(job.get())  # a worker's exception surfaces here
                else:
                    still.append(job)
            pending = still
            report()
    return results  # type: ignore[return-value]


def summary(scenario, estimator: str, planner: str, results: list[MissionResult],
            wall_s: float) -> dict:
    """The JSON summary of DESIGN.md for a set of runs."""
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
    }
