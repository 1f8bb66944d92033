"""``swarm keep``: one service of a run on a host, tied to the controller's ssh session.

The controller starts every remote service as ``ssh HOST swarm keep --pidfile P -- ARGS``.
The keeper runs ``swarm ARGS`` in its own process group, writes ``<keeper pid> <group>`` to
the pidfile (so that a command on the host, such as a host crash, can find every process of
the run), passes the service's output through to ssh, and obeys its standard input:

- a line naming a signal (``KILL``, ``STOP``, ``CONT``, ``INT``, ``TERM``) sends it to the
  service's group: the controller signals a remote process without an ssh call per signal;
- end of input (the controller stopped it, died, or lost the host): the service is continued
  and gets SIGTERM, then SIGKILL after ``GRACE_S``. So nothing outlives its controller.

The keeper exits with the service's status (128 + N for a signal N), which ssh hands back.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

from swarm.kernel.interpreter import swarm_command

GRACE_S = 10.0
SIGNALS = {"KILL", "STOP", "CONT", "INT", "TERM", "HUP"}


def keep(args: list[str], pidfile: str | None, cwd: str | None = None,
         program: bool = False) -> int:
    """``program``: ``args`` is a whole command line (a node that joins the bus itself), not
    the arguments of ``swarm``."""
    from swarm.runtime.launcher import PARENT_ENV

    if cwd:
        os.chdir(cwd)  # the run's directory on this host: the service's paths are relative
    env = dict(os.environ, **{PARENT_ENV: str(os.getpid())})
    child = subprocess.Popen([*(() if program else swarm_command()), *args],
                             stdin=subprocess.DEVNULL, env=env, start_new_session=True)
    pid_path = Path(pidfile) if pidfile else None
    if pid_path is not None:
        pid_path.parent.mkdir(parents=True, exist_ok=True)
        pid_path.write_text(f"{os.getpid()} {child.pid}\n")
    ended = threading.Event()

    def group(sig) -> None:
        try:
            os.killpg(child.pid, sig)
        except ProcessLookupError:
            pass

    def stop() -> None:
        if ended.is_set():
            return
        ended.set()
        group(signal.SIGCONT)  # a paused service never acts on SIGTERM
        group(signal.SIGTERM)
        try:
            child.wait(GRACE_S)
        except subprocess.TimeoutExpired:
            group(signal.SIGKILL)

    def orders() -> None:
        for line in sys.stdin:
            name = line.strip().upper()
            if name in SIGNALS:
                group(getattr(signal, f"SIG{name}"))
        stop()

    for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGINT):
        signal.signal(sig, lambda *_: threading.Thread(target=stop, daemon=True).start())
    threading.Thread(target=orders, daemon=True).start()
    while True:
        try:
            code = child.wait()
            break
        except KeyboardInterrupt:  # (SIGINT is handled above; a stray one changes nothing)
            continue
    if pid_path is not None:
        pid_path.unlink(missing_ok=True)
    return code if code >= 0 else 128 - code
