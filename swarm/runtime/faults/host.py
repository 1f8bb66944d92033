"""The interface a fault kind acts through: what a run offers its nemesis.

A local run implements it over its own children (``swarm.runtime.fault_setup.RunFaultHost``);
a run over several hosts over SSH (``swarm.runtime.cluster_faults.ClusterFaultHost``). Both
implement every method here (a local run refuses the host ones: it has no host targets).
Kinds use nothing else of the run (``tests/fault/test_kind_names.py`` checks both).
"""

from __future__ import annotations

from typing import Protocol


class FaultHost(Protocol):
    supervisor: object  # swarm.runtime.supervisor.Supervisor: hold/release/expect_restart/tend
    lab: object  # swarm.runtime.faults.netns.Lab, or None without link faults

    def event(self, kind: str, text: str, step: int | None = None, **detail) -> None:
        """Publish (and journal) a launcher event on the run's event key, at ``step``
        (default: the last step the fusion published)."""

    def signal_child(self, name: str, sig, expected: bool = False) -> None:
        """Send ``sig`` to child ``name``'s process group (``expected``: its exit is no
        failure); SIGKILL and SIGTERM wait for it to end."""

    def respawn_uav(self, j: int) -> None:
        """Start UAV ``j`` again (it rejoins where the fusion last saw it)."""

    def restart_router(self) -> None:
        """Start the run's router again on its endpoints."""

    def restart_etcd(self, j: int) -> None:
        """Start member ``j`` of the replicas' etcd again (it rejoins with its data)."""

    def spawn_injector(self, fault, uav_id: int):
        """Start ``swarm inject`` for ``fault`` on UAV ``uav_id``'s keys; its Popen."""

    def write_clock(self, uav_id: int, offset_s: float) -> None:
        """Set UAV ``uav_id``'s clock offset."""

    def wait_token(self, role_id: str, present: bool, timeout: float) -> bool:
        """Until ``role_id``'s liveliness token is there (or gone); False after ``timeout``."""

    def resume(self, step: int, excused=()) -> None:
        """Let the fusion go on past the barrier before ``step``, telling it the members it
        must see first and those (``excused``) whose samples it must not wait for."""

    def fusion_back(self, timeout: float) -> None:
        """Wait until a fusion killed by a fault is restarted and up again, then have the
        recorder take what that fusion journaled and never got onto the wire."""
        ...

    def backfill(self, wait: bool = True) -> None:
        """Ask the recorder to record what it missed from everyone's journals (``wait``: in
        lockstep, until it says it has done so)."""

    def sync_recorder(self, timeout: float = 10.0) -> bool:
        """Have the recorder write everything it received so far to disk; False when it did
        not answer in time."""

    def etcd_ports(self) -> list[int]:
        """The client ports of the replicas' etcd members (a process's partition from etcd
        alone, ``peers = ["etcd"]``, blocks them)."""

    def uav_ids(self, target: str) -> list[int]:
        """The UAVs a target holds (``uav/J``: J; ``host/NAME``: those on the host)."""

    def resolve(self, target: str, kind: str) -> str:
        """What a fault of ``kind`` on ``target`` acts on now: the target itself, or (over a
        cluster, a machine fault on fusion/leader or fusion/standby) that replica's host."""

    # -- a run over a cluster (``swarm run --hosts``); a local run has no host targets ------
    def children_on(self, host: str) -> list[str]:
        """The run's child names on ``host`` (its router included)."""

    def crash_host(self, host: str, rebooted: bool) -> list[tuple[str, bool]]:
        """SIGKILL every swarm process on ``host`` with one command run there; ``rebooted``:
        it comes back when the window ends (its core services are held down until then)."""

    def reboot_host(self, host: str) -> list[tuple[str, bool]]:
        """Start ``host``'s router and services again."""

    def cut_host(self, host: str, peers: list[str], mode: str) -> list[tuple[str, bool]]:
        """Cut ``host`` from ``peers`` (default: every other host), both ways, with iptables
        on the hosts involved (``mode`` hard: refused, silent: dropped)."""

    def heal_host(self, host: str) -> list[tuple[str, bool]]:
        """Undo every cut involving ``host``, verified on each host."""

    def lossy_host(self, host: str, percent: float, peers=()) -> None:
        """Drop a random ``percent`` of ``host``'s traffic with ``peers`` (default: every
        other host)."""

    def heal_loss(self, host: str) -> None:
        """Undo ``lossy_host``, verified on the host."""

    def shape_host(self, host: str, qdisc: list[str]) -> None:
        """A qdisc (``tbf ...``, ``netem ...``) on the host's egress to the other hosts."""

    def unshape_host(self, host: str) -> None:
        """Undo ``shape_host``, verified on the host."""
