"""What a recording says about its run: trace, errors against the recorded truth, loss."""

from __future__ import annotations

import json

import numpy as np

from fusion.fim import accumulate, trace_of_inverse
from fusion.metrics import MissionResult, mission_result, pcrlb_prior, per_step_stats
from swarm.kernel.scenario import from_dict


def _json(m):
    try:
        return json.loads(m.data)
    except (ValueError, UnicodeDecodeError):
        return None


def decoded(rec, suffix: str) -> list[dict]:
    out = []
    for m in rec.by_topic(suffix):
        d = _json(m)
        if isinstance(d, dict):
            out.append(d)
    return out


def scenario_of(rec):
    """The scenario a recording ran with (from its truth message or its metadata)."""
    truths = decoded(rec, "/truth")
    if truths and isinstance(truths[0].get("scenario"), dict):
        return from_dict(truths[0]["scenario"], "recorded scenario")
    toml = rec.metadata.get("swarm.scenario", {}).get("toml")
    if toml:
        import tomllib

        return from_dict(tomllib.loads(toml), "recorded scenario")
    return None


def sample_index(rec) -> dict[tuple[int, int], dict]:
    """RSS samples by (uav id, seq): only those on their own UAV's key with a matching
    sender, and the first of any repeats, which is the one a fusion would have accepted."""
    out: dict[tuple[int, int], dict] = {}
    for m in rec.by_topic("/rss"):
        s = _json(m)
        try:
            j, seq = int(s["uav_id"]), int(s["seq"])
            ok = (m.topic.split("/")[-2] == str(j) and s.get("sender") == f"uav/{j}")
        except (KeyError, TypeError, ValueError, IndexError):
            continue
        if ok:
            out.setdefault((j, seq), s)
    return out


def trace_of(rec) -> list[dict]:
    """``--trace`` records from a recording: estimate of step k, poses of the samples it fused."""
    samples = sample_index(rec)
    out = {}
    for e in decoded(rec, "/fusion/estimate"):
        k = e.get("step", 0)
        if not isinstance(k, int) or k < 1 or e.get("sender") != "fusion":
            continue  # (a step's estimate may be repeated for a joiner: the last one counts)
        uavs = {}
        for ref in sorted(e.get("fused", []), key=lambda r: r[0]):
            s = samples.get((int(ref[0]), int(ref[1])))
            if s is not None:
                uavs[str(ref[0])] = [float(v) for v in s["position"]]
        out[k] = {"step": k, "estimate": list(e["estimate"]), "P": [list(r) for r in e["P"]],
                  "uavs": uavs}
    return [out[k] for k in sorted(out)]


def _own_key(sender: str, topic: str) -> bool:
    """Whether ``sender`` may publish on ``topic`` (a UAV on its own keys, etc.)."""
    tail = topic.split("/", 2)[2] if topic.count("/") >= 2 else ""
    if tail == "event":
        return True
    if sender.startswith("uav/"):
        return tail == f"{sender}/rss"
    if sender == "fusion":
        return tail == "fusion/estimate" or (tail.startswith("uav/") and tail.endswith("/waypoint"))
    return tail == "truth"


def loss_report(rec) -> dict:
    """Messages each process says it sent against those recorded (distinct sequence numbers).

    Senders are the processes that held a liveliness token or said goodbye; the sent count is
    what the 'bye' event declares, else the highest sequence seen (a crashed process). Messages
    from anyone else (spoofed, unknown) are not the recording's to account for.
    """
    known = set()
    for m in rec.messages:
        if "/alive/" in m.topic:
            role_id = m.topic.split("/alive/", 1)[1]
            known.add("fusion" if role_id.startswith("fusion/") else role_id)
    seqs: dict[str, set] = {}
    declared: dict[str, int] = {}
    for m in rec.messages:
        if "/alive/" in m.topic or not m.topic.startswith("swarm/"):
            continue
        d = _json(m)
        if not isinstance(d, dict) or not isinstance(d.get("seq"), int):
            continue
        sender = str(d.get("sender"))
        if not _own_key(sender, m.topic):
            continue
        seqs.setdefault(sender, set()).add(d["seq"])
        if d.get("kind") == "bye" and isinstance(d.get("detail", {}).get("sent"), int):
            declared[sender] = d["detail"]["sent"]
    per = {}
    for sender in sorted(known | set(declared)):
        got = seqs.get(sender, set())
        sent = declared.get(sender, max(got, default=0))
        recorded = sum(1 for q in got if 1 <= q <= sent)
        per[sender] = {"sent": sent, "recorded": recorded, "lost": sent - recorded,
                       "declared": sender in declared}
    return {"lost": sum(p["lost"] for p in per.values()), "senders": per}


def result_of(rec, seed: int | None = None) -> MissionResult | None:
    """A MissionResult rebuilt from the recording (None without truth or estimates)."""
    truths = decoded(rec, "/truth")
    trace = trace_of(rec)
    sc = scenario_of(rec)
    if not truths or not trace or sc is None:
        return None
    truth = np.array(truths[0]["source"], float)
    est = np.array([r["estimate"] for r in trace], float)
    cov = np.array([r["P"] for r in trace], float)
    ch = sc.channel
    j = pcrlb_prior(sc.area)
    pc = []
    for r in trace:
        if r["uavs"]:
            j = accumulate(j, truth, np.array(list(r["uavs"].values())), ch.path_loss_exponent,
                           ch.d0_m, ch.sigma_db)
        pc.append(float(trace_of_inverse(j)))
    return mission_result(truths[0].get("seed", 0), truth, est, cov, pc,
                          [{int(k): tuple(v) for k, v in r["uavs"].items()} for r in trace])


def per_step_of(rec):
    res = result_of(rec)
    return per_step_stats([res]) if res is not None else []


def events_of(rec) -> list[dict]:
    return [{"step": e.get("step"), "sender": e.get("sender"), "kind": e.get("kind"),
             "text": e.get("text")} for e in decoded(rec, "/event")]


def members_of(rec) -> list[int]:
    seen = set()
    for e in decoded(rec, "/fusion/estimate"):
        seen.update(int(m) for m in e.get("members", []) if isinstance(m, int))
    return sorted(seen)
