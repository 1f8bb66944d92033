"""The guardian of a run with faults: heals what the launcher leaves if it dies.

A launcher that is SIGKILLed cannot heal its faults: its children get SIGTERM from the kernel
(PR_SET_PDEATHSIG), but a paused one keeps that signal pending forever, and network
namespaces outlive every process. So a run with faults starts this small process in its own
session, holding the read end of a pipe. When the launcher ends cleanly it writes ``done``
first; when the pipe closes without it, the guardian sends SIGCONT to every child of the
launcher (they then take their pending SIGTERM and finish their files) and removes the run's
namespaces.

    python -m swarm.runtime.faults.guardian LAUNCHER_PID NETNS_PREFIX [COMMANDS_JSON]

A run over a cluster also gives it each host's cleanup command (over ssh), run last.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from swarm.kernel.interpreter import python_module
from swarm.runtime.launcher import PARENT_ENV


def children_of(launcher_pid: int) -> list[int]:
    """Processes started by that launcher (they carry its pid in their environment)."""
    out = []
    needle = f"{PARENT_ENV}={launcher_pid}".encode()
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            env = open(f"/proc/{d}/environ", "rb").read().split(b"\0")
        except OSError:
            continue
        if needle in env:
            out.append(int(d))
    return out


def heal(launcher_pid: int, prefix: str, commands=()) -> None:
    for pid in children_of(launcher_pid):
        for sig in (signal.SIGCONT, signal.SIGTERM):
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass
    end = time.monotonic() + 10.0
    while time.monotonic() < end and children_of(launcher_pid):
        time.sleep(0.1)
    for pid in children_of(launcher_pid):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    if prefix:
        from swarm.runtime.faults.netns import remove_all

        remove_all(prefix)
    for argv in commands:  # a cluster run: each host's cleanup, over ssh
        try:
            subprocess.run(argv, stdin=subprocess.DEVNULL, capture_output=True, timeout=60)
        except (OSError, subprocess.TimeoutExpired):
            pass


def start(prefix: str, commands=()):
    """Start the guardian of this process; returns the pipe to write ``done`` to.
    ``commands``: argvs to run too if this process dies first (a cluster's host cleanups)."""
    import json

    r, w = os.pipe()
    subprocess.Popen([*python_module("swarm.runtime.faults.guardian"), str(os.getpid()),
                      prefix, json.dumps([list(a) for a in commands])], stdin=r, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                     start_new_session=True, close_fds=True)
    os.close(r)
    return os.fdopen(w, "w")


def main(argv: list[str]) -> int:
    import json

    launcher_pid, prefix = int(argv[0]), argv[1] if len(argv) > 1 else ""
    commands = json.loads(argv[2]) if len(argv) > 2 else []
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)  # a Ctrl-C to the group is the launcher's to handle
    said = sys.stdin.read()  # returns when the launcher closes the pipe, or dies
    if said.strip() != "done":
        heal(launcher_pid, prefix, commands)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
