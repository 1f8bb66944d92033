"""The schedule was carried out: what the recording's metadata says was planned, its events
say was done."""

from __future__ import annotations

from logs.checks.base import invariant
from swarm.kernel.events import detail_of


def _windowed(entry: dict) -> bool:
    return "until_step" in entry or "for_s" in entry


@invariant("schedule")
def schedule(view, res) -> None:
    """Every fault of the recorded schedule was injected (the entry as scheduled), every
    windowed one healed after it was injected, and no injection reported a failure."""
    if view.schedule_error:
        res.fail(None, "metadata swarm.faults", None, view.schedule_error)
        return
    entries = view.schedule or []
    if not entries:
        res.detail = "no fault schedule recorded"
        return
    key = view.keys.event
    for i, entry in enumerate(entries, 1):
        slot = view.fault_events.get(i)
        step = entry.get("step")
        what = f"fault {i} ({entry.get('kind')} {entry.get('target')})"
        if slot is None or slot.fault is None:
            res.fail(step, key, None, f"{what} was never injected")
            continue
        if getattr(detail_of(slot.fault.msg), "entry", None) != entry:
            res.fail(step, key, slot.fault.msg.seq,
                     f"{what}: the injected entry is not the scheduled one")
        heal = slot.heal
        if _windowed(entry) and heal is None:
            res.fail(entry.get("until_step", step), key, None, f"{what} was never healed")
        elif heal is not None and heal.log_time < slot.fault.log_time:
            res.fail(step, key, heal.msg.seq, f"{what} healed before injected")
        for failed in slot.failed:
            res.fail(step, key, failed.msg.seq, f"{what}: {failed.msg.text}")
    res.detail = (f"{len(entries)} faults injected, "
                  f"{sum(1 for e in entries if _windowed(e))} windows healed")
