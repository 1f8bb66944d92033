"""``swarm record``: every message on the bus to an MCAP file.

One MCAP channel per key, payload bytes unchanged, ``log_time`` = receive time and
``publish_time`` = the sender's Zenoh timestamp, a per-channel sequence, the JSON Schema of
each message kind (schema encoding ``jsonschema``, message encoding ``json``) and the run's
metadata. zstd chunks, closed and flushed to disk at least every second, so a crash loses at
most the last second; SIGINT/SIGTERM finish a valid file (summary and footer).

Liveliness changes are recorded too, on ``swarm/<run>/alive/<role>/<id>`` as
``{"alive": true|false}``. The recorder answers ``swarm/<run>/recorder/status`` queries
with what it has so far, which ``swarm run`` uses to know that nothing is still in flight.
"""

from __future__ import annotations

import hashlib
import json
import os
import queue
import time
from collections import Counter
from pathlib import Path

import msgspec
from mcap.writer import CompressionType, Writer

from swarm import __version__
from swarm.kernel.errors import EXIT_WRITE_FAILED, SwarmError, UsageError
from swarm.kernel.messages import (KINDS, Estimate, decode, json_schema, kind_of_key, read_stamp,
                                   schema_name)


class WriteFailed(SwarmError):
    """The recording could not be written (disk full, read-only, I/O error)."""

    exit_code = EXIT_WRITE_FAILED

    def __init__(self, path, exc: OSError):
        super().__init__(f"writing {path}: {exc.strerror or exc}")

LIVELINESS_SCHEMA = {"$schema": "http://json-schema.org/draft-07/schema#",
                     "title": "swarm.Liveliness", "type": "object",
                     "properties": {"alive": {"type": "boolean"}}, "required": ["alive"]}


class McapRecorder:
    """An MCAP writer with lazily registered channels. Lifecycle: start, add..., finish."""

    def __init__(self, path: str | Path, metadata: dict[str, dict[str, str]] | None = None,
                 flush_interval_s: float = 1.0, chunk_size: int = 1 << 20,
                 overwrite: bool = False):
        self.path = Path(path)
        self.overwrite = overwrite
        self.metadata = metadata or {}
        self.flush_interval_s = flush_interval_s
        self.chunk_size = chunk_size
        self.counts: Counter = Counter()
        self.messages = 0
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._seq: Counter = Counter()
        self._last_flush = time.monotonic()
        self._file = None
        self._writer: Writer | None = None
        # derived-channel producers: (topic, payload, t) -> [(topic, schema, encoding, data)]
        self.extra = []

    def start(self) -> "McapRecorder":
        """Create the file (never over an existing one unless ``overwrite``) and write the
        header, schemas and metadata."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._file = open(self.path, "wb" if self.overwrite else "xb")
        except FileExistsError:
            raise UsageError(f"{self.path} exists: refusing to overwrite a recording "
                             "(--overwrite replaces it)") from None
        self._writer = Writer(self._file, chunk_size=self.chunk_size,
                              compression=CompressionType.ZSTD, enable_data_crcs=True)
        self._writer.start(profile="", library=f"swarm {__version__}")
        for kind in KINDS:
            self._schemas[schema_name(kind)] = self._writer.register_schema(
                name=schema_name(kind), encoding="jsonschema", data=json_schema(kind))
        self._schemas[LIVELINESS_SCHEMA["title"]] = self._writer.register_schema(
            name=LIVELINESS_SCHEMA["title"], encoding="jsonschema",
            data=json.dumps(LIVELINESS_SCHEMA).encode())
        for name, data in self.metadata.items():
            self._writer.add_metadata(name, data)
        self.sync()
        return self

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        if name not in self._schemas:
            self._schemas[name] = self._writer.register_schema(name=name, encoding=encoding,
                                                               data=data)
        return self._schemas[name]

    def _channel(self, topic: str, schema: str | None = None, encoding: str = "json") -> int:
        cid = self._channels.get(topic)
        if cid is None:
            if schema is None:
                kind = kind_of_key(topic)
                if kind is not None:
                    schema = schema_name(kind)
                elif "/alive/" in topic:
                    schema = LIVELINESS_SCHEMA["title"]
            sid = self._schemas.get(schema, 0) if schema else 0
            cid = self._writer.register_channel(topic=topic, message_encoding=encoding,
                                                schema_id=sid)
            self._channels[topic] = cid
        return cid

    def add(self, topic: str, payload: bytes, log_time_ns: int, publish_time_ns: int | None = None,
            schema: str | None = None, encoding: str = "json") -> None:
        cid = self._channel(topic, schema, encoding)
        self._seq[topic] += 1
        self._writer.add_message(channel_id=cid, log_time=log_time_ns, data=payload,
                                 publish_time=publish_time_ns or log_time_ns,
                                 sequence=self._seq[topic])
        self.counts[topic] += 1
        self.messages += 1
        for derive in self.extra:
            for d_topic, d_schema, d_enc, d_data in derive(topic, payload, log_time_ns):
                self.add(d_topic, d_data, log_time_ns, schema=d_schema, encoding=d_enc)

    def maybe_flush(self) -> None:
        if time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.sync()

    def sync(self) -> None:
        """Close the open chunk and push it to disk: what is written survives a crash."""
        self._writer.flush()
        self._file.flush()
        os.fsync(self._file.fileno())
        self._last_flush = time.monotonic()

    def finish(self) -> None:
        """Write the summary and footer; the file is closed even when that fails."""
        if self._writer is not None:
            writer, self._writer = self._writer, None
            try:
                writer.finish()
                self._file.flush()
                os.fsync(self._file.fileno())
            finally:
                self._file.close()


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


def main(config, path: Path, run_id: str | None, metadata, stop, foxglove: bool = True,
         truth_scenario=None, backfill: bool = False, overwrite: bool = False,
         continues=()) -> int:
    """Record ``swarm/<run>/**`` (``swarm/**`` without a run id) until stopped.

    ``truth_scenario``: publish that scenario's ground truth once the recorder is ready (for
    multi-machine runs, where no launcher does it); the fusion never reads it.
    ``backfill``: a recorder that replaces a dead one first asks every UAV for its samples
    and events and the fusion for everything it sent, and records what it has not (same
    bytes; merging pieces keeps one copy), so nothing they keep is lost to the gap; it reads
    the run's earlier pieces (``continues``) first, so that it knows what they hold. A
    ``backfill`` on the run's control key (the nemesis, after the recorder was cut off or
    paused) does the same for what this recorder has not recorded.
    """
    import zenoh

    from swarm.kernel.bus import JSON, open_session, timestamp_seconds

    prefix = f"swarm/{run_id}" if run_id else "swarm"
    session = open_session(config)
    q: queue.Queue = queue.Queue()

    def on_sample(sample):
        q.put((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns(),
               sample.timestamp))

    BACKFILL = "backfill"  # the tag of a queued message that came from someone's journal

    def on_alive(sample):
        alive = sample.kind != zenoh.SampleKind.DELETE
        q.put((str(sample.key_expr), json.dumps({"alive": alive}).encode(), time.time_ns(), None))

    rec = McapRecorder(path, metadata, overwrite=overwrite).start()
    if foxglove:
        from logs.foxglove import SceneDeriver

        rec.extra.append(SceneDeriver(rec).derive)
    byes: set[str] = set()
    max_seq: dict[str, int] = {}  # the highest sequence number recorded of every sender
    try:
        subs = [session.declare_subscriber(f"{prefix}/**", on_sample),
                session.liveliness().declare_subscriber(f"{prefix}/**", on_alive, history=True)]
        status_key = f"{prefix}/recorder/status"
        history_key = f"{prefix}/recorder/history"
        queryable = session.declare_queryable(status_key)
        history_q = session.declare_queryable(history_key)
        kept = RunMemory()  # what a resuming fusion may ask us for
        recorded: set[int] = set()  # bus messages recorded: a backfill skips these

        backfills = [0]  # backfills done
        answered = [0]  # the number of the last backfill request done (the launcher waits)

        def fill_gaps():
            backfills[0] += 1
            for key, payload, t_ns, ts in backfill_messages(session, prefix):
                if identity(key, payload) not in recorded:
                    q.put((key, payload, t_ns, ts, BACKFILL))

        for earlier in continues:  # the pieces of this run before us: what we need not
            from logs.reader import read_recording  # record again, and a resume may want

            for m in read_recording(earlier).messages:
                if kind_of_key(m.topic) in BACKFILLED:
                    recorded.add(identity(m.topic, m.data))
                    kept.take(kind_of_key(m.topic), m.data)
        if backfill and run_id:
            fill_gaps()  # before the token: "up" means "has what the others kept"
        token = session.liveliness().declare_token(f"{prefix}/alive/recorder/{os.getpid()}")
        if truth_scenario is not None and run_id:
            publish_truth(session, truth_scenario, run_id, "recorder")
        wanted = []  # a backfill asked for on control (after a cut or a pause of us)

        def write(item):
            key, payload, t_ns, ts = item[:4]
            if "/recorder/" in key:
                return
            if len(item) > 4 and identity(key, payload) in recorded:
                return  # a backfilled copy of what arrived live meanwhile
            secs = timestamp_seconds(ts)
            rec.add(key, payload, t_ns, int(secs * 1e9) if secs is not None else None)
            stamp = read_stamp(payload)
            if stamp is not None and max_seq.get(stamp.sender, 0) < stamp.seq <= \
                    max_seq.get(stamp.sender, 0) + PLAUSIBLE_SEQ_JUMP:
                max_seq[stamp.sender] = stamp.seq
            if kind_of_key(key) in BACKFILLED:
                recorded.add(identity(key, payload))
                kept.take(kind_of_key(key), payload)
            if key.endswith("/control") and b'"backfill"' in payload and len(item) == 4:
                wanted.append(read_request(payload))  # asked live (a backfilled one: history)
            if key.endswith("/event") and b'"bye"' in payload:
                try:
                    ev = json.loads(payload)
                    if ev.get("kind") == "bye":
                        byes.add(ev.get("sender", ""))
                except (ValueError, AttributeError):
                    pass

        while not stop:
            try:
                write(q.get(timeout=0.05))
                while True:  # drain whatever else is queued before flushing
                    write(q.get_nowait())
            except queue.Empty:
                pass
            except OSError as exc:  # disk full, read-only, I/O error: nothing more can be kept
                raise WriteFailed(path, exc) from None
            try:
                rec.maybe_flush()
            except OSError as exc:
                raise WriteFailed(path, exc) from None
            if wanted and run_id:
                asked = max(wanted)
                wanted.clear()
                fill_gaps()
                answered[0] = asked
            query = queryable.try_recv()
            if query is not None:
                status = {"messages": rec.messages, "byes": sorted(byes), "path": str(path),
                          "counts": dict(rec.counts), "max_seq": max_seq,
                          "backfills": backfills[0], "answered": answered[0],
                          "queued": q.qsize()}
                query.reply(status_key, json.dumps(status).encode(), encoding=JSON)
                del query
            query = history_q.try_recv()
            if query is not None:
                query.reply(history_key, kept.answer(), encoding=JSON)
                del query
        # Stopping: record what already arrived, then close the file properly.
        for s in subs:
            s.undeclare()
        try:
            while True:
                write(q.get_nowait())
        except queue.Empty:
            pass
        except OSError as exc:
            raise WriteFailed(path, exc) from None
        token.undeclare()
        queryable.undeclare()
        history_q.undeclare()
    finally:
        try:
            rec.finish()
        except OSError as exc:
            raise WriteFailed(path, exc) from None
        finally:
            session.close()
    return stop.exit_code


BACKFILLED = ("rss", "estimate", "waypoint", "event", "control", "truth")  # kept by senders
# A sender's sequence grows by one per message; the recorder may miss some (a cut), never
# millions: a forgery with a huge sequence number (it cannot be told apart by content
# without --secure) must not move the number a restarted process continues from.
PLAUSIBLE_SEQ_JUMP = 10000


def identity(key: str, payload: bytes) -> bytes:
    """What tells a recorded bus message from another: a 128-bit digest of key and bytes
    (Python's hash() collides, and a collision would drop a message as a copy)."""
    h = hashlib.blake2b(key.encode(), digest_size=16)
    h.update(b"\0")
    h.update(payload)
    return h.digest()


class RunMemory:
    """What the recorder keeps in memory for a fusion that resumes after a crash which took
    the UAVs' histories with it (all of them down at once): every RSS sample and, per step,
    the samples the fusion's last estimate of it lists as fused."""

    def __init__(self):
        self.samples: dict[tuple[int, int], str] = {}
        self.fused: dict[int, list] = {}

    def take(self, kind: str, payload: bytes) -> None:
        try:
            if kind == "rss":
                d = msgspec.json.decode(payload)
                self.samples.setdefault((int(d["uav_id"]), int(d["seq"])), payload.decode())
            elif kind == "estimate":
                est = decode(payload, Estimate)  # (today's wire shape, or an earlier one)
                if est.sender == "fusion" and est.step >= 1:
                    self.fused[est.step] = [[f.uav_id, f.seq] for f in est.fused]
        except (msgspec.DecodeError, msgspec.ValidationError, KeyError, TypeError, ValueError,
                AttributeError):
            pass  # not the fusion's or a UAV's: nothing to resume from

    def answer(self) -> bytes:
        return msgspec.json.encode({"samples": list(self.samples.values()),
                                    "fused": {str(k): v for k, v in self.fused.items()}})


class _Request(msgspec.Struct):
    at_step: int = 0


def read_request(payload: bytes) -> int:
    """The number a backfill request carries (its ``at_step``; 0 when it has none)."""
    try:
        return msgspec.json.decode(payload, type=_Request).at_step
    except (msgspec.ValidationError, msgspec.DecodeError):
        return 0


def publish_truth(session, scenario, run_id: str, sender: str) -> None:
    """Publish the ground truth of ``scenario`` on ``swarm/<run>/truth`` (reliable)."""
    from swarm.kernel.bus import reliable_publisher
    from swarm.kernel.channel import draw_source
    from swarm.kernel.messages import Keys, Truth, encode

    truth = draw_source(scenario.run.seed, scenario.area)
    pub = reliable_publisher(session, Keys(run_id).truth)
    pub.put(encode(Truth(run=run_id, sender=sender, step=0, seq=1, t_wall=time.time(),
                         source=(float(truth[0]), float(truth[1])), seed=scenario.run.seed,
                         scenario=scenario.to_dict())))
    pub.undeclare()


def backfill_messages(session, prefix: str, timeout: float = 3.0):
    """What the processes keep of what they published, as (key, bytes, log ns, None): every
    UAV's samples (its history queryable), the fusion's estimates and waypoints, and the
    launcher's events and controls (theirs).

    A sample's bytes are re-encoded by the same encoder the UAV used, so they equal what it
    published (msgspec writes fields in order and floats as shortest round-trip); the
    fusion keeps its bytes as sent."""
    from swarm.kernel.messages import RssSample, encode

    out = []
    for reply in session.get(f"{prefix}/uav/*/history", timeout=timeout):
        if reply.ok is None:
            continue
        try:
            hist = msgspec.json.decode(reply.ok.payload.to_bytes())
            for s in hist.get("samples", []):
                sample = msgspec.convert(s, RssSample)
                out.append((f"{prefix}/uav/{sample.uav_id}/rss", encode(sample),
                            int(sample.t_wall * 1e9) or time.time_ns(), None))
            for text in hist.get("events", []):
                data = text.encode()
                t_wall = msgspec.json.decode(data).get("t_wall", 0)
                out.append((f"{prefix}/event", data, int(t_wall * 1e9) or time.time_ns(),
                            None))
        except (msgspec.DecodeError, msgspec.ValidationError, AttributeError, TypeError):
            continue
    for reply in (r for who in ("fusion", "launcher")
                  for r in session.get(f"{prefix}/{who}/history", timeout=timeout)):
        if reply.ok is None:
            continue
        try:
            for key, text in msgspec.json.decode(reply.ok.payload.to_bytes())["messages"]:
                data = text.encode()
                stamp = msgspec.json.decode(data)
                out.append((key, data, int(stamp.get("t_wall", 0) * 1e9) or time.time_ns(),
                            None))
        except (msgspec.DecodeError, KeyError, TypeError, ValueError, AttributeError):
            continue
    return out
