"""The shell commands a cluster run sends to its hosts, in one place: what a crash kills,
what a partition adds to iptables, what the cleanup removes. Each is an ordinary POSIX shell
script run on the host itself (``swarm.runtime.remote``), as Jepsen's nemeses do.

A run's iptables rules live in a chain of its own (``chain``), jumped to from INPUT and
OUTPUT, so that a heal or a cleanup removes exactly what the run added and nothing else.
"""

from __future__ import annotations

import shlex
import zlib


def chain(run_id: str) -> str:
    """The run's iptables chain (at most 28 characters)."""
    return f"SWARM-{zlib.crc32(run_id.encode()) % 16**8:08x}"


def kill_all(run_dir: str) -> str:
    """SIGKILL every process of the run on the host (each keeper and its service's group,
    from the pidfiles), at once, as a crashing machine would. Files stay."""
    pids = shlex.quote(f"{run_dir}/pids")
    return (f"cd {pids} 2>/dev/null || exit 0; for f in *.pid; do [ -f \"$f\" ] || continue; "
            "read k c < \"$f\"; kill -KILL \"-$c\" 2>/dev/null; kill -KILL \"$k\" 2>/dev/null; "
            "rm -f \"$f\"; done; exit 0")


def rule_specs(peer: str, mode: str) -> list[list[str]]:
    """The rules that cut this host from ``peer`` (the peer gets the mirror image): hard
    answers the peer's TCP segments with a reset (its link closes at once, as when a cable is
    pulled on a switch that says so), silent drops everything both ways (nobody is told until
    a lease runs out). Hard leaves this host's own sends alone: they meet the peer's rule."""
    if mode == "hard":
        return [["-s", peer, "-p", "tcp", "-j", "REJECT", "--reject-with", "tcp-reset"],
                ["-s", peer, "-j", "DROP"]]
    return [["-s", peer, "-j", "DROP"], ["-d", peer, "-j", "DROP"]]


def loss_specs(peer: str, percent: float) -> list[list[str]]:
    """A random ``percent`` of the packets to and from ``peer`` dropped."""
    match = ["-m", "statistic", "--mode", "random", "--probability", f"{percent / 100:.6f}"]
    return [["-s", peer, *match, "-j", "DROP"], ["-d", peer, *match, "-j", "DROP"]]


def egress_devices(peers: list[str]) -> str:
    """Prints the interfaces the host reaches ``peers`` through, one per line."""
    lines = "; ".join(f"ip -o route get {shlex.quote(p)} | sed -n 's/.* dev \\([^ ]*\\).*/\\1/p'"
                      for p in peers)
    return f"{{ {lines}; }} | sort -u"


def shape(devices: list[str], qdisc: list[str]) -> str:
    """``qdisc`` (tc arguments after ``root``) on each device's egress."""
    return " && ".join(f"tc qdisc replace dev {shlex.quote(d)} root {shlex.join(qdisc)}"
                       for d in devices)


def unshape(devices: list[str]) -> str:
    """The devices' root qdiscs removed, then what is left printed (the heal checks it)."""
    return "; ".join([f"tc qdisc del dev {shlex.quote(d)} root 2>/dev/null" for d in devices] +
                     [f"tc qdisc show dev {shlex.quote(d)} root" for d in devices])


# in a network namespace of its own, gone when the probe exits: the host's links untouched
NETEM_PROBE = "unshare -n sh -c 'tc qdisc add dev lo root netem delay 1ms' 2>/dev/null"


def add_rules(run_id: str, specs: list[list[str]]) -> str:
    c = chain(run_id)
    lines = [f"iptables -N {c} 2>/dev/null || true"]
    for base in ("INPUT", "OUTPUT"):
        lines.append(f"iptables -C {base} -j {c} 2>/dev/null || iptables -I {base} 1 -j {c}")
    lines += [f"iptables -A {c} {shlex.join(s)}" for s in specs]
    return " && ".join(lines)


def delete_rules(run_id: str, specs: list[list[str]]) -> str:
    """Delete each rule (once per time it was added), then print what is left in the chain
    (the heal's verification reads it)."""
    c = chain(run_id)
    lines = [f"iptables -D {c} {shlex.join(s)} 2>/dev/null || true" for s in specs]
    lines.append(f"iptables -S {c} 2>/dev/null || true")
    return "; ".join(lines)


def remove_chain(run_id: str) -> str:
    c = chain(run_id)
    return ("command -v iptables >/dev/null 2>&1 || exit 0; "
            f"iptables -S {c} >/dev/null 2>&1 || exit 0; "
            f"for b in INPUT OUTPUT; do while iptables -D $b -j {c} 2>/dev/null; do :; done; "
            f"done; iptables -F {c}; iptables -X {c}")


def remove_run_dir(run_dir: str) -> str:
    """The host's directory of a run removed, and the run's folder above it once empty (hosts
    that share a file system, as a lab's namespaces do, each have their own below it)."""
    parent = shlex.quote(run_dir.rsplit("/", 1)[0])
    return f"rm -rf {shlex.quote(run_dir)}; rmdir {parent} 2>/dev/null; true"


def cleanup(run_id: str, run_dir: str, remove_files: bool) -> str:
    """What is left of the run on the host: its processes, its rules, its key material
    (--secure: never left behind), and (``remove_files``: once the recording was copied
    back) its directory."""
    rm = f"; {remove_run_dir(run_dir)}" if remove_files else ""
    certs = shlex.quote(f"{run_dir}/certs")
    return f"({kill_all(run_dir)}); ({remove_chain(run_id)}); rm -rf {certs}{rm}"

