"""What kill and stop share: a process taken down by a signal, and brought back."""

from __future__ import annotations

import signal

from swarm.runtime.faults.kinds.base import TARGET_CLASSES, FaultKind, child_name, uav_id


FUSION_BACK_S = 30.0  # a restarted fusion's start: imports, the planner's compile, its resume


class SignalKind(FaultKind):
    """A process ended by ``sig``. A UAV stays down until its window ends (then it is
    respawned and rejoins where the fusion last saw it); a core process is the supervisor's
    to restart: now (inside the barrier), or when its window ends."""

    sig: signal.Signals
    targets = (*TARGET_CLASSES, "etcd")  # etcd/J: a member of the replicas' etcd
    window = "optional"
    restarts = True
    hits_core = True
    cluster = True  # over --hosts: the child signalled over its host's ssh session
    lane = "dead"
    color = "#424242"

    def rules(self, targets, windowed, realtime):
        if "router" in targets and not windowed:
            return ("for_s", "is missing: nothing runs without the router (it is restarted "
                             "when the window ends)")
        return None

    def apply(self, host, fault, target, state):
        uav = target.startswith("uav/")
        if not uav:
            if fault.windowed:
                host.supervisor.hold(target)  # down until the window ends
            else:
                host.supervisor.expect_restart(target)  # the recovery under test
        host.signal_child(child_name(target), self.sig, expected=uav)
        if not uav and not fault.windowed:
            host.supervisor.tend()
            if target == "fusion":
                host.fusion_back(FUSION_BACK_S)
        return [(target, False)] if uav else []

    def heal(self, host, fault, target):
        if target.startswith("uav/"):
            host.respawn_uav(uav_id(target))
            return [(target, True)]
        host.supervisor.release(target)
        if target == "router":
            host.restart_router()
        elif target.startswith("etcd/"):
            host.restart_etcd(int(target[5:]))
        else:
            host.supervisor.expect_restart(target)
            host.supervisor.tend()  # back before the step goes on
            if target == "fusion":
                host.fusion_back(FUSION_BACK_S)
        return []
