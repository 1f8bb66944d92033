"""Fault kinds of a test's own, loaded through $SWARM_FAULT_KINDS: adding a kind is one
module; the schedule, chaos, the nemesis and the timeline pick it up unchanged."""

from swarm.runtime.faults.kinds import register
from swarm.runtime.faults.kinds.base import FaultKind, Param


@register
class Tag(FaultKind):
    """Marks its targets (an event on apply and on heal): visible in the recording."""

    name = "tag"
    doc = "say 'tagged' for the window (a toy)"
    params = (Param("label", "what to say", type="choice", choices=("red", "blue"),
                    required=True),)
    window = "required"
    targets = ("uav",)
    target_rule = "a tag is for UAVs"
    lane = "degraded"
    color = "#00897b"

    def apply(self, host, fault, target, state):
        host.event("tagged", f"{target} tagged {fault.params['label']}", target=target)
        return []

    def heal(self, host, fault, target):
        host.event("untagged", f"{target} untagged", target=target)
        return []

    def draw(self, rng, period_s):
        return {"label": rng.choice(["red", "blue"])}


@register
class Flux(FaultKind):
    """A kind this machine cannot inject: its probe says why."""

    name = "flux"
    doc = "needs hardware nobody has (a toy)"
    window = "never"

    def probe(self):
        return "needs a flux capacitor, which this machine does not have"

    def apply(self, host, fault, target, state):
        raise AssertionError("never applied: the probe refuses it")
