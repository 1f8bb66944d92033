"""``drop``: a share of the target's samples never reach the fusion (chosen by the seed)."""

from swarm.runtime.faults.kinds import register
from swarm.runtime.faults.kinds.base import Param
from swarm.runtime.faults.kinds.message import MessageKind


@register
class Drop(MessageKind):
    name = "drop"
    rank = 10
    doc = "the fusion drops percent of the targets' samples (which ones: the seed decides)"
    params = (Param("percent", "share of samples dropped", required=True, lo=0, hi=100,
                    lo_open=True),)
    color = "#6d4c41"

    def message_effect(self, params):
        return {"percent": float(params.get("percent", 100.0)), "copies": 0}

    def draw(self, rng, period_s):
        return {"percent": rng.choice([25, 50, 100])}
