"""Seeded random fault schedules (``swarm chaos``), like FoundationDB's simulation or
TigerBeetle's VOPR: the schedule is a pure function of the seed, so a failing seed replays
the same faults.

A schedule has 1 to ``max_faults`` entries of random kinds; UAV targets are drawn as one UAV,
a minority, a majority or all of them, and process kinds may also hit the fusion or the
recorder; windows are random, may overlap (on different processes: a process is never the
target of two open windows at once) and all end before the mission does.
"""

from __future__ import annotations

import random

from swarm.runtime.faults.schedule import INJECT_INPUTS, NETWORK_KINDS, PROCESS_KINDS

LOCKSTEP_KINDS = PROCESS_KINDS + ("partition", "loss", "bandwidth", "delay", "inject")


def default_kinds(realtime: bool, network_ok: bool) -> list[str]:
    kinds = [k for k in LOCKSTEP_KINDS if network_ok or k not in NETWORK_KINDS]
    return kinds + (["clock"] if realtime else [])


def _uav_targets(rng: random.Random, uavs: int) -> list[str]:
    ids = list(range(1, uavs + 1))
    scope = rng.choice(["one", "minority", "majority", "all"] if uavs > 2 else ["one", "all"])
    count = {"one": 1, "minority": max(1, (uavs - 1) // 2), "majority": uavs // 2 + 1,
             "all": uavs}[scope]
    return [f"uav/{j}" for j in sorted(rng.sample(ids, min(count, uavs)))]


def generate(seed: int, *, uavs: int, steps: int, kinds: list[str], realtime: bool = False,
             period_s: float = 10.0, max_faults: int = 4) -> list[dict]:
    """The schedule entries of ``seed`` (dicts, as a schedule file writes them)."""
    rng = random.Random(f"swarm-chaos:{seed}")
    busy: dict[str, list[tuple[float, float]]] = {}  # target -> open windows (start, end)
    entries = []
    first, last = 2, steps - 2  # faults start after step 1 and are healed before the end
    if last <= first or not kinds:
        return []
    for _ in range(rng.randint(1, max_faults)):
        for _attempt in range(20):
            kind = rng.choice(kinds)
            if kind in PROCESS_KINDS and rng.random() < 0.3:
                targets = [rng.choice(["fusion", "recorder"])]
            else:
                targets = _uav_targets(rng, uavs)
            e = {}
            if realtime:
                start = round(rng.uniform(first, last - 1) * period_s, 3)
                length = round(rng.uniform(0.5, 3.0) * period_s, 3)
                end = start + length
                e.update(at_s=start)
            else:
                start = rng.randint(first, last - 1)
                end = min(start + rng.randint(1, 6), last)
                e.update(step=start)
            e.update(kind=kind, target=targets[0] if len(targets) == 1 else targets)
            if kind == "inject":
                e.update(input=rng.choice(INJECT_INPUTS), count=rng.randint(1, 5))
                end = start
            elif targets[0] == "fusion" or realtime:
                if kind == "pause" or rng.random() < 0.5 or realtime:
                    e["for_s"] = round(rng.uniform(0.3, 2.0), 3)
                    end = start + (e["for_s"] if realtime else 1)
            else:
                if kind in ("pause", "partition", "loss", "bandwidth", "delay") or \
                        rng.random() < 0.6:
                    e["until_step"] = end
                else:
                    end = steps  # a kill or stop for good: the process stays down
            if kind == "partition":
                e["mode"] = rng.choice(["hard", "silent"])
            elif kind == "loss":
                e["percent"] = rng.choice([10, 25, 50])
            elif kind == "bandwidth":
                e["kbit"] = rng.choice([16, 64, 256])
            elif kind == "delay":
                e["ms"] = rng.choice([20, 100, 300])
            elif kind == "clock":
                e["offset_s"] = round(rng.choice([-1, 1]) * rng.uniform(0.2, 2.0) * period_s, 3)
            span = (start, end)
            if any(s < span[1] and span[0] < t for tg in targets
                   for s, t in busy.get(tg, [])):
                continue  # that process is already under a fault then: draw again
            if kind in ("kill", "stop") and targets[0].startswith("uav/") and \
                    "until_step" not in e and len(targets) == uavs:
                continue  # not every UAV down for good: nothing would be left to check
            for tg in targets:
                busy.setdefault(tg, []).append(span)
            entries.append(e)
            break
    return entries
