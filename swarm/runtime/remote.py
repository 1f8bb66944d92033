"""Commands on a cluster's hosts, over OpenSSH's own client, as Jepsen's control layer does:
no agent, ordinary commands (``kill``, ``iptables``, ``cat``) run on the host itself.

A host whose destination is ``local`` runs the same commands here without ssh (``Local``),
so one code path serves both; ``Remote`` is the protocol every backend meets. Every ssh call is non-interactive (``BatchMode``): a host that would ask for
a password is a host that cannot be reached.
"""

from __future__ import annotations

import shlex
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from swarm.kernel.errors import SwarmError, UsageError

SSH_BASE = ("-o", "BatchMode=yes", "-o", "ConnectTimeout=5", "-o", "ServerAliveInterval=2",
            "-o", "ServerAliveCountMax=3", "-o", "LogLevel=ERROR")
UNREACHABLE = 255  # ssh's own failure (the remote command's status otherwise)
ABSENT = 66  # get: the file is not on the host (EX_NOINPUT)


class HostError(SwarmError):
    """A command on a host failed: the message names the host and the cause."""


class Remote(Protocol):
    """A host the run's commands reach: what the controller, the fault kinds and the
    preflight ask of one. ``OpenSsh`` reaches a machine over OpenSSH's own client, ``Local``
    runs on this one (a lab host is one of its network namespaces, reached over ssh like a
    real one); a docker or k8s backend would be one more class of this shape."""

    name: str
    swarm: tuple[str, ...]

    @property
    def local(self) -> bool: ...

    def argv(self, command: list[str], tty: bool = False) -> list[str]: ...
    def shell_argv(self, script: str) -> list[str]: ...
    def run(self, command: list[str], *, input: bytes | None = None, timeout: float = 30.0,
            check: bool = True) -> subprocess.CompletedProcess: ...
    def shell(self, script: str, *, timeout: float = 30.0, check: bool = True,
              input: bytes | None = None) -> subprocess.CompletedProcess: ...
    def put(self, text: bytes, path: str) -> None: ...
    def get(self, path: str, local: Path, timeout: float = 120.0) -> bool: ...
    def swarm_argv(self, *args: str) -> list[str]: ...


def remote_for(name: str, destination: str, options: tuple[str, ...] = (),
               swarm: tuple[str, ...] = ("swarm",)) -> Remote:
    """The host a cluster file's ``ssh = DESTINATION`` names ("local": this machine)."""
    if destination == "local":
        return Local(name, swarm=swarm)
    return OpenSsh(name, destination, options, swarm)


class CommandHost:
    """What every backend shares, built on its ``argv``: commands run with a deadline,
    files written and copied whole (a backend gives ``argv`` and ``unreachable``)."""

    name: str
    swarm: tuple[str, ...]
    local = False

    def argv(self, command: list[str], tty: bool = False) -> list[str]:
        raise NotImplementedError

    def unreachable(self, p: subprocess.CompletedProcess, last: str) -> str | None:
        """Why the host could not be reached at all (None: it was, the command failed)."""
        return None

    def shell_argv(self, script: str) -> list[str]:
        """The argv that runs a POSIX shell ``script`` on the host."""
        return self.argv(["sh", "-c", script])

    def run(self, command: list[str], *, input: bytes | None = None, timeout: float = 30.0,
            check: bool = True) -> subprocess.CompletedProcess:
        return self._run(self.argv(command), input, timeout, check, shlex.join(command))

    def shell(self, script: str, *, timeout: float = 30.0, check: bool = True,
              input: bytes | None = None) -> subprocess.CompletedProcess:
        return self._run(self.shell_argv(script), input, timeout, check, script)

    def _run(self, argv, input, timeout, check, what) -> subprocess.CompletedProcess:
        try:
            p = subprocess.run(argv, input=input, capture_output=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            raise HostError(f"host {self.name}: {what.splitlines()[0][:80]}: no answer after "
                            f"{timeout:g} s") from None
        except FileNotFoundError as exc:
            raise UsageError(f"host {self.name}: {exc.filename} is missing (Debian package "
                             "openssh-client)") from None
        if check and p.returncode != 0:
            raise HostError(f"host {self.name}: {self.why(p)}")
        return p

    def why(self, p: subprocess.CompletedProcess) -> str:
        err = p.stderr.decode(errors="replace").strip().splitlines()
        last = err[-1] if err else f"exit status {p.returncode}"
        return self.unreachable(p, last) or last

    def put(self, text: bytes, path: str) -> None:
        """Write ``text`` to ``path`` on the host (atomically: a reader never sees half)."""
        tmp = f"{path}.part"
        self.shell(f"cat > {shlex.quote(tmp)} && mv {shlex.quote(tmp)} {shlex.quote(path)}",
                   input=text)

    def get(self, path: str, local: Path, timeout: float = 120.0) -> bool:
        """Copy ``path`` on the host to ``local`` (through a temporary name, so that a
        failed copy leaves no half file behind); False when the host has no such file."""
        tmp = local.with_name(local.name + ".part")
        q = shlex.quote(path)
        with open(tmp, "wb") as out:
            try:  # one call: whether it is there, and its bytes
                p = subprocess.run(self.shell_argv(f"[ -e {q} ] || exit {ABSENT}; exec cat {q}"),
                                   stdout=out, stderr=subprocess.PIPE, timeout=timeout)
            except subprocess.TimeoutExpired:
                tmp.unlink(missing_ok=True)
                raise HostError(f"host {self.name}: copying {path} took over {timeout:g} s") \
                    from None
        if p.returncode == ABSENT:
            tmp.unlink(missing_ok=True)
            return False
        if p.returncode != 0:
            tmp.unlink(missing_ok=True)
            raise HostError(f"host {self.name}: cannot copy {path}: {self.why(p)}")
        tmp.replace(local)
        return True

    def swarm_argv(self, *args: str) -> list[str]:
        return [*self.swarm, *args]


@dataclass(frozen=True)
class OpenSsh(CommandHost):
    """A machine over OpenSSH's own client, non-interactive (``BatchMode``)."""

    name: str
    destination: str  # user@host
    options: tuple[str, ...] = ()
    swarm: tuple[str, ...] = ("swarm",)

    def argv(self, command: list[str], tty: bool = False) -> list[str]:
        """The local argv that runs ``command`` (a list, quoted for the remote shell) on the
        host."""
        return ["ssh", *SSH_BASE, *self.options, *(["-T"] if not tty else []),
                self.destination, "--", shlex.join(command)]

    def unreachable(self, p: subprocess.CompletedProcess, last: str) -> str | None:
        if p.returncode == UNREACHABLE:
            return f"cannot be reached over ssh ({self.destination}): {last}"
        return None


@dataclass(frozen=True)
class Local(CommandHost):
    """This machine: the same commands, without ssh."""

    name: str
    swarm: tuple[str, ...] = ("swarm",)
    local = True

    def argv(self, command: list[str], tty: bool = False) -> list[str]:
        return ["sh", "-c", shlex.join(command)]
