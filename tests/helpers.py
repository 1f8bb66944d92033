"""Helpers for tests that start real processes on loopback."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

SWARM = [sys.executable, "-m", "swarm.cli"]


def processes_with(text: str) -> list[int]:
    """PIDs whose command line contains ``text`` (e.g. a test's unique run id or port)."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if text in cmd:
            pids.append(int(d.name))
    return pids


def wait_gone(text: str, timeout: float = 10.0) -> list[int]:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        left = processes_with(text)
        if not left:
            return []
        time.sleep(0.1)
    return processes_with(text)


def reap(proc, run_id: str, timeout: float = 10.0) -> list[int]:
    """After a test's run: kill the launcher if still up, wait for every process of the run to
    go, kill stragglers. Returns the PIDs that were still there (an orphan is a failure)."""
    if proc is not None and proc.poll() is None:
        proc.kill()
    left = wait_gone(run_id, timeout)
    kill_all(run_id)
    return left


def kill_all(text: str) -> None:
    for pid in processes_with(text):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def tear_down(bus, procs, *texts: str) -> None:
    """A test's bus closed, its processes still running killed (``None``: never started),
    then every process with one of ``texts`` (run ids, endpoints) on its command line."""
    if bus:
        bus.close()
    for p in procs:
        if p is not None and p.poll() is None:
            p.kill()
            p.wait(10)
    for text in texts:
        kill_all(text)


def swarm_json(*args, timeout=300) -> dict:
    p = subprocess.run([*SWARM, *args, "--json"], capture_output=True, text=True,
                       timeout=timeout)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout)


def wait_token(session, key: str, timeout: float = 30.0) -> None:
    """Until a liveliness token matching ``key`` is held: a service that is up (the recorder
    declares its token once it subscribes), not a guess of how long it takes."""
    from swarm.kernel.bus import live_tokens

    end = time.monotonic() + timeout
    while not live_tokens(session, key):
        if time.monotonic() >= end:
            raise TimeoutError(f"no {key} token in {timeout} s")
        time.sleep(0.1)


def start(*args, log=None) -> subprocess.Popen:
    return subprocess.Popen([*SWARM, *args], stdin=subprocess.DEVNULL,
                            stdout=log or subprocess.DEVNULL, stderr=log or subprocess.STDOUT)


class Bus:
    """A test's own Zenoh client session with a subscription queue."""

    def __init__(self, endpoint: str):
        from swarm.kernel.bus import Inbox, make_config, open_session

        self.session = open_session(make_config("client", connect=[endpoint]))
        self.inbox = Inbox()
        self.subs = []

    def subscribe(self, key: str, tag: str = "msg"):
        self.subs.append(self.session.declare_subscriber(key, self.inbox.callback(tag)))

    def wait_for(self, predicate, timeout: float):
        """The first decoded JSON message for which ``predicate`` holds."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            item = self.inbox.get(0.1)
            if item is None:
                continue
            try:
                msg = json.loads(item[2])
            except ValueError:
                continue
            if predicate(item[1], msg):
                return msg
        raise TimeoutError("no matching message")

    def close(self):
        for s in self.subs:
            s.undeclare()
        self.session.close()


CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync"]


def chromium(url: str, *args: str, wrap=(), budget_ms: int = 3000, timeout: float = 60):
    """Headless Chromium (Debian's package) on ``url`` with a fresh profile: returns the
    completed process (``--dump-dom`` prints the DOM after the page's scripts ran)."""
    import shutil
    import tempfile

    exe = shutil.which("chromium")
    assert exe, "chromium is missing (bash tests/run installs it)"
    with tempfile.TemporaryDirectory() as profile:
        return subprocess.run([*wrap, exe, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                               f"--virtual-time-budget={budget_ms}", *args, url],
                              capture_output=True, text=True, timeout=timeout)
