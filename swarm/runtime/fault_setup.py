"""A run's faults: the schedule checked against this machine, what they need set up (the
guardian, the namespaces and relays, the nemesis), and the ``FaultHost`` the kinds act
through (``swarm.runtime.faults.host``), over the run's own children."""

from __future__ import annotations

import os
import signal
import time
import zlib
from pathlib import Path

from swarm.kernel.errors import SwarmError, UsageError


def load_schedule(args, scenario):
    """The run's schedule, checked against this machine and this run's options before
    anything starts (exit 2 with one line naming the entry, or the kind that cannot be)."""
    from swarm.runtime.faults import kinds as registry
    from swarm.runtime.faults.schedule import load

    cluster = getattr(args, "cluster", None)
    sched = load(args.faults, uavs=scenario.uavs.count, steps=scenario.run.steps,
                 realtime=args.realtime,
                 hosts=tuple(h.name for h in cluster.hosts) if cluster else ())
    if cluster is not None:  # acts on the hosts: checked by swarm.runtime.hosts_mission
        check_replica_targets({t for f in sched.faults for t in f.targets}, args)
        check_etcd_quorum(sched, args)
        return sched
    machine = sorted(k for k in sched.kinds if registry.get(k).cluster_only)
    if machine:
        raise UsageError(f"fault kind {machine[0]} acts on machines: it is for a run over a "
                         "cluster (--hosts)")
    network = sorted(k for k in sched.kinds if registry.get(k).network)
    targets = {t for f in sched.faults for t in f.targets}
    if network:
        if os.geteuid() != 0:
            raise UsageError(f"fault kinds {', '.join(network)} need root (each process in "
                             "its own network namespace)")
        if args.connect:
            raise UsageError(f"fault kinds {', '.join(network)} need the run's own router "
                             "(without --connect)")
        if args.secure:
            raise UsageError(f"fault kinds {', '.join(network)} do not work with --secure (its "
                             "certificates name 127.0.0.1)")
    for kind in sorted(sched.kinds):
        why = registry.get(kind).probe()
        if why is not None:
            raise UsageError(f"fault kind {kind} {why}; the run is refused, not run without it")
    check_replica_targets(targets, args)
    check_etcd_quorum(sched, args)
    if "router" in targets and args.connect:
        raise UsageError("a fault on the router needs the run's own router (without --connect)")
    return sched


def check_replica_targets(targets: set[str], args) -> None:
    """fusion/leader, fusion/standby and etcd/J only where the run has them; the plain
    fusion not where it has several."""
    replicas = getattr(args, "fusion_replicas", 1) or 1
    named = sorted(t for t in targets if t.startswith("fusion/"))
    if named and replicas < 2:
        raise UsageError(f"target {named[0]} needs --fusion-replicas 2 or more (over --hosts: "
                         "the fusion role on two or more hosts)")
    members = getattr(args, "etcd_members", 1) or 1
    etcd = sorted((t for t in targets if t.startswith("etcd/")), key=lambda t: int(t[5:]))
    if etcd and (replicas < 2 or int(etcd[-1][5:]) > members):
        raise UsageError(f"target {etcd[-1]}: the run has {members if replicas > 1 else 0} "
                         "etcd member(s) (--fusion-replicas 2 or more, --etcd-members 3)")
    if replicas > 1 and "fusion" in targets:
        raise UsageError("with --fusion-replicas, a fault names fusion/leader or "
                         "fusion/standby (who that is is asked of etcd when it applies)")


def check_etcd_quorum(sched, args) -> None:
    """Faults that take most of the etcd's members down for good leave no quorum ever
    again: once the leader's lease runs out, no fusion may publish and the mission stalls.
    Refused, naming the fault (give it a window, or more members)."""
    from swarm.runtime.faults import kinds as registry

    members = getattr(args, "etcd_members", 1) or 1
    gone = []
    for f in sched.faults:
        if f.windowed or not registry.get(f.kind).restarts:
            continue  # a window brings them back; a kind that does not take processes down
        gone += [(f, t) for t in f.targets if t.startswith("etcd/") and t not in
                 {g for _, g in gone}]
        if len(gone) > members // 2:
            f, t = gone[-1]
            raise UsageError(
                f"fault {f.index} ({f.kind}): {t} down for good leaves "
                f"{members - len(gone)} of {members} etcd member(s): no quorum again, so "
                "after the leader's lease no fusion may publish and the mission stalls "
                "(give it until_step or for_s" + (", or --etcd-members 3)" if members == 1
                                                  else ")"))


class RunFaultHost:
    """The ``FaultHost`` of a local run (``swarm.runtime.faults.host``): its children,
    links, supervisor and bus."""

    def __init__(self, mission):
        self.mission = mission
        self.paused_replicas: dict[str, str] = {}  # fusion-leader -> fusion-R it paused

    @property
    def supervisor(self):
        return self.mission.supervisor

    @property
    def lab(self):
        return self.mission.lab

    def event(self, kind: str, text: str, step: int | None = None, **detail) -> None:
        self.mission.event(kind, text, step=step, **detail)

    def resolve(self, target: str, kind: str) -> str:
        """A fault on fusion/leader (fusion/standby) that ``follows_replica``: what it acts
        on is that replica's (``replica_target``) as etcd says when it applies."""
        from swarm.runtime.faults.schedule import REPLICA_TARGETS

        if target not in REPLICA_TARGETS or not self.follows_replica(kind):
            return target
        child = self.mission.replica_set.replica_child(target[7:])
        if not child:
            raise SwarmError(f"{target}: no such replica now (etcd names no leader)")
        return self.replica_target(child)

    @staticmethod
    def follows_replica(kind: str) -> bool:
        """A link fault (a signal asks who leads when it is sent)."""
        from swarm.runtime.faults import kinds as registry

        return registry.get(kind).network

    @staticmethod
    def replica_target(child: str) -> str:
        """The replica's own link (fusion-2 -> fusion/2)."""
        return child.replace("-", "/")

    def etcd_ports(self) -> list[int]:
        return self.mission.replica_set.etcd.client_ports

    def signal_child(self, name: str, sig, expected: bool = False) -> None:
        if name in ("fusion-leader", "fusion-standby"):
            # which replica: asked of etcd when the fault applies; the heal continues that
            # same process (by then another one leads)
            if sig == signal.SIGCONT and name in self.paused_replicas:
                name = self.paused_replicas.pop(name)
            else:
                alias, name = name, self.mission.replica_set.replica_child(name[7:])
                if sig == signal.SIGSTOP:
                    self.paused_replicas[alias] = name
        child = self.mission.launcher.find_last(name)
        if child is None or not child.alive:
            return
        if expected:
            child.expected_exit = True
        child.signal(sig)
        if sig in (signal.SIGKILL, signal.SIGTERM):
            try:
                child.proc.wait(10)
            except Exception:  # it will be reaped by the shutdown
                pass

    def respawn_uav(self, j: int) -> None:
        """The same UAV again (it rejoins where the fusion last saw it)."""
        self.mission.spawn(f"uav-{j}", *self.mission.specs.uav(j))

    def restart_router(self) -> None:
        """The router again, and back only when we and the recorder are reconnected (what we
        say next, the heal and the backfill request, must reach the recorder)."""
        old = self.mission.launcher.find_last("router")
        if old is not None:
            old.expected_exit = True
        self.mission.start_router()
        self.mission.watch.forget("recorder/")
        self.mission.watch.wait_prefix("recorder/", 30.0, self.mission.files.log_path)

    def restart_etcd(self, j: int) -> None:
        self.mission.replica_set.restart_etcd_member(j)

    def spawn_injector(self, fault, uav_id: int):
        child = self.mission.launcher.spawn(
            f"injector-{fault.index}-{uav_id}", "inject", "--run-id", self.mission.run_id,
            "--uav", str(uav_id), "--input", fault.params["input"], "--count",
            str(fault.params["count"]))
        child.expected_exit = True  # it ends by itself; the nemesis checks how
        return child.proc

    def write_clock(self, uav_id: int, offset_s: float) -> None:
        from swarm.kernel.files import write_atomic

        write_atomic(clock_file(self.mission.files.out, self.mission.run_id, uav_id),
                     f"{offset_s!r}\n")

    def wait_token(self, role_id: str, present: bool, timeout: float) -> bool:
        """Until ``role_id``'s token is there (or gone), supervising meanwhile."""
        watch = self.mission.watch
        end = time.monotonic() + timeout

        def there() -> bool:  # "recorder/": any recorder's token
            if role_id.endswith("/"):
                return any(a.startswith(role_id) for a in watch.alive)
            return role_id in watch.alive

        while there() != present:
            if time.monotonic() > end:
                self.event("fault-wait", f"{role_id} still {'down' if present else 'up'} after "
                                         f"{timeout:g} s; going on", target=role_id)
                return False
            self.supervisor.tend()
            watch.pump(0.05)
        return True

    def resume(self, step: int, excused=()) -> None:
        alive = sorted(int(a[4:]) for a in self.mission.watch.alive
                       if a.startswith("uav/") and a[4:].isdigit())
        self.mission.control("resume", step, members=alive, excused=list(excused))

    def fusion_back(self, timeout: float) -> None:
        """A fusion put a message and was killed before it left (in Zenoh's queue): only its
        journal has it, which its next life answers for, and nobody asked that life before it
        exited (seen under load: "data lost: 1 message(s) ... (fusion 1)"). So once the
        supervisor restarted it and its token is back (its queryables declared before it),
        the recorder is asked to backfill."""
        sup, watch = self.supervisor, self.mission.watch
        end = time.monotonic() + timeout
        while "fusion" in sup.planned:  # not yet reaped and restarted
            if time.monotonic() > end:
                return
            sup.tend()
            watch.pump(0.05)
        watch.forget("fusion/")  # (the old life's token: the new one comes later, if at all)
        if self.wait_token("fusion/", True, max(end - time.monotonic(), 1.0)):
            self.backfill()

    def backfill(self, wait: bool = True) -> None:
        if self.mission.args.realtime or not wait:  # the schedule's clock does not wait
            self.mission.control("backfill", 0)
        else:  # between two steps: done before the fusion goes on
            self.mission.ending.request_backfill()

    def uav_ids(self, target: str) -> list[int]:
        return [int(target[4:])] if target.startswith("uav/") else []

    def sync_recorder(self, timeout: float = 10.0) -> bool:
        """Have the recorder write what it has so far to disk (its answer says it did)."""
        from swarm.runtime.watch import recorder_status

        return recorder_status(self.mission.session, self.mission.keys.recorder_sync,
                               timeout) is not None

    # -- a cluster's (``cluster_faults.ClusterFaultHost``): the schedule of a local run has no
    # host targets, so these are never asked here ---------------------------------------------
    @staticmethod
    def no_hosts(host: str):
        raise SwarmError(f"host/{host}: a local run has no hosts (swarm run --hosts)")

    def children_on(self, host: str) -> list[str]:
        self.no_hosts(host)

    def crash_host(self, host: str, rebooted: bool) -> list[tuple[str, bool]]:
        self.no_hosts(host)

    def reboot_host(self, host: str) -> list[tuple[str, bool]]:
        self.no_hosts(host)

    def cut_host(self, host: str, peers: list[str], mode: str) -> list[tuple[str, bool]]:
        self.no_hosts(host)

    def heal_host(self, host: str) -> list[tuple[str, bool]]:
        self.no_hosts(host)

    def lossy_host(self, host: str, percent: float, peers=()) -> None:
        self.no_hosts(host)

    def heal_loss(self, host: str) -> None:
        self.no_hosts(host)

    def shape_host(self, host: str, qdisc: list[str]) -> None:
        self.no_hosts(host)

    def unshape_host(self, host: str) -> None:
        self.no_hosts(host)


def prepare(mission) -> None:
    """The guardian first (it heals if we die from here on), then the namespaces (and relays)
    of the link faults, then the nemesis: set on ``mission`` as each exists, so that its
    shutdown undoes what was made even when a later one fails."""
    from swarm.runtime.faults import guardian
    from swarm.runtime.faults import kinds as registry
    from swarm.runtime.faults.nemesis import Nemesis
    from swarm.runtime.faults.netns import Lab

    schedule = mission.schedule
    prefix = namespace_prefix(mission.run_id) if any(f.network for f in schedule.faults) else ""
    mission.guardian = guardian.start(prefix)
    if prefix:
        fusions = ["fusion"] if mission.replicas < 2 else [
            f"fusion-{r}" for r in range(1, mission.replicas + 1)]
        uavs = [f"uav-{j}" for j in range(1, mission.sc.uavs.count + 1)]
        names = ["recorder", *fusions, *uavs]
        relayed = any(registry.get(k).relayed for k in schedule.kinds)
        mission.lab = Lab(prefix, names, seed=zlib.crc32(mission.run_id.encode()),
                          relayed=relayed).create()
    if schedule.any_kind("needs_clock_file"):
        clock_dir(mission.files.out, mission.run_id).mkdir(exist_ok=True)
    mission.nemesis = Nemesis(schedule, RunFaultHost(mission), mission.args.realtime)


def reproducibility_note(schedule, realtime: bool) -> str | None:
    """What a run of ``schedule`` says when the same seed may give another history."""
    from swarm.runtime.faults import kinds as registry

    timing = sorted(k for k in schedule.kinds if not registry.get(k).reproducible)
    if not (timing or realtime):
        return None
    why = ("a real-time run's history depends on its clocks" if realtime else
           f"{', '.join(timing)} depend{'s' if len(timing) == 1 else ''} on packet timing "
           f"({', '.join(reproducible_message_kinds())}: the reproducible kinds)")
    return f"note: this schedule is not reproducible step for step: {why}"


def reproducible_message_kinds() -> list[str]:
    """The kinds that act on messages by identity, not on packets: the same seed, the same
    history (what a schedule of packet-level kinds can use instead)."""
    from swarm.runtime.faults import kinds as registry

    return registry.kinds_where(lambda k: k.scope == "message" and k.reproducible)


def clock_file(out: Path, run_id: str, uav_id: int) -> Path:
    return clock_dir(out, run_id) / f"uav-{uav_id}.offset"


def clock_dir(out: Path, run_id: str) -> Path:
    return out / f".{run_id}.clock"


def check_schedule_done(nemesis) -> None:
    """After the mission: every fault applied, every window healed."""
    missing = [f for f in nemesis.schedule.faults if f.index not in nemesis.applied]
    if missing:
        f = missing[0]
        raise SwarmError(f"fault {f.index} ({f.describe()}) was never applied: the mission "
                         "ended first")


def namespace_prefix(run_id: str) -> str:
    """The names of a run's namespaces: from its run id, unless another run of the same id
    (a second chaos session) holds them now; then salted with this process's id."""
    from swarm.runtime.faults.netns import leftovers

    prefix = f"sw{zlib.crc32(run_id.encode()) % 16**6:06x}"
    if leftovers(prefix):
        prefix = f"sw{zlib.crc32(f'{run_id}:{os.getpid()}'.encode()) % 16**6:06x}"
    return prefix
