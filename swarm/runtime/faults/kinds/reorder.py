"""``reorder``: the target's samples of each window held and delivered newest first."""

from swarm.runtime.faults.kinds import register
from swarm.runtime.faults.kinds.base import Param
from swarm.runtime.faults.kinds.message import MessageKind


@register
class Reorder(MessageKind):
    name = "reorder"
    rank = 12
    doc = "the fusion gets the targets' samples of each window steps at its last, newest first"
    params = (Param("window", "steps per reordered block", type="integer", lo=2, hi=100,
                    default=2),)
    color = "#00838f"

    def message_effect(self, params):
        return {"block_steps": int(params["window"])}

    def draw(self, rng, period_s):
        return {"window": rng.choice([2, 3])}
