"""The mission in one process (``swarm sim``): UAV kinematics + sensor + fusion engine.

Step k = 1..K: every UAV measures at its current pose (noise a pure function of seed, id,
k), the engine fuses the samples, then plans the waypoints the UAVs fly to for step k+1.
"""

from __future__ import annotations

import numpy as np

from agents.kinematics import follow
from fusion.engine import FusionEngine, Sample
from fusion.fim import Pcrlb
from fusion.metrics import MissionResult, mission_result
from swarm.kernel.channel import draw_source, measure


def run_mission(scenario, estimator: str, planner: str, seed: int | None = None,
                keep_positions: bool = True, on_step=None) -> MissionResult:
    seed = scenario.run.seed if seed is None else seed
    ch = scenario.sensor_channel  # what the sensors measure with ([truth] on [channel])
    truth = draw_source(seed, scenario.area)
    engine = FusionEngine(scenario, estimator, planner, seed)
    poses = {j: (p, scenario.start_heading(p)) for j, p in scenario.start_positions().items()}
    steps = scenario.run.steps
    est = np.zeros((steps, 2))
    cov = np.zeros((steps, 2, 2))
    bound = Pcrlb(scenario)
    pcrlb = np.zeros(steps)
    positions_log = []
    nuisance = []
    clipped = 0
    limits = engine.limits
    for i in range(steps):
        k = i + 1
        samples = [Sample(j, pos, head, measure(seed, j, k, truth, pos, ch))
                   for j, (pos, head) in poses.items()]
        engine.update(k, samples)
        est[i] = engine.estimate
        cov[i] = engine.covariance
        nuisance.append(engine.nuisance())
        pcrlb[i] = bound.add(truth, np.array([s.position for s in samples]))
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
    return mission_result(seed, truth, est, cov, pcrlb, positions_log, clipped, nuisance)
