"""A mission over a cluster (``swarm run --hosts cluster.toml``): the same steps as a local
``Mission``, with every service started on its host over SSH.

This machine is the controller, as in Jepsen: it checks every host first (reachable, the
``swarm`` command there, the same version), ships the scenario (and schedule) to each host's
run directory, starts a router on every ``router`` host (a mesh: each connects to all the
others), then the recorder, the UAVs and the fusion on their hosts, each under ``swarm keep``
over one ssh session, connected to its own host's router first and to the others after it.
Its own session joins the fusion's host router first. At the end the recording's pieces are
copied back to ``--out`` and every host is cleaned (processes, iptables rules, the run
directory); if the controller dies, the keepers stop their services when their sessions
close and the guardian cleans the hosts.
"""

from __future__ import annotations

import shlex
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from swarm.kernel.errors import SwarmError, UsageError
from swarm.runtime import host_commands
from swarm.runtime.faults.schedule import REPLICA_TARGETS
from swarm.runtime.mission import Mission, keeps_journal
from swarm.runtime.run_specs import programs_of
from swarm.runtime.remote import HostError, Remote, remote_for

ROUTER_LEASE_S = 3.0  # a silent link between hosts is closed after this (Zenoh's default: 10)


class HostsMission(Mission):
    def __init__(self, args, scenario, progress, viewer=None):
        self.cluster = args.cluster
        if args.connect:
            raise UsageError("--hosts starts its own routers: it takes no --connect")
        super().__init__(args, scenario, progress, viewer)
        self.credentials = None  # --secure: swarm.runtime.cluster_security
        if self.cluster.programs:  # the cluster file's [exec], under the flags
            self.programs = programs_of(args, scenario, self.replicas, self.cluster.programs)
        c = self.cluster
        self.remotes = {h.name: remote_for(h.name, h.ssh, c.ssh_options, c.swarm)
                        for h in c.hosts}
        self.dirs = {h.name: c.run_dir(self.run_id, h.name) for h in c.hosts}
        self.recorder_host = c.host_of("recorder")
        # a service runs in its host's run directory: the paths it is given are relative
        self.remote_paths = {str(self.scen_path): "scenario.toml"}
        if args.faults:
            self.remote_paths[str(args.faults)] = "faults.toml"
            self.check_schedule()
        self.claimed: set[str] = set()  # hosts whose run directory is ours to clean

    def check_schedule(self) -> None:
        """Every fault one a cluster run can have, as its kind declares: refused naming the
        entry."""
        for f in self.schedule.faults:
            why = self.cluster_problem(f)
            if why:
                raise UsageError(f"{self.args.faults}: fault {f.index} ({f.kind}): {why}")

    def cluster_problem(self, f) -> str | None:
        """Why fault ``f`` cannot be over this cluster (None: it can)."""
        from swarm.runtime.faults import kinds as registry

        kind = registry.get(f.kind)
        if not kind.cluster:
            return (f"not over --hosts yet (a cluster run takes "
                    f"{', '.join(registry.kinds_with('cluster'))})")
        if "router" in f.targets:
            return "target 'router': a cluster has a router per host (crash or partition " \
                   "host/NAME)"
        if kind.on_hosts and not all(t.startswith("host/") or t in REPLICA_TARGETS
                                     for t in f.targets):
            return (f"over --hosts a {f.kind} acts on hosts (target host/NAME, or "
                    "fusion/leader or fusion/standby: that replica's host)")
        if "etcd" in (f.params.get("peers") or []):
            return ("over --hosts the peers are hosts: cut the leader's host from the etcd "
                    "hosts with peers = [\"host/NAME\", ...]")
        for t in f.targets:
            h = self.cluster.host(t[5:]) if t.startswith("host/") else None
            if kind.downs_host and h is not None and "fusion" in h.roles and \
                    f.for_s is None and self.replicas < 2:
                return (f"host {h.name} runs the fusion, which drives the steps: give the "
                        "window in seconds (for_s)")
            if kind.downs_host and h is not None and not f.windowed and "recorder" in h.roles:
                return (f"host {h.name} runs the recorder: a {f.kind} without a window would "
                        "record nothing after it")
        return None

    def remote_args(self, args: list[str]) -> list[str]:
        return [self.remote_paths.get(a, a) for a in args]

    def placement(self, name: str):
        c = self.cluster
        if name.startswith("router@"):
            return c.host(name[7:])
        if name.startswith("uav-"):
            return c.host_of(f"uav/{name[4:]}")
        if name.startswith("fusion-"):  # replica R on the R-th fusion host
            return c.fusion_hosts[int(name[7:]) - 1]
        if name.startswith("etcd-"):
            return c.etcd_hosts[int(name[5:]) - 1]
        return c.host_of(name)

    # -- before anything starts -------------------------------------------------------------
    def write_run_files(self) -> None:
        from swarm.kernel.scenario import to_toml
        from swarm.runtime.launcher import Launcher

        self.check_hosts()
        self.scen_path.write_text(to_toml(self.sc))
        self.log_path.write_text("")
        self.endpoints = self.cluster.connect_for(self.cluster.host_of("fusion"))
        self.launcher = Launcher(self.run_id, self.scen_path, self.log_path, self.endpoints,
                                 None)
        files = {self.remote_paths[str(self.scen_path)]: self.scen_path.read_bytes()}
        if self.args.faults:
            files[self.remote_paths[str(self.args.faults)]] = Path(self.args.faults).read_bytes()
        self.start_guardian()  # (from here a dead controller's hosts are cleaned)
        self.specs = self.make_specs(self.write_remote_spec)
        self.on_hosts(lambda r: [r.put(data, f"{self.dirs[r.name]}/{name}")
                                 for name, data in files.items()])
        if self.args.secure:
            self.make_credentials()

    def write_remote_spec(self, name: str, data: bytes) -> str:
        """A spec into the run's directory of the host that runs ``name`` (the service runs
        there: the path it is given is relative)."""
        h = self.placement(name)
        self.remotes[h.name].put(data, f"{self.dirs[h.name]}/specs/{name}.json")
        return f"specs/{name}.json"

    def make_credentials(self) -> None:
        """--secure: the run's certificates made here, each host sent its own over ssh, and
        every process started with its own configuration."""
        from swarm.runtime.cluster_security import ClusterCredentials

        self.credentials = ClusterCredentials(
            self.cluster, self.run_id, self.dirs, self.out / "certs" / self.run_id,
            self.replicas, injector=self.schedule is not None and
            self.schedule.any_kind("needs_injector")).make()
        self.on_hosts(self.credentials.ship)
        self.launcher.configs = self.credentials.configs
        self.own_config = self.credentials.configs["launcher"]

    def check_hosts(self) -> None:
        """Every host reachable, with the swarm command, at this version, and without a run
        of this id: refused (exit 2) naming the host and the cause (and, for a host that does
        not answer, the step it hung in), nothing started; all within one deadline
        (``swarm.runtime.preflight``). Then what runs whose controller died left on the
        hosts is brought back and removed, and said."""
        from swarm import __version__
        from swarm.runtime import preflight

        from swarm.runtime.faults import kinds as registry

        netem = {t[5:] for f in (self.schedule.faults if self.schedule else ())
                 if registry.get(f.kind).needs_netem for t in f.targets}
        found: dict[str, preflight.HostCheck] = {}

        def check(r: Remote) -> None:
            found[r.name] = preflight.check_host(
                r, shlex.join(r.swarm), f"swarm {__version__}", self.dirs[r.name],
                self.cluster.workdir, self.args.overwrite,
                "etcd" in self.cluster.host(r.name).roles,
                host_commands.NETEM_PROBE if r.name in netem else None,
                timeout=preflight.PREFLIGHT_S)
            self.claimed.add(r.name)

        self.on_hosts(check)
        for name, f in sorted(found.items()):
            for directory in f.stale:
                try:
                    said = preflight.salvage(self.remotes[name], directory, self.out)
                except (HostError, UsageError) as exc:
                    said = [f"could not clean {directory}: {exc}"]
                for line in said:
                    print(f"host {name}: {line}", file=self.human, flush=True)

    def on_hosts(self, action) -> list:
        """``action(remote)`` on every host at once; the first failure is raised."""
        with ThreadPoolExecutor(max_workers=max(1, len(self.remotes))) as pool:
            return list(pool.map(action, self.remotes.values()))

    def start_guardian(self) -> None:
        """Cleans every host if this controller dies without doing it (processes and
        rules; the files stay: the recording may be all that is left of the run)."""
        from swarm.runtime.faults import guardian

        self.guardian = guardian.start("", [
            r.shell_argv(host_commands.cleanup(self.run_id, self.dirs[r.name], False))
            for r in self.remotes.values()])

    # -- processes --------------------------------------------------------------------------
    def spawn(self, name: str, *args: str):
        from swarm.kernel.journal import JOURNAL_ENV

        h = self.placement(name)
        from agents.clock import CLOCK_FILE_ENV

        env = {JOURNAL_ENV: f"journals/{name}.jsonl"} if keeps_journal(name) else {}
        if name.startswith("uav-") and self.schedule is not None and \
                self.schedule.any_kind("needs_clock_file"):
            env[CLOCK_FILE_ENV] = f"clock/uav-{name[4:]}.offset"
        connect = None if name.startswith(("router@", "etcd-")) else \
            self.cluster.connect_for(h)
        return self.launcher.spawn(name, *self.remote_args(list(args)),
                                   remote=self.remotes[h.name], connect=connect, env=env,
                                   zenoh_args=False, cwd=self.dirs[h.name],
                                   pidfile=f"{self.dirs[h.name]}/pids/{name}.pid")

    def start_router(self) -> None:
        for h in self.cluster.routers:
            self.spawn_router(h)
        for h in self.cluster.routers:
            self.wait_router(h)

    def start_router_on(self, h) -> None:
        self.spawn_router(h)
        self.wait_router(h)

    def spawn_router(self, h) -> None:
        c = self.cluster
        others = [c.endpoint(r) for r in c.routers if r is not h]
        self.spawn(f"router@{h.name}", "router", "--listen", c.endpoint(h), "--lease-s",
                   str(ROUTER_LEASE_S), *(["--log-denials"] if self.args.secure else []),
                   *[a for ep in others for a in ("--connect", ep)])

    def wait_router(self, h) -> None:
        from swarm.runtime.launcher import wait_port

        wait_port(h.address, self.cluster.port, 30.0, self.launcher.find_last(f"router@{h.name}"))

    def make_replica_set(self):
        """The replicas over the cluster's etcd members (``HostsEtcd``)."""
        return self.replica_set_over(HostsEtcd(self.cluster, self.credentials, self.dirs,
                                               self.run_id, self.spawn, self.placement))

    def start_recorder(self, path: Path, backfill: bool = False) -> None:
        self.remote_paths[str(path)] = path.name
        super().start_recorder(path, backfill)

    def service_path(self, path: Path) -> str:
        """In the run's directory of the service's host (relative: it runs there)."""
        return self.remote_paths.get(str(path), str(path))

    # -- the end ----------------------------------------------------------------------------
    def collect(self) -> None:
        """Every piece back from the recorder's host, then every host cleaned. A piece that
        cannot be copied fails the run naming it (the host keeps it)."""
        failed = []
        remote = self.remotes[self.recorder_host.name]
        for piece in self.pieces:
            path = f"{self.dirs[remote.name]}/{self.remote_paths[str(piece)]}"
            try:  # a piece never made (stopped first) is not there: the verdict counts it
                remote.get(path, piece)
            except (HostError, UsageError) as exc:
                failed.append(str(exc))
        self.clean_hosts(remove_files=not failed)
        if self.credentials is not None:
            self.credentials.remove_local()
        if failed:
            raise SwarmError(f"recording not copied back: {failed[0]} (it stays on host "
                             f"{self.recorder_host.name} in {self.dirs[remote.name]})")

    def clean_hosts(self, remove_files: bool) -> None:
        """Every host this run claimed: its processes, rules and (``remove_files``) files."""
        def clean(r: Remote) -> None:
            if r.name not in self.claimed:
                return  # never ours (a refused run must not touch another run's files)
            try:
                r.shell(host_commands.cleanup(self.run_id, self.dirs[r.name], remove_files),
                        timeout=30)
                self.claimed.discard(r.name)
            except (HostError, UsageError):
                pass  # an unreachable host: the guardian tries too

        self.on_hosts(clean)

    def prepare_faults(self) -> None:
        from swarm.runtime.cluster_faults import ClusterFaultHost
        from swarm.runtime.faults.nemesis import Nemesis

        self.nemesis = Nemesis(self.schedule, ClusterFaultHost(self), self.args.realtime)


class HostsEtcd:
    """A cluster's etcd (``swarm.runtime.replicas.EtcdLayout``): a member on every host with
    the etcd role, at its address (its data in the run directory there; etcd/J is the J-th),
    each under the keeper like every service; TLS when the run is secure."""

    wait_s = 30.0  # (over ssh)

    def __init__(self, cluster, credentials, dirs: dict, run_id: str, spawn, placement):
        self.c, self.credentials, self.dirs, self.run_id = cluster, credentials, dirs, run_id
        self.spawn, self.placement = spawn, placement

    def cluster(self):
        from dataclasses import astuple

        from swarm.runtime.etcd import Cluster, Member

        c, creds = self.c, self.credentials
        return Cluster(None, members=[
            Member(f"{self.dirs[h.name]}/etcd", f"e{j}", h.address, c.etcd_ports,
                   tls=astuple(creds.etcd_member_tls(j)) if creds else None,
                   client_tls=self.tls_here())
            for j, h in enumerate(c.etcd_hosts, 1)], token=self.run_id[:60])

    def spawn_member(self, j: int, member) -> None:
        member.proc = self.spawn(f"etcd-{j}", "etcd", "--", *member.args()).proc

    def url(self, etcd, r: int) -> str:
        return etcd.url

    def client_tls(self, r: int):
        from dataclasses import astuple

        if self.credentials is None:
            return None
        return astuple(self.credentials.etcd_client_tls(f"fusion-{r}",
                                                        self.placement(f"fusion-{r}")))

    def tls_here(self):
        from dataclasses import astuple

        return None if self.credentials is None else astuple(
            self.credentials.etcd_client_tls("launcher"))
