"""A cluster file (``swarm run --hosts cluster.toml``): the machines of a swarm, how the
controller reaches each over SSH, and which services each runs. Pure: parsing and
validation, no processes.

```toml
[ssh]                                # optional: what every ssh call gets
options = ["-i", "~/.ssh/swarm"]     # extra ssh(1) arguments
swarm = "swarm"                      # the command that runs the project on a host
workdir = "/tmp/swarm"               # where a host keeps a run's files (scenario, recording)
port = 7447                          # the port of every host's router (etcd: port+1, +2)

[bus]                                # optional
secure = true                        # TLS, a certificate per process, access control

[exec]                               # optional: other people's programs (the stdio protocol)
uav = "node /opt/mine/uav.js"        # every UAV ("uav/3" = ...: one of them), or fusion = ...

[[host]]
name = "a"                           # [a-z][a-z0-9-]*, unique
ssh = "root@198.18.5.1"              # the ssh destination; "local": this machine, no ssh
address = "198.18.5.1"               # where the other hosts reach this host's services
roles = ["router", "recorder", "fusion", "uav/1", "uav/2"]
```

Roles: ``router``, ``recorder`` (one in the cluster), ``fusion`` (on one host, or on
several: fusion replicas, one per host, elected through etcd), ``etcd`` (with replicas: one
etcd member per host that has the role, 1, 3 or 5 of them), ``uav/J`` (the swarm's UAVs are
those the roles name: 1..N, each once). Every error is one line naming the file, the host
and the key.
"""

from __future__ import annotations

import ipaddress
import re
import shlex
from dataclasses import dataclass, field

from swarm.kernel import toml_files
from swarm.kernel.errors import UsageError
from swarm.kernel.filekeys import FileKey

NAME = re.compile(r"[a-z][a-z0-9-]{0,30}\Z")
SSH_KEYS = {  # [ssh]: what every ssh call gets
    "options": FileKey("list of strings", "extra ssh(1) arguments", []),
    "swarm": FileKey("string", "the command that runs the project on a host", "swarm"),
    "workdir": FileKey("string", "an absolute path: where a host keeps a run's files "
                                 "(scenario, recording)", "/tmp/swarm"),
    "port": FileKey("integer", "every host's router port (etcd: port + 1, + 2)", 7447,
                    lo=1, hi=65533),
}
BUS_KEYS = {  # [bus]: the links between the run's processes
    "secure": FileKey("boolean", "TLS on every link, a certificate per process, access "
                                 "control (as --secure)", False),
}
HOST_KEYS = {  # [[host]], one table per machine
    "name": FileKey("string", "[a-z][a-z0-9-]*, at most 31 characters, unique"),
    "ssh": FileKey("string", "the ssh destination (user@host); \"local\": this machine, no "
                             "ssh"),
    "address": FileKey("string", "an address or a name: where the other hosts reach this "
                                 "host's services"),
    "roles": FileKey("list of strings", "router, recorder (one in the cluster), fusion (one "
                                        "host, or several: replicas elected through etcd), "
                                        "etcd (1, 3 or 5 hosts, with replicas), uav/J"),
}
SINGLE_ROLES = ("recorder",)
SERVICE_ROLES = ("router", "recorder", "fusion", "etcd")
ETCD_MEMBERS = (1, 3, 5)  # odd: a majority survives (n - 1) / 2 members down
LOCAL = "local"


@dataclass(frozen=True)
class Host:
    name: str
    ssh: str  # the ssh destination, or "local"
    address: str
    roles: tuple[str, ...]

    @property
    def local(self) -> bool:
        return self.ssh == LOCAL

    @property
    def uavs(self) -> list[int]:
        return [int(r[4:]) for r in self.roles if r.startswith("uav/")]

    @property
    def router(self) -> bool:
        return "router" in self.roles


@dataclass(frozen=True)
class Cluster:
    hosts: tuple[Host, ...]
    ssh_options: tuple[str, ...] = ()
    swarm: tuple[str, ...] = ("swarm",)
    workdir: str = "/tmp/swarm"
    port: int = 7447
    source: str = "cluster"
    secure: bool = False  # TLS links, certificates, access control ([bus] secure)
    programs: dict = field(default_factory=dict, compare=False)  # [exec]: uav, fusion, uav/J
    names: dict = field(default_factory=dict, compare=False)  # name -> Host

    def __post_init__(self):
        self.names.update({h.name: h for h in self.hosts})

    def host(self, name: str) -> Host:
        return self.names[name]

    def host_of(self, role: str) -> Host:
        """The (first) host that runs ``role`` (``uav/J``, ``recorder``, ``fusion``)."""
        for h in self.hosts:
            if role in h.roles:
                return h
        raise KeyError(role)

    @property
    def uav_ids(self) -> list[int]:
        return sorted(j for h in self.hosts for j in h.uavs)

    @property
    def routers(self) -> list[Host]:
        return [h for h in self.hosts if h.router]

    @property
    def fusion_hosts(self) -> list[Host]:
        """Where the fusion runs: replica R on the R-th of these (one: no replicas)."""
        return [h for h in self.hosts if "fusion" in h.roles]

    @property
    def etcd_hosts(self) -> list[Host]:
        """Where etcd member J runs: the J-th of these."""
        return [h for h in self.hosts if "etcd" in h.roles]

    @property
    def etcd_ports(self) -> tuple[int, int]:
        """An etcd member's client and peer ports (next to the router's)."""
        return self.port + 1, self.port + 2

    def endpoint(self, h: Host) -> str:
        return f"{'tls' if self.secure else 'tcp'}/{h.address}:{self.port}"

    def connect_for(self, h: Host) -> list[str]:
        """A service's endpoints on host ``h``: its own router first, then the others (it
        carries on through another when its own dies)."""
        own = [self.endpoint(h)] if h.router else []
        return own + [self.endpoint(r) for r in self.routers if r is not h]

    def run_dir(self, run_id: str, host: str) -> str:
        """Where ``host`` keeps the run's files (one directory per host, also when hosts
        share a file system, as a lab's namespaces do)."""
        return f"{self.workdir.rstrip('/')}/{run_id}/{host}"


def _fail(source: str, where: str, what: str):
    raise UsageError(f"{source}: {where}: {what}")


def _strings(v, source: str, where: str) -> tuple[str, ...]:
    if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
        _fail(source, where, "must be a list of strings")
    return tuple(v)


def _roles(raw, source: str, where: str) -> tuple[str, ...]:
    roles = _strings(raw, source, f"{where}: roles")
    for r in roles:
        if r in SERVICE_ROLES:
            continue
        if r.startswith("uav/") and r[4:].isdigit() and int(r[4:]) >= 1 and r[4] != "0":
            continue
        _fail(source, f"{where}: roles", f"{r!r} is not router, recorder, fusion, etcd or uav/J")
    if len(set(roles)) != len(roles):
        _fail(source, f"{where}: roles", "names a role twice")
    return roles


def _host(e, i: int, source: str) -> Host:
    where = f"host {i}"
    if not isinstance(e, dict):
        _fail(source, where, "must be a table ([[host]])")
    if set(e) - set(HOST_KEYS):
        _fail(source, where, f"unknown key {sorted(set(e) - set(HOST_KEYS))[0]!r} (a host has "
                             f"{', '.join(sorted(HOST_KEYS))})")
    for key in (k for k, declared in HOST_KEYS.items() if declared.required):
        if key not in e:
            _fail(source, where, f"{key} is missing")
    name = e["name"]
    if not isinstance(name, str) or not NAME.match(name):
        _fail(source, f"{where}: name", f"{name!r} is not [a-z][a-z0-9-]* (at most 31)")
    where = f"host {name!r}"
    if not isinstance(e["ssh"], str) or not e["ssh"] or e["ssh"].startswith("-"):
        _fail(source, f"{where}: ssh", "must be an ssh destination (user@host) or \"local\"")
    try:
        address = str(ipaddress.ip_address(e["address"]))
    except (ValueError, TypeError):
        if not isinstance(e["address"], str) or not re.fullmatch(r"[A-Za-z0-9.-]+",
                                                                 e["address"]):
            _fail(source, f"{where}: address", f"{e['address']!r} is not an address or a name")
        address = e["address"]
    return Host(name, e["ssh"], address, _roles(e["roles"], source, where))


def parse(data: dict, source: str = "cluster") -> Cluster:
    if not isinstance(data, dict):
        raise UsageError(f"{source}: not a cluster file")
    extra = set(data) - {"ssh", "bus", "exec", "host"}
    if extra:
        raise UsageError(f"{source}: unknown key {sorted(extra)[0]!r} (a cluster file has "
                         "[ssh], [bus], [exec] and [[host]] tables)")
    programs = data.get("exec", {})
    if not isinstance(programs, dict) or not all(
            isinstance(k, str) and isinstance(v, str) and (
                k in ("uav", "fusion") or (k.startswith("uav/") and k[4:].isdigit()))
            for k, v in programs.items()):
        _fail(source, "exec", "must map uav, fusion or \"uav/J\" to a command line")
    bus = data.get("bus", {})
    if not isinstance(bus, dict):
        _fail(source, "bus", "must be a table")
    if set(bus) - set(BUS_KEYS):
        _fail(source, "bus", f"unknown key {sorted(set(bus) - set(BUS_KEYS))[0]!r} (it has "
                             f"{', '.join(sorted(BUS_KEYS))})")
    secure = bus.get("secure", BUS_KEYS["secure"].default)
    if not isinstance(secure, bool):
        _fail(source, "bus: secure", f"must be true or false, got {secure!r}")
    ssh = data.get("ssh", {})
    if not isinstance(ssh, dict):
        _fail(source, "ssh", "must be a table")
    if set(ssh) - set(SSH_KEYS):
        _fail(source, "ssh", f"unknown key {sorted(set(ssh) - set(SSH_KEYS))[0]!r} (it has "
                             f"{', '.join(sorted(SSH_KEYS))})")
    options = _strings(ssh.get("options", SSH_KEYS["options"].default), source, "ssh: options")
    swarm = ssh.get("swarm", SSH_KEYS["swarm"].default)
    if not isinstance(swarm, str) or not shlex.split(swarm):
        _fail(source, "ssh: swarm", "must be a command, e.g. \"swarm\" or \"/opt/venv/bin/swarm\"")
    workdir = ssh.get("workdir", SSH_KEYS["workdir"].default)
    if not isinstance(workdir, str) or not workdir.startswith("/") or "'" in workdir:
        _fail(source, "ssh: workdir", "must be an absolute path")
    port, declared = ssh.get("port", SSH_KEYS["port"].default), SSH_KEYS["port"]
    if isinstance(port, bool) or not isinstance(port, int) or \
            not declared.lo <= port <= declared.hi:
        _fail(source, "ssh: port", f"must be a port number, got {port!r}")
    entries = data.get("host", [])
    if not isinstance(entries, list) or not entries:
        raise UsageError(f"{source}: no [[host]] table: a cluster needs at least one host")
    hosts = [_host(e, i, source) for i, e in enumerate(entries, 1)]
    _check_whole(hosts, source)
    return Cluster(tuple(hosts), options, tuple(shlex.split(swarm)), workdir, port, source,
                   secure, dict(programs))


def _check_whole(hosts: list[Host], source: str) -> None:
    seen: dict[str, str] = {}
    for h in hosts:
        if h.name in seen:
            _fail(source, f"host {h.name!r}", "name is used by another host")
        seen[h.name] = h.name
    for key in ("address", "ssh"):
        values = [getattr(h, key) for h in hosts if getattr(h, key) != LOCAL]
        dup = next((v for v in values if values.count(v) > 1), None)
        if dup is not None:
            _fail(source, f"{key} {dup!r}", "is given to two hosts")
    owner: dict[str, str] = {}
    for h in hosts:
        for r in h.roles:
            if r not in ("router", "fusion", "etcd") and r in owner:
                _fail(source, f"host {h.name!r}: roles", f"{r} is already on host {owner[r]!r}")
            owner[r] = h.name
    for role in ("router", "fusion", *SINGLE_ROLES):
        if role not in owner:
            raise UsageError(f"{source}: no host has the {role} role")
    fusions = sum("fusion" in h.roles for h in hosts)
    etcds = sum("etcd" in h.roles for h in hosts)
    if fusions > 1 and etcds not in ETCD_MEMBERS:
        raise UsageError(f"{source}: {fusions} hosts run a fusion replica: their leader is "
                         f"elected through etcd, so 1, 3 or 5 hosts need the etcd role "
                         f"({etcds} have it)")
    if fusions == 1 and etcds:
        raise UsageError(f"{source}: etcd roles elect a leader among fusion replicas: give "
                         "the fusion role to two or more hosts, or drop the etcd roles")
    ids = sorted(int(r[4:]) for r in owner if r.startswith("uav/"))
    if not ids:
        raise UsageError(f"{source}: no host has a uav/J role")
    if ids != list(range(1, len(ids) + 1)):
        missing = min(set(range(1, max(ids) + 1)) - set(ids))
        raise UsageError(f"{source}: the UAVs must be uav/1..uav/{len(ids)}: uav/{missing} is "
                         "on no host")


def load(path) -> Cluster:
    text = toml_files.read_text(path, "cluster file", UsageError)
    return parse(toml_files.parse(text, str(path), UsageError), source=str(path))
