"""A run's live metrics (``swarm run --metrics HOST:PORT``), a ``Mission`` component: served
from the run's announcement until the command has printed its summary, fed by the bus watch
(the fusion's estimates, everyone's events) and by the recorder's status, asked every second.
What each metric means: ``logs.live_metrics``."""

from __future__ import annotations

import threading

PROBE_EVERY_S = 1.0  # the recorder's status is asked this often (its lag's resolution)


class RecorderProbe:
    """Asks the recorder for its status every ``every_s`` in a daemon thread and tells
    ``metrics`` (None when it does not answer)."""

    def __init__(self, session, key: str, metrics, every_s: float = PROBE_EVERY_S):
        self.session, self.key, self.metrics, self.every_s = session, key, metrics, every_s
        self.stopping = threading.Event()
        self.thread = threading.Thread(target=self.loop, name="metrics-recorder-probe",
                                       daemon=True)
        self.thread.start()

    def loop(self) -> None:
        from swarm.runtime.watch import recorder_status

        while not self.stopping.wait(self.every_s):
            self.metrics.recorder_status(recorder_status(self.session, self.key, timeout=1.0))

    def stop(self) -> None:
        self.stopping.set()
        self.thread.join(5.0)


class LiveMetrics:
    """A run's metrics server (``--metrics HOST:PORT``, None: none), a ``Mission``
    component: ``human`` is where it says its address."""

    def __init__(self, run_id: str, address: str | None, human):
        self.run_id, self.address, self.human = run_id, address, human
        self.metrics = self.served = self.probe = None

    def serve(self) -> None:
        """The server up (checked by the command; one line if taken since)."""
        if not self.address:
            return
        from logs.live_metrics import RunMetrics, Served
        from swarm.kernel.errors import UsageError

        self.metrics = RunMetrics(self.run_id)
        host, _, port = self.address.rpartition(":")
        try:
            self.served = Served(self.metrics.registry, host, int(port))
        except OSError as exc:
            raise UsageError(f"--metrics {self.address}: {exc.strerror or exc}") from None
        print(f"metrics: http://{self.address}/metrics (Prometheus; run=\"{self.run_id}\")",
              file=self.human, flush=True)

    def watch(self, watch, session, status_key: str) -> None:
        """Once the recorder is up: the bus ``watch`` feeds the metrics, the probe asks the
        recorder's status on ``session``."""
        if self.metrics is None:
            return
        watch.feed(self.metrics)
        self.probe = RecorderProbe(session, status_key, self.metrics)

    def stop_probe(self) -> None:
        """Before the session closes."""
        if self.probe is not None:
            self.probe.stop()
            self.probe = None

    def close(self) -> None:
        """At the command's end (after its summary: the loss report's count is served)."""
        self.stop_probe()
        if self.served is not None:
            self.served.close()
            self.served = None
