"""``python -m swarm.bench.bare_lag ENDPOINT RUN_ID OUT.json``: a bare subscriber beside a
run, the floor under the recorder's lag. Its callback keeps each sample's and estimate's
arrival time and bytes, nothing else; on SIGTERM it writes how long after its sender stamped
it (``t_wall``) each arrived: {"messages", "median_ms", "p95_ms"}. What any Python
subscriber of this machine hears at that moment of the run, so that the recorder's own part
of its lag is the ratio of the two (``swarm bench --only scale``).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time


class BareSubscriber:
    """This program beside a run: the run is given ``listen`` (its router's endpoint for
    us); ``stop`` ends it and returns what it measured (None if it wrote nothing)."""

    def __init__(self, out: str, run_id: str) -> None:
        from swarm.kernel.bus import free_port

        endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.listen = ["--listen", endpoint]
        self.path = os.path.join(out, f"{run_id}.bare.json")
        self.proc = subprocess.Popen([sys.executable, "-m", __name__, endpoint, run_id,
                                      self.path], stdout=subprocess.DEVNULL)

    def stop(self) -> dict | None:
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            return None
        try:
            with open(self.path) as fh:
                return json.load(fh)
        except (OSError, ValueError):
            return None


def main(argv: list[str]) -> int:
    import numpy as np

    from swarm.kernel.bus import make_config, open_session
    from swarm.kernel.errors import UsageError

    endpoint, run_id, out = argv
    arrived: list[tuple[float, bytes]] = []

    def heard(sample) -> None:
        arrived.append((time.time(), sample.payload.to_bytes()))  # (decoded afterwards)

    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    session = None
    while session is None and not done.is_set():  # (until the run's router is up, or told)
        try:
            session = open_session(make_config("client", connect=[endpoint]), retries=0.0)
        except UsageError:
            done.wait(0.2)
    if session is not None:
        subs = [session.declare_subscriber(f"swarm/{run_id}/{key}", heard)
                for key in ("uav/*/rss", "fusion/estimate")]
        done.wait()
        for sub in subs:
            sub.undeclare()
        session.close()
    lag = np.array([t - json.loads(data)["t_wall"] for t, data in arrived])
    with open(out, "w") as fh:
        json.dump({"messages": int(lag.size),
                   "median_ms": float(np.median(lag)) * 1e3 if lag.size else None,
                   "p95_ms": float(np.percentile(lag, 95)) * 1e3 if lag.size else None}, fh)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
