"""Before a cluster run starts anything: every host checked in one ssh command each, within
one deadline for the whole check (``PREFLIGHT_S``), and what dead runs left there found.

One shell script per host does every step (the shell starts, the ``swarm`` command answers
with this version, the run directory is claimed, etcd and netem are there where needed) and
prints a marker line after each; so a host that does not answer in time is named with the
step it hung in. A shell that never reaches its first marker hangs in its own start-up files
(``~/.bashrc`` running pyenv, conda or nvm): the message says so.

Each claimed run directory holds an ``owner`` file naming the controller (its machine's boot
id, its pid and the pid's start time). A later run from the same machine finds the
directories whose controller is dead (SIGKILLed: the guardian stopped its processes and left
its files, which may hold the only copy of its recording), copies their recording pieces back
and removes them, and says so.
"""

from __future__ import annotations

import os
import shlex
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

from swarm.kernel.errors import SwarmError, UsageError

PREFLIGHT_S = 30.0  # the whole check of every host (they are checked at once)
MARK = "@swarm-preflight"
STEPS = {  # marker -> what the host was doing when it stopped answering
    None: "starting its shell (before running anything): the remote shell's start-up files "
          "(~/.bashrc, ~/.profile: pyenv, conda or nvm) are a likely cause; try `ssh HOST "
          "true`",
    "shell": "running `{swarm} --version` (the swarm command, or its Python's start)",
    "version": "looking for etcd and netem",
    "tools": "claiming the run directory {dir}",
    "dir": "listing run directories left by earlier runs",
}


def owner_line(pid: int | None = None) -> str:
    """``<boot id> <pid> <start time>`` of this process (the controller)."""
    pid = pid or os.getpid()
    return f"{boot_id()} {pid} {start_time(pid)}"


def boot_id() -> str:
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return "unknown"


def start_time(pid: int) -> str:
    """A process's start time in clock ticks since boot (``/proc/PID/stat`` field 22): with
    the pid it names one process for good, as pids are reused."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return "gone"
    return stat.rsplit(")", 1)[1].split()[19]


def owner_dead(line: str) -> bool | None:
    """Whether the controller an ``owner`` line names is dead: None when it ran on another
    machine (or another boot of this one: then it is dead too, but so may be the host's
    view of it; left alone), True when its process is gone."""
    parts = line.split()
    if len(parts) != 3 or not parts[1].isdigit():
        return None
    boot, pid, started = parts
    if boot != boot_id():
        return None
    return start_time(int(pid)) != started


@dataclass
class HostCheck:
    """What one host's preflight found."""

    name: str
    version: str = ""
    stale: list[str] = field(default_factory=list)  # run directories whose controller died


def script(swarm: list[str], want: str, run_dir: str, workdir: str, host: str,
           overwrite: bool, etcd: bool, netem_probe: str | None) -> str:
    """The host's whole check as one POSIX shell script (markers on stdout)."""
    d, q = shlex.quote(run_dir), shlex.quote
    lines = [f"echo {MARK} shell",
             f"V=$({shlex.join(swarm)} --version 2>&1); rc=$?",
             f'echo "{MARK} version $rc $V" | head -n 1',
             f'[ $rc = 0 ] && [ "$V" = {q(want)} ] || exit 0']
    if etcd:  # (what is missing refuses the run before anything is claimed)
        lines.append(f"command -v etcd >/dev/null 2>&1 || {{ echo '{MARK} missing etcd'; "
                     "exit 0; }")
    if netem_probe:
        lines.append(f"{netem_probe} || {{ echo '{MARK} missing netem'; exit 0; }}")
    lines += [f"echo {MARK} tools",
              f"if [ -e {d} ] && [ {int(overwrite)} = 0 ]; then echo '{MARK} dir in-use'; "
              "exit 0; fi",
              f"E=$(rm -rf {d} 2>&1 && mkdir -p {d}/pids {d}/journals {d}/clock {d}/specs 2>&1 && "
              f"printf '%s\\n' {q(owner_line())} > {d}/owner 2>&1) || "
              f'{{ echo "{MARK} dir failed $E" | head -n 1; exit 0; }}',
              f"echo {MARK} dir ok",
              f"for o in {q(workdir.rstrip('/'))}/*/{q(host)}/owner; do "
              f'[ -f "$o" ] && [ "$o" != {d}/owner ] && '
              f'echo "{MARK} owner ${{o%/owner}} $(head -n 1 "$o")"; done',
              f"echo {MARK} done"]
    return "\n".join(lines) + "\n"


def no_netem(host: str) -> str:
    """Why a host without the netem qdisc is refused (the kinds that need it, named)."""
    from swarm.runtime.faults import kinds as registry

    return (f"host {host}: a {' or '.join(registry.kinds_with('needs_netem'))} fault needs "
            "the netem qdisc (kernel module sch_netem, Debian package iproute2), and root there")


def check_host(remote, swarm_display: str, want: str, run_dir: str, workdir: str,
               overwrite: bool, etcd: bool, netem_probe: str | None,
               timeout: float) -> HostCheck:
    """Run the host's check; refused (UsageError, one line naming the host and the cause)
    for anything that keeps the run from starting there."""
    from swarm.runtime.remote import UNREACHABLE

    text = script(list(remote.swarm), want, run_dir, workdir, remote.name, overwrite, etcd,
                  netem_probe)
    try:
        p = subprocess.run(remote.shell_argv(text), capture_output=True, timeout=timeout)
        out, code = p.stdout, p.returncode
    except subprocess.TimeoutExpired as exc:
        marks = markers(exc.stdout or b"")
        last = marks[-1][0] if marks else None
        doing = STEPS.get(last, "checking").format(swarm=swarm_display, dir=run_dir)
        raise UsageError(f"host {remote.name}: no answer after {timeout:.0f} s while "
                         f"{doing}") from None
    except FileNotFoundError as exc:
        raise UsageError(f"host {remote.name}: {exc.filename} is missing (Debian package "
                         "openssh-client)") from None
    if code == UNREACHABLE and not remote.local:
        raise UsageError(f"host {remote.name}: {remote.why(p)}")
    found = HostCheck(remote.name)
    seen = dict((m, rest) for m, rest in markers(out) if m != "owner")
    if "version" not in seen:
        raise UsageError(f"host {remote.name}: the check did not run: {remote.why(p)}")
    rc, _, version = seen["version"].partition(" ")
    if rc == "127":
        raise UsageError(f"host {remote.name}: has no {swarm_display} command (install the "
                         "project there, or set [ssh] swarm in the cluster file)")
    if rc != "0":
        raise UsageError(f"host {remote.name}: {swarm_display} --version failed (exit {rc}): "
                         f"{version or remote.why(p)}")
    found.version = version.strip()
    if found.version != want:
        raise UsageError(f"host {remote.name}: runs {found.version!r}, this is {want}: install "
                         "the same version on every host")
    missing = {rest for m, rest in markers(out) if m == "missing"}
    if "etcd" in missing:
        raise UsageError(f"host {remote.name}: has no etcd, which its etcd role needs (Debian "
                         "package etcd-server)")
    if "netem" in missing:
        raise UsageError(no_netem(remote.name))
    state = seen.get("dir", "")
    if state == "in-use":
        raise UsageError(f"host {remote.name}: run id {Path(run_dir).parent.name!r} is in use "
                         f"there ({run_dir} exists; another --run-id, or --overwrite)")
    if state != "ok":
        raise SwarmError(f"host {remote.name}: cannot make {run_dir}: "
                         f"{state.partition(' ')[2] or remote.why(p)}")
    for m, rest in markers(out):
        if m == "owner":
            directory, _, line = rest.partition(" ")
            if owner_dead(line):
                found.stale.append(directory)
    return found


def markers(out: bytes) -> list[tuple[str, str]]:
    """(marker, rest of the line) of every marker line the script printed, in order."""
    found = []
    for line in out.decode(errors="replace").splitlines():
        if line.startswith(MARK + " "):
            word, _, rest = line[len(MARK) + 1:].partition(" ")
            found.append((word, rest))
    return found


def salvage(remote, directory: str, out: Path) -> list[str]:
    """What a dead run left in ``directory`` on the host: its recording pieces copied into
    ``out`` (unless a file of that name is there already: then the host keeps them and the
    directory stays), then the directory removed. Returns one line per thing done."""
    from swarm.runtime.host_commands import remove_run_dir

    run_id = Path(directory).parent.name
    said = []
    listing = remote.shell(f"cd {shlex.quote(directory)} && ls -1 -- *.mcap 2>/dev/null; true",
                           timeout=PREFLIGHT_S).stdout.decode(errors="replace").split()
    kept = []
    for name in listing:
        target = out / name
        if target.exists():
            kept.append(name)
            continue
        if remote.get(f"{directory}/{name}", target):
            said.append(f"copied {name} to {target}")
    if kept:
        said.append(f"kept {directory} ({', '.join(kept)} already in {out})")
        return said
    remote.shell(remove_run_dir(directory), timeout=PREFLIGHT_S)
    said.append(f"removed {directory} (left by run {run_id!r}, whose controller died)")
    return said
