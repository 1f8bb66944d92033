"""What a recorded fault was, as its event says it (the kind's lane, colour and traits), for
the readers of recordings (the checker, the timeline, the viewer), which do not ask the fault
kinds' registry: a recording is data, and may come from another version. Recordings made
before fault events carried them are read with the tables of the kinds of that time."""

from __future__ import annotations

# the kinds as they were when events did not say their lane (the timeline's bands)
LEGACY_LANES = {"kill": "dead", "stop": "dead", "pause": "paused", "partition": "cut",
                "loss": "degraded", "bandwidth": "degraded", "delay": "degraded",
                "clock": "degraded"}
# ... and their traits, before events said them
LEGACY_TRAITS = {"kill": ("ends_process",), "stop": ("ends_process",),
                 "crash": ("ends_process",), "inject": ("forges", "instant")}


def traits_of(detail) -> set[str]:
    """A fault event's traits (``ends_process``, ``forges``, ``instant``)."""
    if detail is None:
        return set()
    said = getattr(detail, "traits", None)
    if said is not None:
        return set(said)
    return set(LEGACY_TRAITS.get(getattr(detail, "action", None) or "", ()))


def lane_of(detail) -> str | None:
    """Its timeline lane (dead, paused, cut, degraded; None: a mark)."""
    lane = getattr(detail, "lane", None)
    return lane if lane is not None else LEGACY_LANES.get(getattr(detail, "action", None) or "")
