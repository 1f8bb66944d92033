"""What the message kinds share: the fusion applies them to a UAV's samples as they enter
it, decided by the run's seed (``swarm.kernel.message_faults``); the nemesis only marks
their windows. The reproducible counterparts of loss, delay and reordering on the wire.

Each kind says what it does to a sample in ``message_effect`` (the fields of the kernel's
``MessageFault``); ``fusion_entries`` gives the fusion its schedule's faults in those terms,
so the fusion knows no kind by name."""

from __future__ import annotations

from swarm.runtime.faults.kinds.base import FaultKind


class MessageKind(FaultKind):
    window = "required"
    targets = ("uav", "fusion")
    target_rule = "message faults act on UAVs' samples entering the fusion: give uav/J, " \
                  "uav/*, a list of them, or fusion (every UAV's)"
    lockstep_only = "message faults are decided by step: a lockstep run only"
    scope = "message"
    in_fusion = True  # the fusion gets its faults (fusion_entries) and applies them
    cluster = True  # wherever the fusion runs
    lane = "degraded"

    def apply(self, host, fault, target, state):
        return []  # the fusion does it, at the steps the schedule names

    def needs_backfill(self, fault) -> bool:
        return False


def fusion_entries(entries: list[dict]) -> list[dict]:
    """The faults the fusion applies among a schedule's entries (``[[fault]]`` tables, as
    written; the others are not the fusion's), each as what it does to the samples it holds:
    ``index`` (its place in the schedule), ``name``, ``target``, ``step``, ``until_step``
    (when given) and its kind's ``message_effect``."""
    from swarm.runtime.faults import kinds as registry

    known = registry.load()
    out = []
    for i, e in enumerate(entries, 1):
        kind = known.get(e.get("kind")) if isinstance(e, dict) else None
        if kind is None or not kind.in_fusion:
            continue
        params = {**kind.defaults(), **{q.name: e[q.name] for q in kind.params if q.name in e}}
        out.append({"index": i, "name": kind.name, "target": e["target"], "step": e["step"],
                    **({"until_step": e["until_step"]} if "until_step" in e else {}),
                    **kind.message_effect(params)})
    return out
