"""``late``: every sample of the target reaches the fusion ``steps`` steps after its own."""

from swarm.runtime.faults.kinds import register
from swarm.runtime.faults.kinds.base import Param
from swarm.runtime.faults.kinds.message import MessageKind


@register
class Late(MessageKind):
    name = "late"
    rank = 13
    doc = "the fusion gets each of the targets' samples steps steps late"
    params = (Param("steps", "how many steps late", type="integer", lo=1, hi=100,
                    default=1),)
    color = "#ad1457"

    def message_effect(self, params):
        return {"late_steps": int(params["steps"])}

    def draw(self, rng, period_s):
        return {"steps": rng.choice([1, 2])}
