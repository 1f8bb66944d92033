"""A run's options beyond its scenario and schedule: what a local run refuses before
anything is made, and what its recording keeps of them (so that a run can be made again from
its recording alone: ``swarm shrink``)."""

from __future__ import annotations

from swarm.kernel.errors import UsageError


def check_options(args) -> None:
    """What a local run cannot be asked: refused before anything is made (exit 2)."""
    if args.secure and args.connect:
        raise UsageError("--secure makes its own router and certificates; it cannot "
                         "--connect (give each process a --zenoh-config instead)")
    if getattr(args, "mutant", None):
        from swarm.runtime.run_specs import mutant_role

        mutant_role(args.mutant)  # (one line for an unknown one)
    if args.secure and (getattr(args, "fusion_replicas", 1) or 1) > 1 and \
            not getattr(args, "cluster", None):
        raise UsageError("--secure with --fusion-replicas: over --hosts (on one machine, a "
                         "lab: sudo swarm lab up --fusion-replicas 2 --secure)")


def run_options(args) -> dict:
    """What the run was asked beyond its scenario and schedule, as the recording keeps it: a
    run can be made again from its recording (``swarm shrink``)."""
    return {"estimator": args.estimator, "planner": args.planner,
            "realtime": bool(args.realtime), "speed": args.speed, "pace": args.pace,
            "deadline": args.deadline, "fusion_replicas": getattr(args, "fusion_replicas", 1),
            "etcd_members": getattr(args, "etcd_members", 1),
            "lease_ttl": getattr(args, "lease_ttl", None),
            "uav_exec": list(getattr(args, "uav_exec", None) or []),
            "fusion_exec": getattr(args, "fusion_exec", None),
            "mutant": getattr(args, "mutant", None), "secure": bool(args.secure)}
