"""``clock``: a UAV's clock offset for the window (real time only: in lockstep the fusion
is every UAV's clock)."""

from swarm.runtime.faults.kinds import register
from swarm.runtime.faults.kinds.base import FaultKind, Param, uav_id


@register
class Clock(FaultKind):
    name = "clock"
    rank = 9
    doc = "offset the target UAVs' clocks by offset_s for the window (real time only)"
    params = (Param("offset_s", "seconds added to the UAV's clock", required=True, hi=3600,
                    nonzero=True),)
    window = "required"
    targets = ("uav",)
    target_rule = "a clock fault is for UAVs"
    realtime_only = "needs --realtime: in lockstep the fusion is every UAV's clock"
    reproducible = False
    cluster = True
    needs_clock_file = True  # the run gives each UAV the file its offset is written to

    def apply(self, host, fault, target, state):
        host.write_clock(uav_id(target), fault.params["offset_s"])
        return []

    def heal(self, host, fault, target):
        host.write_clock(uav_id(target), 0.0)
        return []

    def draw(self, rng, period_s):
        return {"offset_s": round(rng.choice([-1, 1]) * rng.uniform(0.2, 2.0) * period_s, 3)}
