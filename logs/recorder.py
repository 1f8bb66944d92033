"""``swarm record``: every message on the bus to an MCAP file.

One MCAP channel per key, payload bytes unchanged, ``log_time`` = receive time and
``publish_time`` = the sender's Zenoh timestamp, a per-channel sequence, the JSON Schema of
each message kind (schema encoding ``jsonschema``, message encoding ``json``) and the run's
metadata. zstd chunks, closed and flushed to disk every half second, so a crash loses at
most the last second; SIGINT/SIGTERM finish a valid file (summary and footer).

Liveliness changes are recorded too, on ``swarm/<run>/alive/<role>/<id>`` as
``{"alive": true|false}``. The recorder answers ``swarm/<run>/recorder/status`` queries
with what it has so far, which ``swarm run`` uses to know that nothing is still in flight.
"""

from __future__ import annotations

import json
import os
import queue
import time
from pathlib import Path

from logs.backfill import BACKFILLED, RunMemory, backfill_messages, identity, read_request
from logs.mcap_writer import McapRecorder, written
from swarm import __version__
from swarm.kernel.bus import asked_uav, read_upto
from swarm.kernel.keys import Keys
from swarm.kernel.messages import kind_of_key, read_stamp


def run_metadata(scenario, run_id: str, extra: dict | None = None) -> dict[str, dict[str, str]]:
    import platform

    import msgspec
    import numpy

    from swarm.kernel.scenario import to_toml

    versions = {"swarm": __version__, "python": platform.python_version(),
                "numpy": numpy.__version__, "msgspec": msgspec.__version__}
    try:
        from importlib.metadata import version

        versions["eclipse-zenoh"] = version("eclipse-zenoh")
        versions["mcap"] = version("mcap")
    except Exception:
        pass
    run = {"run_id": run_id, "seed": str(scenario.run.seed), "steps": str(scenario.run.steps),
           "uavs": str(scenario.uavs.count)}
    run.update({k: str(v) for k, v in (extra or {}).items()})
    return {"swarm.run": run, "swarm.scenario": {"toml": to_toml(scenario)},
            "swarm.versions": versions}


class BusRecorder:
    """The recorder's loop over a Zenoh session: bus messages (and liveliness changes) are
    queued by Zenoh's threads and written here, in one thread, with the queries it answers
    (its status, and its memory for a resuming fusion) and the backfills it is asked for."""

    def __init__(self, session, rec: McapRecorder, run_id: str | None):
        self.session, self.rec, self.run_id = session, rec, run_id
        self.keys = Keys.of_runs(run_id)  # what it records
        self.own = Keys(run_id) if run_id else Keys.whole_bus()  # its token and queryables
        self.q: queue.Queue = queue.Queue()  # (key, bytes, log ns, zenoh timestamp, origin)
        self.byes: set[str] = set()
        self.max_seq: dict[str, int] = {}  # the highest sequence number recorded of every sender
        self.flush_asked: queue.SimpleQueue = queue.SimpleQueue()  # from Zenoh's thread
        self.flushes: list = []  # (query, sender, seq, until) waiting: the loop's own
        self.kept = RunMemory()  # what a resuming fusion may ask us for
        self.held_before: set[str] = set()  # tokens alive at the end of the pieces before us
        self.seen_alive: set[str] = set()  # tokens our liveliness subscriber says are alive
        self.recorded: set[bytes] = set()  # identities of bus messages recorded
        self.backfills = 0  # backfills done
        self.answered = 0  # the number of the last backfill request done (the launcher waits)
        self.wanted: list[int] = []  # backfills asked for on control (after a cut or a pause)
        self.last_arrival_ns = 0  # when the last message written arrived (its metrics' lag)
        # a gap in a sender's numbers heard live: its journal is asked soon (the sender is
        # reachable again: a message of its came), not only when the launcher asks
        self.gap_at = 0.0
        self.gap_backfilled = 0.0

    # -- in -----------------------------------------------------------------------------------
    def on_sample(self, sample) -> None:
        self.q.put((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns(),
                    sample.timestamp, LIVE))

    def on_alive(self, sample) -> None:
        import zenoh

        alive = sample.kind != zenoh.SampleKind.DELETE
        (self.seen_alive.add if alive else self.seen_alive.discard)(str(sample.key_expr))
        self.q.put((str(sample.key_expr), json.dumps({"alive": alive}).encode(),
                    time.time_ns(), None, LIVE))

    def read_earlier(self, pieces) -> None:
        """The pieces of this run before us: what we need not record again, and what a
        resume may want."""
        from logs.reader import read_recording

        for earlier in pieces:
            for m in read_recording(earlier).messages:
                if kind_of_key(m.topic) in BACKFILLED:
                    self.recorded.add(identity(m.topic, m.data))
                    self.kept.take(kind_of_key(m.topic), m.data)
                elif "/alive/" in m.topic:
                    if b'"alive":true' in m.data.replace(b" ", b""):
                        self.held_before.add(m.topic)
                    else:
                        self.held_before.discard(m.topic)

    def end_gone_tokens(self, timeout: float = 3.0) -> None:
        """The tokens the pieces before us held that are gone now end here: the recording
        did not see when (in the gap), but it sees that they ended, so a UAV that died in
        the gap is not taken for alive ever after."""
        if not self.held_before:
            return
        # what the router answers now, and what our subscriber's history already said: a
        # token in either is alive (a first query of a new session may come back short)
        alive = {str(r.ok.key_expr) for r in
                 self.session.liveliness().get(self.keys.tokens, timeout=timeout)
                 if r.ok is not None} | set(self.seen_alive)
        for key in sorted(self.held_before - alive):
            self.q.put((key, json.dumps({"alive": False}).encode(), time.time_ns(), None, LIVE))

    def gap_due(self) -> bool:
        """A gap heard a moment ago, and no backfill of one in the last seconds (a lossy
        link makes many; each backfill asks every sender)."""
        now = time.monotonic()
        if not (self.run_id and self.gap_at and now - self.gap_at >= GAP_SETTLE_S
                and now - self.gap_backfilled >= GAP_EVERY_S):
            return False
        self.gap_at, self.gap_backfilled = 0.0, now
        return True

    def fill_gaps(self) -> None:
        """Queue what everyone kept that we have not recorded."""
        self.backfills += 1
        for key, payload, t_ns, ts in backfill_messages(self.session, self.keys):
            if identity(key, payload) not in self.recorded:
                self.q.put((key, payload, t_ns, ts, BACKFILL))

    # -- out ----------------------------------------------------------------------------------
    def write(self, item) -> None:
        from swarm.kernel.bus import timestamp_seconds

        key, payload, t_ns, ts, origin = item
        if "/recorder/" in key:
            return
        if origin == BACKFILL and identity(key, payload) in self.recorded:
            return  # a backfilled copy of what arrived live meanwhile
        secs = timestamp_seconds(ts)
        self.rec.add(key, payload, t_ns, int(secs * 1e9) if secs is not None else None)
        self.last_arrival_ns = t_ns
        self.note(key, payload, origin)

    def note(self, key: str, payload: bytes, origin: str) -> None:
        """What a recorded message tells the recorder: a sender's sequence, a copy not to
        record again, a backfill asked for live, a goodbye."""
        stamp = read_stamp(payload)
        last = self.max_seq.get(stamp.sender, 0) if stamp is not None else 0
        if stamp is not None and last < stamp.seq <= last + PLAUSIBLE_SEQ_JUMP:
            self.max_seq[stamp.sender] = stamp.seq
            if last and stamp.seq > last + 1 and origin == LIVE and not self.gap_at:
                self.gap_at = time.monotonic()  # something of theirs went by unheard
        kind = kind_of_key(key)
        if kind in BACKFILLED:
            self.recorded.add(identity(key, payload))
            self.kept.take(kind, payload)
        if kind == "control" and b'"backfill"' in payload and origin == LIVE:
            self.wanted.append(read_request(payload))  # (a backfilled one is history)
        if kind == "event" and b'"bye"' in payload:
            try:
                ev = json.loads(payload)
                if ev.get("kind") == "bye":
                    self.byes.add(ev.get("sender", ""))
            except (ValueError, AttributeError):
                pass

    def drain(self, wait_s: float, turn_s: float | None = None) -> None:
        """Write what is queued (waiting up to ``wait_s`` for a first item), for at most
        ``turn_s`` (None: until the queue is empty). A turn ends so that the loop answers
        its queries: at N = 2000, the goodbyes coming in over 22 s, the first UAVs' flushes
        went unanswered for 20 s about goodbyes recorded ~1 s after they were sent."""
        until = None if turn_s is None else time.monotonic() + turn_s
        try:
            self.write(self.q.get(timeout=wait_s) if wait_s else self.q.get_nowait())
            while until is None or time.monotonic() < until:
                self.write(self.q.get_nowait())
        except queue.Empty:
            pass

    def drain_queued(self) -> None:
        """Write what is queued now, not what comes while writing it (a sync asks for what
        arrived before it: a swarm still talking would keep it from its answer)."""
        try:
            for _ in range(self.q.qsize()):
                self.write(self.q.get_nowait())
        except queue.Empty:
            pass

    def status(self, path, uav: int | None = None) -> dict:
        """What is recorded so far; for ``uav`` (a starting UAV's ``?uav=J``), only how many
        messages and J's highest seq (the whole status names every sender and topic: a
        thousand starting UAVs each asking for it made the start O(N^2))."""
        if uav is not None:
            sender = f"uav/{uav}"
            return {"messages": self.rec.messages,
                    "max_seq": {sender: self.max_seq[sender]} if sender in self.max_seq else {}}
        return {"messages": self.rec.messages, "byes": sorted(self.byes), "path": str(path),
                "counts": dict(self.rec.counts), "max_seq": self.max_seq,
                "backfills": self.backfills, "answered": self.answered,
                "queued": self.q.qsize()}

    def on_flush(self, query) -> None:
        """``recorder/flush``: asked with a sender and its last seq (``swarm.kernel.bus.
        flush``'s ``upto``), answered once that message is here (Zenoh may deliver a query
        before a message put ahead of it on another key); without, at once, on Zenoh's own
        thread."""
        upto = read_upto(query.payload.to_bytes() if query.payload is not None else b"")
        if upto is None:
            query.reply(self.own.recorder_flush, b"")
        else:
            self.flush_asked.put((query, *upto, time.monotonic() + FLUSH_WAIT_S))

    def answer_flushes(self) -> None:
        """The waiting flushes whose message came (one never come: left to its asker's
        timeout); on the loop's thread, which alone keeps the waiting list."""
        waiting, self.flushes = self.flushes, []
        while True:
            try:
                waiting.append(self.flush_asked.get_nowait())
            except queue.Empty:
                break
        now = time.monotonic()
        for query, sender, seq, until in waiting:
            if self.max_seq.get(sender, 0) >= seq:
                query.reply(self.own.recorder_flush, b"")
            elif now < until:
                self.flushes.append((query, sender, seq, until))

    def serve(self, stop, path, ready=lambda: None) -> None:
        """Until stopped: write, flush every half second, do asked backfills, answer queries.
        ``ready()`` once its queryables are there (then its token says it is up: a flush
        asked as soon as the token was seen found no queryable yet)."""
        from swarm.kernel.bus import JSON

        k = self.own
        status_q = self.session.declare_queryable(k.recorder_status)
        history_q = self.session.declare_queryable(k.recorder_history)
        sync_q = self.session.declare_queryable(k.recorder_sync)
        flush_q = self.session.declare_queryable(k.recorder_flush, self.on_flush)
        try:
            ready()
            while not stop:
                with written(path):
                    self.drain(0.05, TURN_S)
                    self.rec.maybe_flush()
                self.answer_flushes()
                if self.wanted and self.run_id:
                    asked = max(self.wanted)
                    self.wanted.clear()
                    self.fill_gaps()
                    self.answered = asked
                elif self.gap_due():
                    self.fill_gaps()
                # every query waiting, not one a turn: a wave of 50 starting UAVs asks at
                # once, and one answer per 50 ms turn made the 1000th UAV wait ~50 s
                while (query := status_q.try_recv()) is not None:
                    query.reply(k.recorder_status, json.dumps(
                        self.status(path, asked_uav(query))).encode(), encoding=JSON)
                    del query
                while (query := history_q.try_recv()) is not None:
                    query.reply(k.recorder_history, self.kept.answer(), encoding=JSON)
                    del query
                while (query := sync_q.try_recv()) is not None:
                    with written(path):  # what arrived before the query, on disk
                        self.drain_queued()
                        self.rec.sync()
                    query.reply(k.recorder_sync, json.dumps(self.status(path)).encode(),
                                encoding=JSON)
                    del query
        finally:
            for q in (status_q, history_q, flush_q, sync_q):
                q.undeclare()


LIVE, BACKFILL = "live", "backfill"  # where a queued message came from: the bus, or a journal


def main(config, path: Path, run_id: str | None, metadata, stop, foxglove: bool = True,
         truth_scenario=None, backfill: bool = False, overwrite: bool = False,
         continues=(), on_loop=None) -> int:
    """Record ``swarm/<run>/**`` (``swarm/**`` without a run id) until stopped.

    ``truth_scenario``: publish that scenario's ground truth once the recorder is ready (for
    multi-machine runs, where no launcher does it); the fusion never reads it.
    ``backfill``: a recorder that replaces a dead one first asks every UAV for its samples
    and events and the fusion for everything it sent, and records what it has not (same
    bytes; merging pieces keeps one copy), so nothing they keep is lost to the gap; it reads
    the run's earlier pieces (``continues``) first, so that it knows what they hold.
    ``on_loop(loop)``: told the ``BusRecorder`` before it starts (its metrics read it). A
    ``backfill`` on the run's control key (the nemesis, after the recorder was cut off or
    paused) does the same for what this recorder has not recorded.
    """
    from swarm.kernel.bus import open_session

    keys = Keys.of_runs(run_id)
    session = open_session(config)
    rec = McapRecorder(path, metadata, overwrite=overwrite).start()
    if foxglove:
        from logs.foxglove import SceneDeriver

        rec.extra.append(SceneDeriver(rec).derive)
    loop = BusRecorder(session, rec, run_id)
    if on_loop is not None:
        on_loop(loop)
    try:
        subs = [session.declare_subscriber(keys.all, loop.on_sample),
                # the tokens' own keys (what --secure's access control lets it watch)
                session.liveliness().declare_subscriber(keys.tokens, loop.on_alive,
                                                        history=True)]
        loop.read_earlier(continues)
        if backfill and run_id:
            loop.fill_gaps()  # before the token: "up" means "has what the others kept"
        loop.end_gone_tokens()  # (after the backfill's queries: the history has come in)
        tokens = []

        def ready() -> None:
            tokens.append(session.liveliness().declare_token(
                loop.own.alive("recorder", os.getpid())))
            if truth_scenario is not None and run_id:
                publish_truth(session, truth_scenario, run_id, "recorder")

        loop.serve(stop, path, ready)
        for s in subs:  # stopping: record what already arrived, then close the file properly
            s.undeclare()
        with written(path):
            loop.drain(0)
        for token in tokens:
            token.undeclare()
    finally:
        try:
            with written(path):
                rec.finish()
        finally:
            session.close()
    return stop.exit_code


# A sender's sequence grows by one per message; the recorder may miss some (a cut), never
# millions: a forgery with a huge sequence number (it cannot be told apart by content
# without --secure) must not move the number a restarted process continues from.
PLAUSIBLE_SEQ_JUMP = 10000
# a flush waits this long for its message (then its asker's timeout tells): longer than any
# asker waits (a UAV 10 ms a member of the swarm, 20 s at N = 2000, whose goodbye may come
# 14 s after the query that overtook it); bounded against a query for a message never sent
FLUSH_WAIT_S = 120.0
TURN_S = 0.1  # the loop writes for at most this long before it answers what is asked
GAP_SETTLE_S = 0.5  # a gap's backfill waits this long (what else comes back with the link)
GAP_EVERY_S = 2.0  # and comes at most this often


def publish_truth(session, scenario, run_id: str, sender: str) -> None:
    """Publish the ground truth of ``scenario`` on ``swarm/<run>/truth`` (reliable)."""
    from swarm.kernel.bus import reliable_publisher
    from swarm.kernel.channel import draw_source
    from swarm.kernel.messages import Truth, encode

    truth = draw_source(scenario.run.seed, scenario.area)
    pub = reliable_publisher(session, Keys(run_id).truth)
    pub.put(encode(Truth(run=run_id, sender=sender, step=0, seq=1, t_wall=time.time(),
                         source=(float(truth[0]), float(truth[1])), seed=scenario.run.seed,
                         scenario=scenario.to_dict())))
    pub.undeclare()


