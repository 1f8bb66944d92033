"""A zygote: one process that imports what a UAV needs once, then forks every UAV from itself.

A UAV started as a fresh interpreter holds ~22 MB PSS of its own (Python, numpy, Zenoh, each
imported again); forked from a zygote that imported them, its pages are the zygote's, shared
copy-on-write, until written (measured idle: 4 MB PSS a UAV instead of 20). That is what lets
a thousand UAV processes fit on one machine. Each forked UAV is still its own OS process, in
its own session and process group, with its own Zenoh session (opened after the fork: the
zygote never opens one, and refuses to fork once it has a second thread, since a fork copies
only the calling thread).

    python -m swarm.commands.zygote --run-id RUN     (started by the launcher, dies with it)

Lines of JSON: in on stdin ``{"argv": [...], "env": {...}, "log": PATH, "name": NAME}``
(fork ``swarm ARGV`` with that environment, its output appended to PATH); out on stdout
``{"pid": PID}`` for each request in order, and ``{"exit": PID, "code": CODE}`` when a child
ends (CODE as ``Popen.returncode``: negative for a signal). The zygote ends when its stdin
closes, after its children.
"""

from __future__ import annotations

import json
import os
import select
import signal
import sys
import time

from swarm.runtime.launcher import PARENT_ENV, as_child

# (numpy.random and the TOML reader were imported again by every forked UAV: ~23 ms of CPU
# and ~4 MB of its own memory each)
PRELOAD = ("numpy", "numpy.random", "zenoh", "msgspec", "agents.uav", "swarm.commands.services",
           "swarm.kernel.scenario", "swarm.kernel.toml_files", "swarm.kernel.specs")  # + swarm.cli


PARSER = None  # the command line's parser, built once before any fork

# A forked UAV runs at this niceness: the many (hundreds of UAVs, a few ms of work a step
# each) yield to the few that every step waits on (fusion, recorder, router) and to the
# zygote and launcher forking the next wave. Nice only weighs one process against another:
# at 5, a wave of 100 starting UAVs still outweighed the zygote 30 to 1 and each fork took
# 25-60 ms. At N = 1000 on 2 cores (swarm bench --only scale, a run each): nice 5 took the
# fusion's part of a step 272 -> 233 ms and the first step 56 -> 39 s; nice 19, with the
# preloads above, the first step 41 -> 21 s.
UAV_NICE = 19


def preload() -> None:
    import importlib

    global PARSER
    for name in PRELOAD:
        importlib.import_module(name)
    from swarm.cli import build_parser

    PARSER = build_parser()


def single_threaded() -> bool:
    return len(os.listdir("/proc/self/task")) == 1


def set_name(name: str) -> None:
    """The forked child's name in ps and /proc/PID/comm (its cmdline stays the zygote's)."""
    import ctypes

    PR_SET_NAME = 15
    ctypes.CDLL("libc.so.6").prctl(PR_SET_NAME, name.encode()[:15], 0, 0, 0)


def become(req: dict, wake_fds) -> None:
    """In the forked child: a UAV process as if started by the launcher; never returns."""
    code = 1
    try:
        os.setsid()  # its own process group: the launcher signals it as it would a spawned one
        signal.set_wakeup_fd(-1)
        for fd in wake_fds:
            os.close(fd)
        for sig in (signal.SIGCHLD, signal.SIGTERM):
            signal.signal(sig, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        set_name(req.get("name", "uav"))
        os.nice(UAV_NICE)
        null = os.open(os.devnull, os.O_RDONLY)
        log = os.open(req["log"], os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        os.dup2(null, 0)
        os.dup2(log, 1)
        os.dup2(log, 2)
        os.close(null)
        os.close(log)
        os.environ.clear()
        os.environ.update(req["env"])
        os.environ[PARENT_ENV] = str(os.getppid())  # it dies with the zygote, which dies
        sys.argv = ["swarm", *req["argv"]]  # with the launcher
        from swarm.cli import main

        code = main(req["argv"], PARSER)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except BaseException:
        import traceback

        traceback.print_exc()
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


class ZygoteLoop:
    """The zygote's loop: requests in, forks, exits reported."""

    def __init__(self) -> None:
        self.children: set[int] = set()
        self.buffer = b""
        self.wake_r, self.wake_w = os.pipe()
        os.set_blocking(self.wake_w, False)
        signal.set_wakeup_fd(self.wake_w)
        signal.signal(signal.SIGCHLD, lambda *_: None)  # (the wakeup fd does the work)

    def say(self, msg: dict) -> None:
        os.write(1, (json.dumps(msg) + "\n").encode())

    def fork(self, req: dict) -> None:
        if not single_threaded():  # a fork of a threaded process may hold a lock forever
            raise SystemExit("swarm zygote: a second thread started; refusing to fork")
        pid = os.fork()
        if pid == 0:
            become(req, (self.wake_r, self.wake_w))
        self.children.add(pid)
        self.say({"pid": pid})

    def reap(self) -> None:
        while self.children:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                return
            if pid == 0:
                return
            self.children.discard(pid)
            self.say({"exit": pid, "code": os.waitstatus_to_exitcode(status)})

    def serve(self) -> None:
        while True:
            ready, _, _ = select.select([0, self.wake_r], [], [])
            if self.wake_r in ready:
                os.read(self.wake_r, 4096)
            self.reap()
            if 0 in ready:
                data = os.read(0, 65536)
                if not data:
                    break
                self.buffer += data
                while b"\n" in self.buffer:
                    line, self.buffer = self.buffer.split(b"\n", 1)
                    self.fork(json.loads(line))
        self.finish()

    def finish(self) -> None:
        """stdin closed: the launcher is done with us. Children still running are stopped
        (the launcher stops them first; this is for a launcher that could not)."""
        for pid in list(self.children):
            for sig in (signal.SIGCONT, signal.SIGTERM):
                try:
                    os.killpg(pid, sig)
                except ProcessLookupError:
                    pass
        end = time.monotonic() + 10.0
        while self.children and time.monotonic() < end:
            select.select([self.wake_r], [], [], 0.5)
            self.reap()
        for pid in list(self.children):  # (one that ignored SIGTERM)
            try:
                os.killpg(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def main() -> int:
    as_child()  # dies with the launcher; its children die with it (PR_SET_PDEATHSIG)
    preload()
    if not single_threaded():
        print("swarm zygote: importing the UAV's modules started a thread; cannot fork",
              file=sys.stderr)
        return 1
    ZygoteLoop().serve()
    return 0


if __name__ == "__main__":
    sys.exit(main())
