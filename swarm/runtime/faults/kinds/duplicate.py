"""``duplicate``: a share of the target's samples reach the fusion twice."""

from swarm.runtime.faults.kinds import register
from swarm.runtime.faults.kinds.base import Param
from swarm.runtime.faults.kinds.message import MessageKind


@register
class Duplicate(MessageKind):
    name = "duplicate"
    rank = 11
    doc = "the fusion gets percent of the targets' samples twice (the seed decides which)"
    params = (Param("percent", "share of samples delivered twice", lo=0, hi=100,
                    lo_open=True, default=100.0),)
    color = "#5e35b1"

    def message_effect(self, params):
        return {"percent": float(params["percent"]), "copies": 2}

    def draw(self, rng, period_s):
        return {"percent": rng.choice([50, 100])}
