"""What a run left on a lab's hosts (nothing, after every test)."""

import os
import subprocess

from swarm.runtime.hostlab import HostLab


def leftovers(lab: HostLab, run_id: str) -> list[str]:
    """What a run left on the lab's hosts: processes besides the sshd, iptables rules of
    its chain, its directory."""
    found = []
    for ns, pids in lab.processes().items():
        others = [p for p in pids if "sshd" not in _cmdline(p)]
        found += [f"{ns}: pid {p} {_cmdline(p)[:80]}" for p in others]
        rules = subprocess.run(["ip", "netns", "exec", ns, "iptables", "-S"],
                               capture_output=True, text=True).stdout
        found += [f"{ns}: {r}" for r in rules.splitlines() if "SWARM-" in r]
        qdiscs = subprocess.run(["ip", "netns", "exec", ns, "tc", "qdisc", "show"],
                                capture_output=True, text=True).stdout
        found += [f"{ns}: {q}" for q in qdiscs.splitlines() if " tbf " in q or " netem " in q]
    workdir = f"/tmp/swarm-{lab.name}/{run_id}"
    if os.path.exists(workdir):
        found.append(f"{workdir} exists")
    return found


def _cmdline(pid: int) -> str:
    try:
        return open(f"/proc/{pid}/cmdline", "rb").read().replace(b"\0", b" ").decode()
    except OSError:
        return ""
