"""Fusion replicas (``--fusion-replicas``): one leader's orders at a time, failovers within
their bound, standbys whose shadow equals the leader."""

from __future__ import annotations

from logs.checks.base import invariant
from logs.fault_traits import traits_of
from swarm.kernel.events import detail_of


@invariant("single_leader")
def single_leader(view, res) -> None:
    """At every step the waypoints the UAVs flew (each sample says its term) come from one
    term, and no UAV ever goes back to an older term."""
    by_step: dict[int, set[int]] = {}
    last: dict[int, tuple[int, int]] = {}  # uav -> (step, term) of its latest sample
    for (j, _seq), s in sorted(view.history.samples().items(),
                               key=lambda kv: (kv[1].step, kv[0])):
        if s.term:
            by_step.setdefault(s.step, set()).add(s.term)
        before = last.get(j)
        if before is not None and s.term < before[1]:
            res.fail(s.step, view.keys.rss(j), s.seq,
                     f"uav {j} flew a waypoint of term {s.term} at step {s.step} after one of "
                     f"term {before[1]} at step {before[0]}")
        last[j] = (s.step, max(s.term, before[1] if before else 0))
    for k, terms in sorted(by_step.items()):
        if len(terms) > 1:
            res.fail(k, view.keys.rss("*"), None,
                     f"step {k}: the UAVs flew waypoints of terms {sorted(terms)} (two leaders "
                     "obeyed at once)")
    terms = sorted({t for ts in by_step.values() for t in ts})
    res.detail = (f"{len(by_step)} steps, terms {terms}" if terms else
                  "a single fusion (no terms): nothing to check")


@invariant("failover")
def failover(view, res) -> None:
    """After the leader's loss (killed or crashed, or stopped, paused or cut off until it
    lost its lease: a fenced leader or a newer term before its heal; or a replica's restart)
    the next estimate of a new term comes within the lease TTL plus one step deadline. A
    leader that kept its lease through a short fault lost nothing: counted, not timed."""
    events = sorted(view.history.of_kind("event"), key=lambda e: e.log_time)
    leaders = [e for e in events if e.msg.kind == "leader"]
    losses, current, last_fault, kept = [], None, None, 0
    for e in events:
        m, d = e.msg, detail_of(e.msg)
        if d is None:
            continue
        if m.kind == "leader":
            current = d.replica
        elif m.sender == "launcher" and m.kind == "fault" and \
                "fusion/leader" in (d.targets or []):
            # a kind that ends the process: the leader is gone; another may leave it leading
            if "ends_process" in traits_of(d) or lost_lease(view, events, e):
                losses.append(e)
            else:
                kept += 1
            last_fault = e.log_time
        elif m.sender == "launcher" and m.kind == "restart" and \
                d.child == f"fusion-{current}" and \
                (last_fault is None or e.log_time - last_fault > 10e9):
            losses.append(e)  # the leader died by itself (not by a scheduled fault)
    if not leaders:
        res.detail = "a single fusion: no failover to check"
        return
    bound = lease_ttl(leaders) + max(float(getattr(detail_of(e.msg), "deadline", None) or 0.0)
                                     for e in leaders)
    times = []
    estimates = sorted(view.history.estimates(), key=lambda e: e.log_time)
    for loss in losses:
        t_loss = loss.log_time
        before = max((x.msg.term for x in estimates if x.log_time <= t_loss), default=0)
        later = [e for e in estimates if e.log_time > t_loss and e.msg.term > before]
        if not later:
            res.fail(loss.msg.step, loss.topic, loss.msg.seq,
                     f"no estimate of a new term after the leader's loss at step "
                     f"{loss.msg.step}")
            continue
        took = (later[0].log_time - t_loss) / 1e9
        times.append(took)
        if bound and took > bound:
            res.fail(later[0].msg.step, later[0].topic, later[0].msg.seq,
                     f"the next leader's first estimate came {took:.2f} s after the loss "
                     f"(bound: lease TTL + deadline = {bound:g} s)")
    res.detail = (f"{len(times)} failover(s), {', '.join(f'{t:.2f} s' for t in times)} "
                  f"(bound {bound:g} s)" if times else
                  f"{len(leaders)} leader(s), no leader lost") + (
        f"; {kept} fault(s) on the leader it led through (lease kept)" if kept else "")


def lease_ttl(leaders) -> float:
    """The longest lease TTL the ``leader`` events declared (0: none said)."""
    return max((float(getattr(detail_of(e.msg), "ttl", None) or 0.0) for e in leaders),
               default=0.0)


def lost_lease(view, events, fault) -> bool:
    """Did the leader a (non-killing) fault hit stop leading before the fault was healed
    (plus the lease TTL: a paused one finds out when it is continued)? Yes if it was fenced
    or a newer term published by then; without a heal in the recording: assume it did."""
    index = detail_of(fault.msg).index
    heal = next((e for e in events if e.msg.sender == "launcher" and e.msg.kind == "heal"
                 and getattr(detail_of(e.msg), "index", None) == index
                 and e.log_time >= fault.log_time), None)
    if heal is None:
        return True
    ttl = lease_ttl([e for e in events if e.msg.kind == "leader"])
    until = heal.log_time + ttl * 1e9
    before = max((x.msg.term for x in view.history.estimates() if x.log_time <= fault.log_time),
                 default=0)
    return any(fault.log_time < e.log_time <= until for e in events
               if e.msg.kind == "fenced") or any(
        fault.log_time < x.log_time <= until and x.msg.term > before
        for x in view.history.estimates())


@invariant("standby_state")
def standby_state(view, res) -> None:
    """Every standby's shadow equals the leader's: it re-fused each step to the same
    estimate (a standby says so when it does not)."""
    events = [e for e in view.history.of_kind("event")]
    standbys = {e.msg.sender for e in events if e.msg.sender.startswith("standby/")}
    for e in events:
        if e.msg.kind == "standby-diverged":
            d = detail_of(e.msg)
            res.fail(d.step_of if d else e.msg.step, e.topic, e.msg.seq, e.msg.text)
    res.detail = (f"{len(standbys)} standby(s) followed the leader" if standbys else
                  "no standby: nothing to compare")
