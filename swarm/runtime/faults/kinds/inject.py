"""``inject``: hostile input forged on a UAV's keys (``swarm inject``), once."""

from fusion.gate import REJECT_KINDS
from swarm.runtime.faults.kinds import register
from swarm.runtime.faults.kinds.base import FaultKind, Param, uav_id

# one forgery per kind of input the fusion's gate refuses, and a fusion's order of a stale
# term (which the UAVs must refuse)
INPUTS = (*REJECT_KINDS, "stale_waypoint")


@register
class Inject(FaultKind):
    name = "inject"
    rank = 8
    doc = "forge count hostile messages of one input kind on the target UAVs' keys"
    params = (Param("input", "what to forge", type="choice", choices=INPUTS, required=True),
              Param("count", "how many", type="integer", lo=1, hi=100000, default=1))
    window = "never"
    no_window_reason = "is not for an injection (it happens once; give count)"
    targets = ("uav",)
    target_rule = "inject forges samples on UAV keys: give uav/J"
    lane = None  # a moment: a mark on the timeline, not a state
    cluster = True
    needs_injector = True
    color = "#8e24aa"

    def apply(self, host, fault, target, state):
        state.procs.append(host.spawn_injector(fault, uav_id(target)))
        return [(f"injector/{target[4:]}", True)]  # listening before the step goes

    def needs_backfill(self, fault) -> bool:
        return False

    def draw(self, rng, period_s):
        return {"input": rng.choice(REJECT_KINDS), "count": rng.randint(1, 5)}
