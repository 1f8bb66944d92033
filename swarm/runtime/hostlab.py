"""Several machines on this one: network namespaces on one Linux bridge, each a host with its
own address in 198.18.0.0/15 and its own OpenSSH server, and a cluster file that reaches them
only over ssh. What the multi-host tests run on, and what ``swarm lab`` gives a user.

Everything the lab makes is written to ``<dir>/lab.json`` as soon as it exists (so that
``down`` removes a lab whose ``up`` failed half-way, or whose run crashed): the bridge, the
namespaces (their veth links go with them), every sshd's pid file, the throw-away client key,
host key and known_hosts file in the lab directory. ``down`` is safe to run twice.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import signal
import time
import zlib
from pathlib import Path

from swarm.kernel.errors import SwarmError, UsageError
from swarm.kernel.interpreter import swarm_command
from swarm.runtime.faults.netns import free_block, sh

SSHD = "/usr/sbin/sshd"
STATE = "lab.json"


class HostLab:
    def __init__(self, directory, hosts: int = 3, name: str | None = None):
        self.dir = Path(directory).resolve()
        self.count = hosts
        self.name = name or f"l{zlib.crc32(str(self.dir).encode()) % 16**5:05x}"
        self.state = {"name": self.name, "bridge": None, "namespaces": [], "sshd": [],
                      "hosts": []}

    # -- what exists ------------------------------------------------------------------------
    @property
    def state_path(self) -> Path:
        return self.dir / STATE

    def save(self) -> None:
        tmp = self.state_path.with_suffix(".part")
        tmp.write_text(json.dumps(self.state, indent=1))
        tmp.replace(self.state_path)

    @classmethod
    def open(cls, directory) -> "HostLab":
        """The lab recorded in ``directory`` (for status and down)."""
        lab = cls(directory)
        try:
            lab.state = json.loads(lab.state_path.read_text())
        except FileNotFoundError:
            raise UsageError(f"{lab.dir}: no lab here ({STATE} is missing)") from None
        except (OSError, ValueError) as exc:
            raise UsageError(f"{lab.state_path}: not a lab's state file: {exc}") from None
        lab.name = lab.state.get("name", lab.name)
        return lab

    # -- up ---------------------------------------------------------------------------------
    def up(self, roles: list[list[str]] | None = None, swarm: str | None = None,
           uavs: int | None = None, replicas: int = 1, secure: bool = False) -> Path:
        """Make the hosts and write ``cluster.toml`` (``roles``: each host's roles; default:
        ``default_roles``). A failure half-way removes what was made."""
        self.check_can()
        if not 1 <= replicas <= self.count:
            raise UsageError(f"--fusion-replicas {replicas}: a lab of {self.count} host(s) "
                             "runs at most one replica per host")
        try:
            return self._up(roles or self.default_roles(uavs, replicas), swarm, secure)
        except BaseException:
            self.down()
            raise

    def check_can(self) -> None:
        """Root, the tools, a free directory: refused with one line naming what is missing."""
        if os.geteuid() != 0:
            raise UsageError("a lab needs root (network namespaces, a bridge, sshd): run it "
                             "with sudo")
        for tool, package in (("ip", "iproute2"), ("ssh-keygen", "openssh-client"),
                              ("ssh", "openssh-client")):
            if shutil.which(tool) is None:
                raise UsageError(f"{tool} is missing (Debian package {package})")
        if not os.access(SSHD, os.X_OK):
            raise UsageError(f"{SSHD} is missing (Debian package openssh-server)")
        if self.state_path.exists():
            raise UsageError(f"{self.dir}: a lab is in use there (swarm lab down {self.dir} "
                             "first)")
        if not 1 <= self.count <= 200:
            raise UsageError(f"--hosts {self.count}: a lab has 1 to 200 hosts")

    def default_roles(self, uavs: int | None = None, replicas: int = 1) -> list[list[str]]:
        """A router on every host, the recorder on the first, a fusion replica on each of
        the first ``replicas`` with etcd members on the first three (one if fewer hosts),
        and ``uavs`` UAVs (default: one per host) dealt round the hosts."""
        n = self.count
        etcd = (3 if n >= 3 else 1) if replicas > 1 else 0
        roles = [["router"] + (["recorder"] if i == 0 else []) +
                 (["fusion"] if i < replicas else []) + (["etcd"] if i < etcd else [])
                 for i in range(n)]
        for j in range(1, (uavs or n) + 1):
            roles[(j - 1) % n].append(f"uav/{j}")
        return roles

    def _up(self, roles, swarm, secure: bool = False) -> Path:
        self.dir.mkdir(parents=True, exist_ok=True)
        self.save()
        self.keys()
        block = free_block(zlib.crc32(self.name.encode()))
        addresses = list(block.hosts())
        bridge = f"{self.name}br"
        sh("ip", "link", "add", bridge, "type", "bridge")
        self.state["bridge"] = bridge
        self.save()
        sh("ip", "addr", "add", f"{addresses[0]}/24", "dev", bridge)
        sh("ip", "link", "set", bridge, "up")
        self.state["controller"] = str(addresses[0])
        for i in range(1, self.count + 1):
            self.host(i, str(addresses[9 + i]), bridge)
        for h in self.state["hosts"]:
            self.wait_ssh(h)
        return self.write_cluster(roles, swarm, secure=secure)

    def keys(self) -> None:
        for key in ("id_ed25519", "host_ed25519"):
            sh("ssh-keygen", "-q", "-t", "ed25519", "-N", "", "-C", f"swarm-lab-{self.name}",
               "-f", str(self.dir / key))
        shutil.copy(self.dir / "id_ed25519.pub", self.dir / "authorized_keys")

    def host(self, i: int, address: str, bridge: str) -> None:
        name, ns = f"lab-{i}", f"{self.name}-{i}"
        sh("ip", "netns", "add", ns)
        self.state["namespaces"].append(ns)
        self.save()
        outer, inner = f"{self.name}v{i}", f"{self.name}i{i}"
        sh("ip", "link", "add", outer, "type", "veth", "peer", "name", inner, "netns", ns)
        sh("ip", "link", "set", outer, "master", bridge, "up")
        for cmd in (["ip", "link", "set", "lo", "up"],
                    ["ip", "addr", "add", f"{address}/24", "dev", inner],
                    ["ip", "link", "set", inner, "up"]):
            sh("ip", "netns", "exec", ns, *cmd)
        Path("/run/sshd").mkdir(exist_ok=True)  # sshd's privilege-separation directory
        pidfile = self.dir / f"sshd-{i}.pid"
        sshd = [SSHD, "-f", "/dev/null", "-o", f"ListenAddress={address}",
                "-o", f"HostKey={self.dir / 'host_ed25519'}", "-o",
                f"AuthorizedKeysFile={self.dir / 'authorized_keys'}", "-o",
                "PermitRootLogin=prohibit-password", "-o", "StrictModes=no", "-o",
                f"PidFile={pidfile}", "-o", "MaxStartups=100", "-o", "MaxSessions=100",
                "-o", "PermitUserRC=no", "-o", "PermitUserEnvironment=no"]
        sh("ip", "netns", "exec", ns, *without_startup_files(sshd, self.empty_rc()))
        self.state["sshd"].append(str(pidfile))
        self.state["hosts"].append({"name": name, "namespace": ns, "address": address})
        self.save()

    def empty_rc(self) -> Path:
        """The empty file a lab host's shells read instead of the operator's start-up files."""
        path = self.dir / "empty-rc"
        path.write_bytes(b"")
        path.chmod(0o644)
        return path

    def wait_ssh(self, h: dict, timeout: float = 20.0) -> None:
        import socket

        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with socket.socket() as s:
                s.settimeout(0.3)
                if s.connect_ex((h["address"], 22)) == 0:
                    return
            time.sleep(0.05)
        raise SwarmError(f"lab host {h['name']}: its sshd does not listen on "
                         f"{h['address']}:22")

    def ssh_options(self) -> list[str]:
        return ["-i", str(self.dir / "id_ed25519"), "-o", "IdentitiesOnly=yes", "-o",
                f"UserKnownHostsFile={self.dir / 'known_hosts'}", "-o",
                "StrictHostKeyChecking=yes"]

    def write_cluster(self, roles, swarm=None, name: str = "cluster.toml",
                      secure: bool = False) -> Path:
        """The cluster file ``name`` in the lab's directory: each host with ``roles``."""
        from swarm.kernel.toml_files import literal

        hostkey = (self.dir / "host_ed25519.pub").read_text().split()[:2]
        (self.dir / "known_hosts").write_text(
            "".join(f"{h['address']} {' '.join(hostkey)}\n" for h in self.state["hosts"]))
        hosts = self.state["hosts"]
        swarm = swarm or shlex.join(swarm_command())
        lines = ["# written by swarm lab: hosts are network namespaces of this machine",
                 "[ssh]", f"options = {literal(self.ssh_options())}", f"swarm = {literal(swarm)}",
                 f"workdir = {literal('/tmp/swarm-' + self.name)}", "",
                 *(["[bus]", "secure = true", ""] if secure else [])]
        for h, r in zip(hosts, roles):
            lines += ["[[host]]", f"name = {literal(h['name'])}",
                      f"ssh = {literal('root@' + h['address'])}",
                      f"address = {literal(h['address'])}", f"roles = {literal(r)}", ""]
        path = self.dir / name
        path.write_text("\n".join(lines))
        return path

    # -- status -----------------------------------------------------------------------------
    def status(self) -> list[dict]:
        """Each host: its name, namespace, address, whether it exists, and what runs on it."""
        exist = set(namespaces())
        running = self.processes()
        out = []
        for h in self.state.get("hosts", []):
            ns = h["namespace"]
            out.append({**h, "exists": ns in exist,
                        "processes": [describe(p) for p in running.get(ns, [])]})
        return out

    # -- down -------------------------------------------------------------------------------
    def processes(self) -> dict[str, list[int]]:
        """Every process in each namespace of the lab (the sshd, and what runs on it)."""
        out = {}
        for ns in self.state.get("namespaces", []):
            p = sh("ip", "netns", "pids", ns, check=False)
            out[ns] = [int(x) for x in p.stdout.split()] if p.returncode == 0 else []
        return out

    def down(self) -> list[str]:
        """Remove everything the lab made; what could not be removed is returned."""
        for pids in self.processes().values():
            for pid in pids:
                for sig in (signal.SIGCONT, signal.SIGKILL):
                    try:
                        os.kill(pid, sig)
                    except ProcessLookupError:
                        pass
        left = []
        for ns in self.state.get("namespaces", []):
            if sh("ip", "netns", "del", ns, check=False).returncode != 0 and ns in namespaces():
                left.append(f"namespace {ns}")
        bridge = self.state.get("bridge")
        if bridge and sh("ip", "link", "del", bridge, check=False).returncode != 0 and \
                Path(f"/sys/class/net/{bridge}").exists():
            left.append(f"bridge {bridge}")
        for name in ("id_ed25519", "id_ed25519.pub", "host_ed25519", "host_ed25519.pub",
                     "authorized_keys", "known_hosts", "cluster.toml", "empty-rc", *[
                         Path(p).name for p in self.state.get("sshd", [])]):
            (self.dir / name).unlink(missing_ok=True)
        shutil.rmtree(f"/tmp/swarm-{self.name}", ignore_errors=True)
        if not left:
            self.state_path.unlink(missing_ok=True)
        return left


# The shell start-up files of the user sshd logs in (root): a command over ssh runs in that
# user's shell, and Debian's bash reads ~/.bashrc for it. A lab host is a namespace of this
# machine: what those files do (pyenv's rehash takes a lock file in the shared home; conda
# and nvm write state there too) would be shared with the real machine and every other host,
# and a crashed host that killed one half-way left every later command waiting on the lock.
STARTUP_FILES = (".bashrc", ".bash_profile", ".bash_login", ".profile", ".zshenv", ".zprofile",
                 ".zshrc", ".zlogin", ".kshrc", ".mkshrc", ".cshrc", ".tcshrc",
                 ".config/fish/config.fish")


def without_startup_files(argv: list[str], empty: Path, home: str | None = None) -> list[str]:
    """``argv`` in a mount namespace of its own in which each shell start-up file of the
    user's ``home`` (root's: ``~root``) reads as ``empty``: sshd and every session it starts
    run without them, while the real machine keeps its own."""
    import pwd

    home = home or pwd.getpwnam("root").pw_dir
    masks = "".join(f"[ -e {shlex.quote(f)} ] && {{ mount --bind {shlex.quote(str(empty))} "
                    f"{shlex.quote(f)} || exit 1; }}; "
                    for f in (f"{home}/{name}" for name in STARTUP_FILES))
    return ["unshare", "--mount", "--propagation", "private", "sh", "-c",
            f"{masks}exec {shlex.join(argv)}"]


def describe(pid: int) -> str:
    """A process as ``swarm uav --id 2`` or ``sshd``: what a person needs to tell them apart."""
    try:
        argv = open(f"/proc/{pid}/cmdline", "rb").read().split(b"\0")
    except OSError:
        return f"{pid} (gone)"
    words = [a.decode(errors="replace") for a in argv if a]
    if "swarm.cli" in words:
        rest = words[words.index("swarm.cli") + 1:]
        if rest[:1] == ["keep"] and "--" in rest:
            return f"{pid} swarm keep -- " + " ".join(rest[rest.index("--") + 1:][:3])
        return f"{pid} swarm " + " ".join(rest[:3])
    return f"{pid} {Path(words[0]).name if words else '?'}"


def namespaces() -> list[str]:
    p = sh("ip", "netns", "list", check=False)
    return [line.split()[0] for line in p.stdout.splitlines() if line.strip()]

