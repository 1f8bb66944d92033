"""Live metrics for Prometheus: what a run's bus messages say, as OpenMetrics text.

``RunMetrics`` is fed the run's messages as they come (``take(key, payload)``: the fusion's
estimates and everyone's events; ``recorder_status``: the recorder's answers) and serves,
each labelled ``run``:

- ``swarm_step`` (gauge), ``swarm_members`` (gauge), ``swarm_leader_term`` (gauge): the
  latest estimate's step, member count and leader's term (0: one fusion, no etcd);
- ``swarm_step_seconds`` (histogram): the time between the estimates of two successive
  steps (their ``t_wall``, the fusion's clock);
- ``swarm_samples_fused_total``: samples fused, over the steps (each step counted once: a
  repeated tick is not counted again);
- ``swarm_samples_rejected_total{kind}``: the fusion's gate counts (cumulative in every
  estimate; a restarted fusion's start again from 0 and are added to the earlier ones),
  every kind of ``fusion.gate.REJECT_KINDS`` from 0;
- ``swarm_faults_active{kind}``: scheduled faults whose window is open (a ``fault`` event of
  the launcher with a window, until the ``heal`` of the same index), every kind seen so far;
- ``swarm_recorder_lag_seconds``: how long the oldest message this process saw (an estimate,
  an event) has been waiting for the recorder to record it, 0 when the recorder's last
  answer covers everything seen (its ``max_seq`` of each sender); once the recorder has not
  answered for ``ANSWER_STALE_S``, it grows at every scrape;
- ``swarm_messages_lost_total``: set once, at the end, from the run's loss report (what the
  recording lacks of what was sent): during a run nothing is certainly lost, since what a
  recorder missed live can still be backfilled.

``FusionCollector`` and ``RecorderCollector`` are a fusion's and a recorder's own (a
multi-host run: each serves on its host); ``serve`` starts prometheus-client's own HTTP
server (a daemon thread) on a registry.
"""

from __future__ import annotations

import json
import threading
import time
from collections import deque

from prometheus_client import CollectorRegistry, Histogram
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily

from fusion.gate import REJECT_KINDS

STEP_BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0)
ANSWER_STALE_S = 2.0  # a recorder silent this long: its lag is measured at every scrape
SEEN_KEPT = 10000  # messages kept per sender while the recorder's answers do not cover them
# every metric any collector here serves (the dashboard names only these)
METRICS = ("swarm_step", "swarm_step_seconds", "swarm_samples_fused_total",
           "swarm_samples_rejected_total", "swarm_messages_lost_total", "swarm_faults_active",
           "swarm_leader_term", "swarm_members", "swarm_recorder_lag_seconds",
           "swarm_recorder_messages_total", "swarm_recorder_queued")


def gauge(name: str, doc: str, run: str, value, labels=None):
    g = GaugeMetricFamily(name, doc, labels=["run", *(labels or {})])
    g.add_metric([run, *(labels or {}).values()], value)
    return g


class RunMetrics:
    """One run's metrics from its bus messages (``run`` None: the first run seen). Fed from
    any thread; scraped from prometheus-client's."""

    def __init__(self, run: str | None = None):
        self.run = run
        self.lock = threading.Lock()
        self.registry = CollectorRegistry()
        self.step_seconds = Histogram("swarm_step_seconds", "time between the estimates of "
                                      "two successive steps (the fusion's clock)", ["run"],
                                      registry=self.registry, buckets=STEP_BUCKETS)
        self.step = self.members = self.term = None
        self.fused = 0
        self.counted_step = 0  # the last step whose fused samples are counted
        self.last_t: tuple[int, float] | None = None  # (step, t_wall) of the latest estimate
        self.rejected: dict[str, int] = {}  # the latest estimate's counts
        self.rejected_before: dict[str, int] = {}  # of fusions before a restart
        self.open: dict[int, str] = {}  # fault index -> kind, window open
        self.kinds: set[str] = set()
        self.lost = 0
        self.lag: float | None = None
        self.answered_at: float | None = None  # when the recorder last answered
        self.seen: dict[str, deque] = {}  # sender -> (seq, time seen), not yet recorded
        self.registry.register(self)

    # -- in -----------------------------------------------------------------------------------
    def take(self, key: str, payload: bytes, now: float | None = None) -> None:
        """A bus message of the run (others are ignored)."""
        parts = key.split("/")
        if len(parts) < 3 or parts[0] != "swarm" or parts[2:] not in (["fusion", "estimate"],
                                                                      ["event"]):
            return
        try:
            msg = json.loads(payload)
        except ValueError:
            return
        if not isinstance(msg, dict):
            return
        with self.lock:
            if self.run is None:
                self.run = parts[1]
            if parts[1] != self.run or msg.get("run") != self.run:
                return
            if isinstance(msg.get("sender"), str) and isinstance(msg.get("seq"), int):
                self.seen.setdefault(msg["sender"], deque(maxlen=SEEN_KEPT)).append(
                    (msg["seq"], time.time() if now is None else now))
            try:
                (self._estimate if parts[2] == "fusion" else self._event)(msg)
            except (TypeError, ValueError, AttributeError):
                pass  # a malformed message counts for nothing

    def _estimate(self, est: dict) -> None:
        if est.get("sender") != "fusion":
            return
        step = int(est["step"])
        self.step, self.members = step, len(est.get("members", []))
        self.term = int(est.get("term", 0))
        t = float(est.get("t_wall", 0.0))
        if self.last_t is not None and step == self.last_t[0] + 1 and t >= self.last_t[1]:
            self.step_seconds.labels(self.run).observe(t - self.last_t[1])
        if self.last_t is None or step != self.last_t[0]:
            self.last_t = (step, t)
        if step > self.counted_step:
            self.fused += len(est.get("fused", []))
            self.counted_step = step
        counts = {str(k): int(v) for k, v in dict(est.get("rejected", {})).items()}
        if any(counts.get(k, 0) < v for k, v in self.rejected.items()):
            for k, v in self.rejected.items():  # a new fusion's gate: its counts start at 0
                self.rejected_before[k] = self.rejected_before.get(k, 0) + v
        self.rejected = counts

    def _event(self, ev: dict) -> None:
        if ev.get("sender") != "launcher" or ev.get("kind") not in ("fault", "heal"):
            return
        detail = ev.get("detail") or {}
        index, kind = detail.get("index"), detail.get("action")
        if not isinstance(index, int) or not isinstance(kind, str):
            return  # (a child that died, said as a fault: no window, no heal)
        self.kinds.add(kind)
        entry = detail.get("entry") or {}
        if ev["kind"] == "heal":
            self.open.pop(index, None)
        elif entry.get("until_step") is not None or entry.get("for_s") is not None:
            self.open[index] = kind

    def recorder_status(self, status: dict | None, now: float | None = None) -> None:
        """The recorder's answer to a status query (None: no answer): what it has recorded
        of each sender (``max_seq``) against what this process saw."""
        now = time.time() if now is None else now
        with self.lock:
            if status is not None:
                max_seq = status.get("max_seq") or {}
                for sender, seen in self.seen.items():
                    top = max_seq.get(sender, 0)
                    while seen and seen[0][0] <= top:
                        seen.popleft()
                self.answered_at = now
            if self.answered_at is not None:
                self.lag = self.waiting_since(now)

    def waiting_since(self, now: float) -> float:
        """How long the oldest message seen and not yet known recorded has waited."""
        oldest = [seen[0][1] for seen in self.seen.values() if seen]
        return max(now - min(oldest), 0.0) if oldest else 0.0

    def lag_at(self, now: float) -> float | None:
        """The recorder's lag: as of its last answer, or, when it has not answered for
        ``ANSWER_STALE_S``, growing with every message seen since (None: no answer yet)."""
        if self.answered_at is not None and now - self.answered_at > ANSWER_STALE_S:
            return self.waiting_since(now)
        return self.lag

    def set_lost(self, lost: int) -> None:
        """The run's loss report, at its end."""
        with self.lock:
            self.lost = int(lost)

    # -- out ----------------------------------------------------------------------------------
    def describe(self):
        return []  # (the families are only known when collected)

    def collect(self):
        with self.lock:
            run = self.run or ""
            rejected = {k: self.rejected_before.get(k, 0) + self.rejected.get(k, 0)
                        for k in {*REJECT_KINDS, *self.rejected, *self.rejected_before}}
            open_by = {k: sum(1 for v in self.open.values() if v == k) for k in self.kinds}
            values = (self.step, self.members, self.term, self.fused, self.lost,
                      self.lag_at(time.time()))
        step, members, term, fused, lost, lag = values
        if step is not None:
            yield gauge("swarm_step", "the latest estimate's step", run, step)
            yield gauge("swarm_members", "UAVs in the latest estimate", run, members)
            yield gauge("swarm_leader_term", "the leader's term (0: one fusion, no etcd)",
                        run, term)
        yield counter("swarm_samples_fused", "samples fused, over the steps", run, fused)
        c = CounterMetricFamily("swarm_samples_rejected", "inputs the fusion's gate rejected",
                                labels=["run", "kind"])
        for kind, n in sorted(rejected.items()):
            c.add_metric([run, kind], n)
        yield c
        yield counter("swarm_messages_lost", "messages sent and not recorded (set at the "
                      "end, from the run's loss report)", run, lost)
        g = GaugeMetricFamily("swarm_faults_active", "scheduled faults whose window is open",
                              labels=["run", "kind"])
        for kind, n in sorted(open_by.items()):
            g.add_metric([run, kind], n)
        yield g
        if lag is not None:
            yield gauge("swarm_recorder_lag_seconds", "how long the oldest message seen has "
                        "waited for the recorder (0: it has everything seen)", run, lag)


def counter(name: str, doc: str, run: str, value):
    c = CounterMetricFamily(name, doc, labels=["run"])
    c.add_metric([run], value)
    return c


def read_safely(read, default):
    """``read()`` of another thread's state (a dict it may be changing): retried once."""
    for _ in range(3):
        try:
            return read()
        except RuntimeError:  # dictionary changed size during iteration
            continue
    return default


class FusionCollector:
    """A fusion's own metrics (``swarm fusion --metrics``), exact: its step, members, term,
    its gate's counts and the samples it fused."""

    def __init__(self, service):
        self.svc = service

    def describe(self):
        return []

    def collect(self):
        s = self.svc
        run = s.run
        yield gauge("swarm_step", "the fusion's step", run, s.step)
        yield gauge("swarm_members", "the fusion's members", run, len(s.intake.members))
        yield gauge("swarm_leader_term", "the leader's term (0: one fusion)", run, s.term)
        yield counter("swarm_samples_fused", "samples fused", run, s.fused_total)
        c = CounterMetricFamily("swarm_samples_rejected", "inputs the fusion's gate rejected",
                                labels=["run", "kind"])
        counts = read_safely(lambda: dict(s.intake.gate.counts), {})
        for kind in sorted({*REJECT_KINDS, *counts}):
            c.add_metric([run, kind], counts.get(kind, 0))
        yield c


class RecorderCollector:
    """A recorder's own metrics (``swarm record --metrics``): what it recorded, what waits in
    its queue, and its lag: how long ago the last message it wrote arrived, while messages
    wait behind it (an upper bound of the oldest one's wait; 0 with an empty queue)."""

    def __init__(self, loop, run: str | None):
        self.loop, self.run = loop, run or ""

    def describe(self):
        return []

    def collect(self):
        loop = self.loop
        queued = loop.q.qsize()
        arrived = loop.last_arrival_ns
        lag = (max(time.time_ns() - arrived, 0) / 1e9) if queued and arrived else 0.0
        yield counter("swarm_recorder_messages", "messages recorded", self.run,
                      loop.rec.messages)
        yield gauge("swarm_recorder_queued", "messages waiting to be written", self.run,
                    queued)
        yield gauge("swarm_recorder_lag_seconds", "how long the oldest waiting message has "
                    "waited, at most", self.run, lag)


class Served:
    """prometheus-client's HTTP server for one registry, in a daemon thread."""

    def __init__(self, registry, host: str, port: int):
        from prometheus_client import start_http_server

        self.server, self.thread = start_http_server(port, host, registry=registry)

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()
        self.thread.join(5.0)


def collector_registry(collector) -> CollectorRegistry:
    registry = CollectorRegistry()
    registry.register(collector)
    return registry
