"""``python -m swarm.bench.bare_swarm N STEPS OUT.json``: the machine's floor under a
lockstep swarm of N processes, beside which the scale rows' step and start are read.

N processes forked from this one (at the forked UAVs' niceness), each with its own Zenoh
session to a router of its own (``swarm router``), each answering a tick on its own key with
one 200-byte sample, handed from Zenoh's callback to its main thread through a queue as a UAV
does; a driver ticks all N (one put each, as the fusion sends its waypoints) and waits for
the N answers, STEPS times. Nothing else runs: no fusion, estimator, planner, recorder.
Writes {"n", "up_s" (from the first fork to every process answering), "step_s" (median),
"steps"}; {"error": ...} and exit 1 when it could not.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import statistics
import subprocess
import sys
import threading
import time

from swarm.kernel.bus import free_port, make_config, open_session, reliable_publisher

SAMPLE = b"x" * 200  # (an RssSample's JSON is ~230 bytes)
END = b"end"
UP_S = 120.0  # every process answering by then, or the floor is not measured
STEP_S = 60.0
NICE = 19  # a forked UAV's (swarm.commands.zygote.UAV_NICE; a test holds them equal)


def bare_swarm(n: int, steps: int, out_dir: str) -> dict | None:
    """This program's figures for ``n`` processes and ``steps`` steps (None: it failed)."""
    from swarm.kernel.interpreter import python_module

    path = os.path.join(out_dir, f"bare-swarm-{n}.json")
    try:
        subprocess.run([*python_module(__name__), str(n), str(steps), path],
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                       timeout=UP_S + steps * STEP_S)
        with open(path) as fh:
            got = json.load(fh)
    except (OSError, ValueError, subprocess.TimeoutExpired):
        return None
    return None if "error" in got else got


def member(j: int, endpoint: str) -> None:
    """A forked process: answer each tick on ``bare/J/tick`` with a sample until told to end."""
    from swarm.runtime.launcher import die_with_parent

    die_with_parent()
    os.nice(NICE)
    session = open_session(make_config("client", connect=[endpoint]), retries=UP_S)
    pub = reliable_publisher(session, f"bare/{j}/sample")  # (as a UAV's, and the fusion's)
    inbox: queue.Queue = queue.Queue()
    sub = session.declare_subscriber(f"bare/{j}/tick", lambda s: inbox.put(s.payload.to_bytes()))
    while inbox.get() != END:
        pub.put(SAMPLE)
    sub.undeclare()
    session.close()


class Driver:
    """The ticks out, the answers counted."""

    def __init__(self, session, n: int) -> None:
        self.n, self.heard, self.count = n, set(), 0
        self.changed = threading.Condition()
        self.sub = session.declare_subscriber("bare/*/sample", self.on_sample)
        self.pubs = [reliable_publisher(session, f"bare/{j}/tick") for j in range(n)]

    def on_sample(self, sample) -> None:
        with self.changed:
            self.count += 1
            self.heard.add(str(sample.key_expr))
            self.changed.notify()

    def wait_up(self, deadline: float) -> bool:
        """Tick, each second, those not heard yet (a tick before a member subscribed is lost)."""
        while len(self.heard) < self.n and time.monotonic() < deadline:
            for j, pub in enumerate(self.pubs):
                if f"bare/{j}/sample" not in self.heard:
                    pub.put(b"tick")
            with self.changed:
                self.changed.wait_for(lambda: len(self.heard) == self.n, 1.0)
        return len(self.heard) == self.n

    def step(self) -> float | None:
        """One lockstep step's time: every member ticked, every answer in (None: not all)."""
        with self.changed:
            self.count = 0
        t = time.monotonic()
        for pub in self.pubs:
            pub.put(b"tick")
        with self.changed:
            if not self.changed.wait_for(lambda: self.count >= self.n, STEP_S):
                return None
        return time.monotonic() - t


def measure(n: int, steps: int, endpoint: str, children: list[int]) -> dict:
    started = time.monotonic()
    for j in range(n):  # (before this process opens a session: a fork copies no threads)
        pid = os.fork()
        if pid == 0:
            try:
                member(j, endpoint)
            finally:
                os._exit(0)
        children.append(pid)
    session = open_session(make_config("client", connect=[endpoint]), retries=UP_S)
    try:
        driver = Driver(session, n)
        if not driver.wait_up(started + UP_S):
            return {"error": f"{len(driver.heard)} of {n} processes answered in {UP_S:g} s"}
        up_s = time.monotonic() - started
        times = [driver.step() for _ in range(steps)]
        if None in times:
            return {"error": f"a step's answers did not all come within {STEP_S:g} s"}
        for pub in driver.pubs:
            pub.put(END)
        return {"n": n, "up_s": up_s, "step_s": statistics.median(times), "steps": steps}
    finally:
        session.close()


def main(argv: list[str]) -> int:
    from swarm.kernel.interpreter import swarm_command
    from swarm.runtime.launcher import PARENT_ENV

    n, steps, out = int(argv[0]), int(argv[1]), argv[2]
    endpoint = f"tcp/127.0.0.1:{free_port()}"

    router = subprocess.Popen([*swarm_command(), "router", "--listen", endpoint],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              env={**os.environ, PARENT_ENV: str(os.getpid())})  # (dies with us)
    children: list[int] = []
    got = {"error": "interrupted"}
    try:
        got = measure(n, steps, endpoint, children)
    except Exception as exc:  # (a line for the caller, the members stopped below)
        got = {"error": f"{type(exc).__name__}: {exc}"}
    finally:
        for pid in children:  # (those that ended already: nothing to stop)
            if "error" in got:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            os.waitpid(pid, 0)
        router.terminate()
        router.wait()
    with open(out, "w") as fh:
        json.dump(got, fh)
    return 1 if "error" in got else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
