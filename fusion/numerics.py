"""A fingerprint of this machine's floating point, as the fusion computes with it.

"Bit for bit" (a lockstep run equals ``swarm sim``; ``swarm check`` re-fuses a recording) is a
promise about one machine's numerics: numpy picks its kernels by the CPU's SIMD level
(AVX2, AVX-512, ...) and its version, and kernels may differ in the last bit, which a grid
filter's adaptive layout amplifies. The recorder keeps the fingerprint of the machine that
fused the run; a re-fusion that differs on a machine with another fingerprint (or of a
recording that has none) is "unknown", not a violation.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache


@lru_cache(maxsize=1)
def fingerprint() -> str:
    """A digest of numpy's version, its elementwise results over fixed wide-ranging inputs,
    and a short canned mission of the grid filter and the det-FIM planner (three steps of
    three UAVs, the paper's scenario and seed 0)."""
    import numpy as np

    from fusion.engine import FusionEngine, Sample
    from swarm.kernel.channel import draw_source, measure
    from swarm.kernel.scenario import from_dict

    x = np.linspace(-745.0, 709.0, 4001)
    pos = np.geomspace(1e-300, 1e300, 4001)
    ang = np.linspace(-40.0, 40.0, 4001)
    parts = [np.exp(x), np.log(pos), np.log10(pos), np.sqrt(pos), np.hypot(ang, ang[::-1]),
             np.sin(ang), np.cos(ang), np.arctan2(ang, ang[::-1]), np.logaddexp(x, x[::-1])]
    sc = from_dict({"run": {"steps": 3}})
    engine = FusionEngine(sc, "grid", "fim", 0)
    source = draw_source(0, sc.area)
    poses = {j: (p, sc.start_heading(p)) for j, p in sc.start_positions().items()}
    for k in range(1, 4):
        samples = [Sample(j, p, h, measure(0, j, k, source, p, sc.channel))
                   for j, (p, h) in sorted(poses.items())]
        engine.update(k, samples)
        parts += [engine.estimate, engine.covariance]
        for j, cmd in engine.plan(k, samples).items():
            poses[j] = (tuple(cmd.waypoint), cmd.heading)
            parts.append(np.array([*cmd.waypoint, cmd.heading]))
    h = hashlib.blake2b(np.__version__.encode(), digest_size=8)
    for p in parts:
        h.update(np.ascontiguousarray(p, dtype=np.float64).tobytes())
    return h.hexdigest()
