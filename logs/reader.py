"""Reading recordings, complete or cut off mid-write.

Everything is read as a stream (``mcap.stream_reader.StreamReader``) so that a file without
summary or footer (a crashed recorder) is read up to the cut: what was flushed is salvaged and
the reader says where and why it stopped. Any other problem (not an MCAP file, random bytes)
becomes a ``RecordingError`` with one clear line.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from swarm.kernel.errors import RecordingError

MAGIC = b"\x89MCAP0\r\n"


@dataclass
class RecordedMessage:
    topic: str
    schema: str
    encoding: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes


@dataclass
class Recording:
    path: Path
    messages: list[RecordedMessage] = field(default_factory=list)
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    complete: bool = False  # footer read: the recorder finished the file
    problem: str | None = None  # why reading stopped early, if it did
    bytes_read: int = 0
    size: int = 0
    header_seen: bool = False

    def by_topic(self, suffix: str) -> list[RecordedMessage]:
        return [m for m in self.messages if m.topic.endswith(suffix)]


class _CountingFile:
    """A file wrapper that counts how far the stream reader got."""

    def __init__(self, fh):
        self._fh = fh
        self.pos = 0

    def read(self, n=-1):
        data = self._fh.read(n)
        self.pos += len(data)
        return data

    def readinto(self, b):
        n = self._fh.readinto(b)
        self.pos += n or 0
        return n


def read_recording(path: str | Path) -> Recording:
    path = Path(path)
    try:
        fh = open(path, "rb")
    except OSError as exc:
        raise RecordingError(f"{path}: cannot open: {exc.strerror}") from None
    rec = Recording(path=path, size=path.stat().st_size)
    with fh:
        head = fh.read(len(MAGIC))
        if head != MAGIC:
            raise RecordingError(f"{path}: not an MCAP file (bad magic {head[:8]!r})")
        fh.seek(0)
        counting = _CountingFile(fh)
        try:
            for record in StreamReader(counting, record_size_limit=1 << 30).records:
                _take(rec, record)
                rec.bytes_read = counting.pos  # the end of the last whole record
                if isinstance(record, Footer):
                    rec.complete = True
        except Exception as exc:  # the mcap library raises several types at a cut
            rec.problem = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    if not rec.complete and rec.problem is None:
        rec.problem = "no footer (file cut off)"
    if not rec.header_seen:
        raise RecordingError(f"{path}: MCAP magic but no readable record ({rec.problem})")
    return rec


def _take(rec: Recording, record) -> None:
    if isinstance(record, Header):
        rec.header_seen = True
    elif isinstance(record, Schema):
        rec.schemas[record.id] = record
    elif isinstance(record, Channel):
        rec.channels[record.id] = record
    elif isinstance(record, Message):
        ch = rec.channels.get(record.channel_id)
        if ch is None:
            return
        sc = rec.schemas.get(ch.schema_id)
        rec.messages.append(RecordedMessage(ch.topic, sc.name if sc else "", ch.message_encoding,
                                            record.log_time, record.publish_time,
                                            record.sequence, record.data))
    elif isinstance(record, Metadata):
        rec.metadata[record.name] = dict(record.metadata)
    elif isinstance(record, (Chunk, DataEnd)):
        pass


def read_pieces(paths) -> Recording:
    """The pieces of one run (a restarted recorder starts a new file) as one recording:
    messages in log-time order, a message seen by two pieces kept once. ``complete`` only if
    every piece is."""
    recs = [read_recording(p) for p in paths]
    if len(recs) == 1:
        return recs[0]
    merged = Recording(path=recs[0].path, metadata=recs[0].metadata,
                       complete=all(r.complete for r in recs),
                       problem="; ".join(f"{r.path.name}: {r.problem}" for r in recs if r.problem)
                       or None, header_seen=True)
    merged.messages = merge_messages(recs)
    merged.size = sum(r.size for r in recs)
    merged.bytes_read = sum(r.bytes_read for r in recs)
    return merged


def merge_messages(recordings: list[Recording]) -> list[RecordedMessage]:
    """All messages in log-time order, one copy of anything two pieces both recorded.

    A bus message (it carries sender and sequence) is the same message wherever and whenever
    it was recorded: its bytes identify it. Anything else (liveliness, derived channels) also
    needs the same publish time."""
    from swarm.kernel.messages import kind_of_key

    msgs, seen = [], set()
    for rec in recordings:
        for m in rec.messages:
            key = ((m.topic, m.data) if kind_of_key(m.topic) is not None else
                   (m.topic, m.publish_time, m.data))
            if key not in seen:
                seen.add(key)
                msgs.append(m)
    msgs.sort(key=lambda m: m.log_time)
    return msgs
