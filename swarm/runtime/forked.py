"""The launcher's side of a zygote (``swarm.commands.zygote``): UAV processes forked from it,
each handed back as a ``ForkedProcess`` that the launcher treats as it treats a ``Popen``
(pid, poll, wait, returncode): the zygote, their parent, reports how each one ended.
"""

from __future__ import annotations

import json
import os
import subprocess
import threading

from swarm.kernel.errors import SwarmError
from swarm.kernel.interpreter import python_module


class ForkedProcess:
    """A process forked by the zygote: what the launcher needs of a ``Popen`` (it signals
    a child's process group itself, ``Child.signal``). Its pid is the zygote's answer to the
    ``index``-th request, waited for when first asked: the launcher writes the next request
    while the zygote forks (a round trip each held the forks of a 1000-UAV start to ~60 a
    second, half of it the zygote waiting for the launcher)."""

    def __init__(self, index: int, zygote: "Zygote", name: str) -> None:
        self.index, self.zygote, self.name = index, zygote, name
        self._pid: int | None = None

    @property
    def pid(self) -> int:
        if self._pid is None:
            self._pid = self.zygote.pid_of(self.index, self.name)
        return self._pid

    @property
    def args(self) -> list[str]:
        return ["(forked)", str(self.pid)]

    @property
    def returncode(self):
        return self.zygote.exit_code(self.pid)

    def poll(self):
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if not self.zygote.wait_exit(self.pid, timeout):
            raise subprocess.TimeoutExpired(self.args, timeout)
        return self.returncode


class Zygote:
    """A running zygote process: ``fork(argv, env, log)`` returns a ``ForkedProcess``."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.proc = proc
        self.codes: dict[int, int] = {}
        self.pids: list[int] = []
        self.changed = threading.Condition()
        self.lock = threading.Lock()  # one request at a time: answers come back in order
        self.asked = 0
        self.gone = False
        threading.Thread(target=self.listen, daemon=True, name="zygote").start()

    @classmethod
    def start(cls, run_id: str, env: dict, log_path) -> "Zygote":
        # numpy's BLAS would start a worker thread at import; a UAV's 2 x 2 algebra needs
        # none, and the zygote must stay single-threaded to fork
        env = dict(env, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
        with open(log_path, "ab") as log:
            proc = subprocess.Popen([*python_module("swarm.commands.zygote"), "--run-id",
                                     run_id], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                    stderr=log, env=env, start_new_session=True)
        return cls(proc)

    def listen(self) -> None:
        for line in self.proc.stdout:
            msg = json.loads(line)
            with self.changed:
                if "exit" in msg:
                    self.codes[msg["exit"]] = msg["code"]
                else:
                    self.pids.append(msg["pid"])
                self.changed.notify_all()
        with self.changed:
            self.gone = True
            self.changed.notify_all()

    def fork(self, name: str, argv: list[str], env: dict, log_path) -> ForkedProcess:
        """Ask for a fork (answered in order: the n-th pid is the n-th request's)."""
        req = json.dumps({"argv": argv, "env": env, "log": str(log_path), "name": name})
        with self.lock:
            try:
                self.proc.stdin.write(req.encode() + b"\n")
                self.proc.stdin.flush()
            except (BrokenPipeError, ValueError):
                raise SwarmError(f"the zygote exited (code {self.proc.poll()}) before "
                                 f"forking {name}: see the run's log") from None
            self.asked += 1
            return ForkedProcess(self.asked - 1, self, name)

    def pid_of(self, index: int, name: str, timeout: float = 30.0) -> int:
        with self.changed:
            self.changed.wait_for(lambda: len(self.pids) > index or self.gone, timeout)
            if len(self.pids) <= index:
                raise SwarmError(f"the zygote did not fork {name} (it exited with "
                                 f"{self.proc.poll()}): see the run's log")
            return self.pids[index]

    def exit_code(self, pid: int):
        """How the child ended; None while it runs. With the zygote gone its children went
        too (they die with it): one not reported is gone with it (code -9) once /proc says so.
        Without the lock while the zygote runs: the launcher asks it of a thousand children
        several times a second, and a dict's get is atomic."""
        code = self.codes.get(pid)
        if code is not None or not self.gone:
            return code
        with self.changed:
            if pid in self.codes:
                return self.codes[pid]
            if not os.path.exists(f"/proc/{pid}"):
                self.codes[pid] = -9
                return -9
        return None

    def wait_exit(self, pid: int, timeout: float | None) -> bool:
        import time

        end = None if timeout is None else time.monotonic() + timeout
        with self.changed:
            self.changed.wait_for(lambda: pid in self.codes or self.gone, timeout)
        while self.exit_code(pid) is None:  # (only with the zygote gone: its orphans)
            if end is not None and time.monotonic() >= end:
                return False
            time.sleep(0.05)
        return True

    def close(self) -> None:
        """No more forks: the zygote stops its children still running, then ends."""
        try:
            self.proc.stdin.close()
        except OSError:
            pass
