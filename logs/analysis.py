"""What a recording says about its run: trace, errors against the recorded truth, loss.

Everything is read from the run's ``History`` (decoded and checked like live input), so a
garbled, foreign or spoofed message cannot pass for the fusion's or a UAV's.
"""

from __future__ import annotations

import numpy as np

from fusion.fim import Pcrlb
from fusion.metrics import MissionResult, mission_result, per_step_stats
from logs.history import History
from swarm.kernel.events import detail_of


def history_of(rec) -> History:
    """The recording's history, computed once per recording object."""
    h = rec.derived.get("history")
    if h is None:
        h = rec.derived["history"] = History.of(rec)
    return h


def scenario_of(rec):
    """The scenario a recording ran with (from its truth message or its metadata)."""
    return history_of(rec).scenario(rec)


def trace_of(rec) -> list[dict]:
    """``--trace`` records from a recording: estimate of step k, poses of the samples it fused."""
    h = history_of(rec)
    samples = h.samples()
    out = []
    for k, e in h.last_estimate_per_step().items():
        uavs = {}
        for ref in sorted(e.fused, key=lambda r: r.uav_id):
            s = samples.get((ref.uav_id, ref.seq))
            if s is not None:
                uavs[str(ref.uav_id)] = [float(v) for v in s.position]
        rec = {"step": k, "estimate": list(e.estimate), "P": [list(r) for r in e.P],
               "uavs": uavs}
        if e.nuisance:
            rec["nuisance"] = {n: list(v) for n, v in e.nuisance.items()}
        out.append(rec)
    return out


def loss_report(rec) -> dict:
    """Messages each process says it sent against those recorded (distinct sequence numbers).

    Senders are the processes that held a liveliness token or said goodbye; the sent count is
    what the 'bye' event declares, else the highest sequence seen (a crashed process), in its
    own messages or in the fusion's word for it (a sample the fusion fused was sent, also
    when it is not in the recording). Messages from anyone else (spoofed, unknown) are not
    the recording's to account for.
    """
    h = history_of(rec)
    known = set()
    seqs: dict[str, set] = {}
    declared: dict[str, int] = {}
    for e in h.entries:
        if e.kind == "alive":
            role_id = e.topic.split("/alive/", 1)[1]
            known.add("fusion" if role_id.startswith("fusion/") else role_id)
            continue
        sender = e.msg.sender
        if e.kind == "event" and not _own_event(sender):
            continue
        seqs.setdefault(sender, set()).add(e.msg.seq)
        if e.kind == "event" and e.msg.kind == "bye" and (d := detail_of(e.msg)) is not None:
            declared[sender] = d.sent
    acked: dict[str, int] = {}  # uav/J -> the highest seq of its samples fused
    for e in h.estimates():
        for f in e.msg.fused:
            acked[f"uav/{f.uav_id}"] = max(acked.get(f"uav/{f.uav_id}", 0), f.seq)
    per = {}
    for sender in sorted(known | set(declared) | set(acked)):
        got = seqs.get(sender, set())
        sent = declared.get(sender, max(max(got, default=0), acked.get(sender, 0)))
        recorded = sum(1 for q in got if 1 <= q <= sent)
        per[sender] = {"sent": sent, "recorded": recorded, "lost": sent - recorded,
                       "declared": sender in declared}
    return {"lost": sum(p["lost"] for p in per.values()), "senders": per}


def _own_event(sender: str) -> bool:
    return sender in ("fusion", "launcher", "recorder") or sender.startswith(("uav/",
                                                                              "standby/"))


def result_of(rec) -> MissionResult | None:
    """A MissionResult rebuilt from the recording (None without truth or estimates)."""
    h = history_of(rec)
    truth_msg = h.truth()
    trace = trace_of(rec)
    sc = scenario_of(rec)
    if truth_msg is None or not trace or sc is None:
        return None
    truth = np.array(truth_msg.source, float)
    est = np.array([r["estimate"] for r in trace], float)
    cov = np.array([r["P"] for r in trace], float)
    bound = Pcrlb(sc)
    pc = [bound.add(truth, np.array(list(r["uavs"].values()))) if r["uavs"] else
          bound.current() for r in trace]
    return mission_result(truth_msg.seed, truth, est, cov, pc,
                          [{int(k): tuple(v) for k, v in r["uavs"].items()} for r in trace],
                          nuisance=[{n: tuple(v) for n, v in r.get("nuisance", {}).items()}
                                    for r in trace])


def per_step_of(rec):
    res = result_of(rec)
    return per_step_stats([res]) if res is not None else []


def events_of(rec) -> list[dict]:
    return [{"step": e.step, "sender": e.sender, "kind": e.kind, "text": e.text}
            for e in history_of(rec).events()]


def members_of(rec) -> list[int]:
    seen = set()
    for e in history_of(rec).estimates():
        seen.update(e.msg.members)
    return sorted(seen)
