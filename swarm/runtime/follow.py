"""A mission's middle: until the final estimate, the bus pumped, the children tended, the
schedule's faults driven, progress shown; a mission that stalls is an error."""

from __future__ import annotations

import math
import time
from typing import Callable

from swarm.kernel.errors import SwarmError


# The children are tended this often, not on every message pumped: a pump returns with each
# message, and tending scans every child (at N = 1000, a thousand polls a scan)
TEND_S = 0.1
JOIN_S = 0.05  # (before the first estimate, see follow)


def follow(watch, tend: list[Callable[[], object]], nemesis, *, progress, truth, stall_s: float,
           realtime: bool, log_path, first_step: Callable[[], None], members: int = 0) -> None:
    """Until ``watch`` saw the final estimate: ``tend`` each turn (a true answer is progress:
    a child restarted), ``nemesis`` (None: no schedule) driven by barriers, estimates and its
    clock, ``progress`` (a context manager giving ``advance(step, info=)``) advanced with the
    error against ``truth``; ``first_step()`` once step 1 is out. No new step for ``stall_s``
    is an error naming ``log_path``; before the first estimate ``JOIN_S`` more for each of
    ``members`` (the fusion's start takes a join each: at N = 2000 on a loaded 2-core
    machine, ~38 a second, 14 s for its own start before them: 60 s ran out)."""
    with progress as advance:
        last_progress = time.monotonic()
        last_step, tend_due = -1, 0.0
        while not watch.final:
            watch.pump(TEND_S)
            if time.monotonic() >= tend_due:  # (not once a message: see TEND_S)
                tend_due = time.monotonic() + TEND_S
                if any([t() for t in tend]):
                    last_progress = time.monotonic()
            if nemesis is not None:
                drive(watch, nemesis, realtime)
            est = watch.last_estimate
            if est and est.get("step", 0) != last_step:
                last_step = est["step"]
                last_progress = time.monotonic()
                if nemesis is not None:
                    nemesis.on_estimate(last_step)
                if last_step >= 1:
                    first_step()
                err = math.dist(est["estimate"], truth)
                advance(last_step, info=f"members {len(est.get('members', []))}  "
                                        f"error {err:8.1f} m")
            if time.monotonic() - last_progress > stall_s + (JOIN_S * members
                                                             if last_step == -1 else 0.0):
                raise SwarmError(f"no progress for {time.monotonic() - last_progress:.0f} s "
                                 f"at step {last_step}; see {log_path}")


def drive(watch, nemesis, realtime: bool) -> None:
    """Barriers the fusion waits at, the schedule's clock, real time's t0."""
    while watch.barriers:
        nemesis.on_barrier(watch.barriers.pop(0))
    est = watch.last_estimate
    if nemesis.t0 is None and est and realtime and est.get("t0_wall"):
        nemesis.t0 = float(est["t0_wall"])
    nemesis.tick()
