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

from swarm.runtime.faults import kinds as registry


def default_kinds(realtime: bool, network_ok: bool) -> list[str]:
    """Every kind a run of this mode can have (those needing namespaces only if
    ``network_ok``), in the registry's order."""
    return [k.name for k in registry.load().values()
            if (network_ok or not k.network) and (realtime or not k.realtime_only)
            and not (realtime and k.lockstep_only)
            and not k.cluster_only]  # a machine's kind: chaos --hosts draws it


def _uav_targets(rng: random.Random, uavs: int) -> list[str]:
    ids = list(range(1, uavs + 1))
    scope = rng.choice(["one", "minority", "majority", "all"] if uavs > 2 else ["one", "all"])
    count = {"one": 1, "minority": max(1, (uavs - 1) // 2), "majority": uavs // 2 + 1,
             "all": uavs}[scope]
    return [f"uav/{j}" for j in sorted(rng.sample(ids, min(count, uavs)))]


def generate(seed: int, *, uavs: int, steps: int, kinds: list[str], realtime: bool = False,
             period_s: float = 10.0, max_faults: int = 4, replicas: int = 1,
             etcd_members: int = 1) -> list[dict]:
    """The schedule entries of ``seed`` (dicts, as a schedule file writes them). With
    ``replicas``, the fusion is hit as fusion/leader or fusion/standby, and with three etcd
    members a member may be too (the same seed, another schedule: replicas are a setting)."""
    rng = random.Random(f"swarm-chaos:{seed}")
    busy: dict[str, list[tuple[float, float]]] = {}  # target -> open windows (start, end)
    entries = []
    first, last = 2, steps - 2  # faults start after step 1 and are healed before the end
    if last <= first or not kinds:
        return []
    for _ in range(rng.randint(1, max_faults)):
        for _attempt in range(20):
            e, targets, span = _draw(rng, kinds, uavs, steps, first, last, realtime, period_s,
                                     _core_targets(replicas, etcd_members))
            if any(s < span[1] and span[0] < t for tg in targets
                   for s, t in busy.get(tg, [])):
                continue  # that process is already under a fault then: draw again
            if any(t.startswith("etcd/") for t in targets) and \
                    any(t.startswith("etcd/") for t in busy):
                continue  # one etcd member at most: two down for good is no quorum ever
            if registry.get(e["kind"]).window == "optional" and targets[0].startswith("uav/") \
                    and "until_step" not in e and "for_s" not in e and len(targets) == uavs:
                continue  # not every UAV down for good: nothing would be left to check
            for tg in targets:
                busy.setdefault(tg, []).append(span)
            entries.append(e)
            break
    return entries


def _core_targets(replicas: int, etcd_members: int) -> list[str]:
    """The services chaos may hit besides the UAVs."""
    if replicas < 2:
        return ["fusion", "recorder"]
    return ["fusion/leader", "fusion/standby", "recorder",
            *([f"etcd/{j}" for j in range(1, etcd_members + 1)] if etcd_members > 1 else [])]


def _draw(rng, kinds, uavs, steps, first, last, realtime, period_s,
          core=("fusion", "recorder")):
    """One random entry: (entry, its targets, its span in steps or seconds)."""
    spec = registry.get(rng.choice(kinds))
    hit = [t for t in core if t.split("/", 1)[0] in spec.targets]
    if spec.hits_core and hit and rng.random() < 0.3:
        targets = [rng.choice(hit)]
    else:
        targets = _uav_targets(rng, uavs)
    e = {}
    if realtime:
        start = round(rng.uniform(first, last - 1) * period_s, 3)
        end = start + round(rng.uniform(0.5, 3.0) * period_s, 3)
        e.update(at_s=start)
    else:
        start = rng.randint(first, last - 1)
        end = min(start + rng.randint(1, 6), last)
        e.update(step=start)
    e.update(kind=spec.name, target=targets[0] if len(targets) == 1 else targets)
    if spec.window == "never":
        e.update(spec.draw(rng, period_s))
        return e, targets, (start, start)
    if targets[0].startswith(("fusion", "etcd/")) or realtime:
        # a core process under a kind that must end always gets a timed window
        if (spec.hits_core and spec.window == "required") or rng.random() < 0.5 or realtime:
            e["for_s"] = round(rng.uniform(0.3, 2.0), 3)
            end = start + (e["for_s"] if realtime else 1)
    elif spec.window == "required" or rng.random() < 0.6:
        e["until_step"] = end
    else:
        end = steps  # a kill or stop for good: the process stays down
    e.update(spec.draw(rng, period_s))
    return e, targets, (start, end)


def host_kinds() -> list[str]:
    """The kinds chaos draws over a cluster (``hosts_rank``), in that order (so a seed draws
    the same schedule as long as the kinds are the same)."""
    drawn = [k for k in registry.load().values() if k.hosts_rank is not None]
    return [k.name for k in sorted(drawn, key=lambda k: (k.hosts_rank, k.name))]


def generate_hosts(seed: int, *, hosts: list[str], fusion_host: str, uavs: int, steps: int,
                   kinds: list[str], max_faults: int = 3, replicas: bool = False) -> list[dict]:
    """The schedule of ``seed`` over a cluster, one fault at a time, each kind's target (and
    parameters) as it draws them over hosts (``draw_over_hosts``: host crashes and pauses,
    Jepsen's partition shapes, kills of UAVs). A kind that takes a host down gets a window in
    seconds on the fusion's host. With ``replicas`` (fusion replicas on several hosts), a
    kind that ``hits_leader`` may hit the leader's host (fusion/leader: who leads is asked
    when it applies)."""
    rng = random.Random(f"swarm-chaos-hosts:{seed}")
    entries, at = [], 2
    for _ in range(rng.randint(1, max_faults)):
        if at >= steps - 3:
            break
        spec = registry.get(rng.choice(kinds))
        length = rng.randint(1, 3)
        e = {"step": at, "kind": spec.name, **spec.draw_over_hosts(rng, hosts, uavs)}
        if replicas and spec.hits_leader and rng.random() < 0.4:
            e["target"] = "fusion/leader"
            e.pop("peers", None)
            e["for_s"] = round(rng.uniform(3.0, 6.0), 3)  # past a 2 s lease: a failover
            entries.append(e)
            break  # the last one: a window in seconds spans steps no later fault may share
        elif spec.downs_host and e["target"] == f"host/{fusion_host}" and not replicas:
            e["for_s"] = round(rng.uniform(0.5, 2.0), 3)
            at += 2
        else:
            e["until_step"] = at + length
            at += length + 1
        entries.append(e)
    return entries
