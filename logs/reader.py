"""Reading recordings: complete, cut off mid-write, or damaged.

The file is walked record by record (MCAP framing: opcode, length, body), every check the
format carries is made, and whatever can be read is kept:
- a chunk whose CRC does not match, or that does not decompress, is reported as damaged (with
  the number of messages its message indexes say it held) and skipped; reading goes on with
  the next record;
- an attachment whose CRC does not match is reported and kept out;
- a record whose framing is broken (a damaged length or opcode) makes the reader look for the
  next chunk that parses and passes its CRC (resynchronisation), so one flipped byte does not
  cost the rest of the file;
- a file without footer (a crashed recorder) is read up to the cut.
A file is ``complete`` only when its footer was read, nothing was damaged, the data section's
CRC (when written) matches, and the summary's message count (when there is one) equals the
messages read. Anything that is not an MCAP file at all is a ``RecordingError`` (one line).
"""

from __future__ import annotations

import struct
import zlib
from collections import Counter
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (Attachment, Channel, Chunk, DataEnd, Footer, Header, Message,
                          MessageIndex, Metadata, Schema, Statistics)

from swarm.kernel.errors import RecordingError

MAGIC = b"\x89MCAP0\r\n"
KNOWN_OPCODES = {int(op) for op in Opcode}
_READERS = {Opcode.HEADER: Header, Opcode.FOOTER: Footer, Opcode.SCHEMA: Schema,
            Opcode.CHANNEL: Channel, Opcode.CHUNK: Chunk, Opcode.MESSAGE_INDEX: MessageIndex,
            Opcode.ATTACHMENT: Attachment, Opcode.STATISTICS: Statistics,
            Opcode.METADATA: Metadata, Opcode.DATA_END: DataEnd}


@dataclass
class RecordedMessage:
    topic: str
    schema: str
    encoding: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes
    channel_id: int = 0


@dataclass
class Damage:
    """A part of the file that could not be read."""

    offset: int  # byte offset of the damaged record
    what: str  # "chunk 3", "attachment 'x'", "records", "summary"
    detail: str  # why
    messages: int | None = None  # messages it held, when its indexes say

    def __str__(self) -> str:
        held = f" ({self.messages} messages)" if self.messages is not None else ""
        return f"{self.what} at byte {self.offset}{held}: {self.detail}"


@dataclass
class Recording:
    path: Path
    messages: list[RecordedMessage] = field(default_factory=list)
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: list[Attachment] = field(default_factory=list)
    damaged: list[Damage] = field(default_factory=list)
    statistics: Statistics | None = None
    footer_seen: bool = False
    cut: str | None = None  # why reading stopped before a footer, if it did
    bytes_read: int = 0  # the end of the last record read whole
    size: int = 0
    header_seen: bool = False
    derived: dict = field(default_factory=dict)  # views computed from it once (its History)
    pieces: list["Recording"] = field(default_factory=list)  # merged: its pieces, in order

    @property
    def complete(self) -> bool:
        """Finished by its writer and read whole: every check passed."""
        return self.footer_seen and not self.damaged

    @property
    def whole_run(self) -> bool:
        """Nothing of the run is unreadable and its last piece was finished: a piece cut by
        its recorder's death is continued by the next one (what it lost shows as lost)."""
        last = self.pieces[-1] if self.pieces else self
        return not self.damaged and last.footer_seen

    @property
    def problem(self) -> str | None:
        """Why the file is not complete, in one line (None when it is)."""
        parts = [str(d) for d in self.damaged]
        if not self.footer_seen:
            parts.insert(0, self.cut or "no footer (file cut off)")
        return "; ".join(parts) or None

    @property
    def lost_in_damage(self) -> int | None:
        """Messages known to be in damaged chunks (None when some count is unknown)."""
        counts = [d.messages for d in self.damaged if d.what.startswith("chunk")]
        return None if any(c is None for c in counts) else sum(counts)

    def by_topic(self, suffix: str) -> list[RecordedMessage]:
        return [m for m in self.messages if m.topic.endswith(suffix)]


def read_recording(path: str | Path) -> Recording:
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RecordingError(f"{path}: cannot open: {exc.strerror or exc}") from None
    rec = Recording(path=path, size=len(data))
    if data[:len(MAGIC)] != MAGIC:
        raise RecordingError(f"{path}: not an MCAP file (bad magic {data[:8]!r})")
    _Walker(rec, data).walk()
    if not rec.header_seen:
        raise RecordingError(f"{path}: MCAP magic but no readable header record "
                             f"({rec.problem})")
    return rec


def _parse(opcode: int, body: bytes):
    stream = ReadDataStream(BytesIO(body))
    if opcode == Opcode.MESSAGE:
        return Message.read(stream, len(body))
    reader = _READERS.get(opcode)
    return reader.read(stream) if reader is not None else None


class _Walker:
    """One pass over the records of a file, filling a Recording."""

    def __init__(self, rec: Recording, data: bytes):
        self.rec = rec
        self.data = data
        self.chunks = 0
        self.pending: Damage | None = None  # a damaged chunk whose message indexes follow
        self.data_crc = zlib.crc32(MAGIC)
        self.data_crc_valid = True  # False once a record was skipped: the CRC cannot match

    def walk(self) -> None:
        data, rec = self.data, self.rec
        pos = len(MAGIC)
        while True:
            if pos == len(data):
                rec.cut = rec.cut or "no footer (file cut off)"
                return
            if pos + 9 > len(data):
                rec.cut = f"cut inside a record header at byte {pos}"
                return
            opcode = data[pos]
            (length,) = struct.unpack_from("<Q", data, pos + 1)
            end = pos + 9 + length
            if opcode not in KNOWN_OPCODES or end > len(data):
                nxt = self.resync(pos + 1)
                if nxt is None:
                    if end > len(data) and opcode in KNOWN_OPCODES:
                        rec.cut = f"cut inside a record at byte {pos}"
                    else:
                        self.damage(pos, "records", f"unreadable from here to the end "
                                                    f"(opcode {opcode:#04x})")
                    return
                self.damage(pos, "records", f"{nxt - pos} bytes unreadable (opcode "
                                            f"{opcode:#04x}); reading resumed at the next chunk")
                pos = nxt
                continue
            body = data[pos + 9:end]
            try:
                record = _parse(opcode, body)
            except Exception as exc:  # a damaged body: struct/unicode/length errors
                nxt = self.resync(pos + 1)
                self.damage(pos, "records", f"damaged {Opcode(opcode).name.lower()} record "
                                            f"({type(exc).__name__})")
                if nxt is None:
                    return
                pos = nxt
                continue
            if opcode == Opcode.DATA_END:
                self.check_data_crc(record, pos)
            elif self.data_crc_valid:
                self.data_crc = zlib.crc32(data[pos:end], self.data_crc)
            self.take(record, pos, body)
            rec.bytes_read = end
            pos = end
            if opcode == Opcode.FOOTER:
                rec.footer_seen = True
                self.check_summary()
                return

    def resync(self, start: int) -> int | None:
        """Offset of the next chunk record at or after ``start`` that parses and passes its
        CRC, or None."""
        data = self.data
        pos = data.find(bytes([Opcode.CHUNK]), start)
        while pos != -1 and pos + 9 <= len(data):
            (length,) = struct.unpack_from("<Q", data, pos + 1)
            end = pos + 9 + length
            if end <= len(data):
                try:
                    chunk = _parse(Opcode.CHUNK, data[pos + 9:end])
                    _chunk_records(chunk)
                    return pos
                except Exception:  # not a chunk after all: keep looking
                    pass
            pos = data.find(bytes([Opcode.CHUNK]), pos + 1)
        return None

    def damage(self, offset: int, what: str, detail: str, messages: int | None = None):
        d = Damage(offset, what, detail, messages)
        self.rec.damaged.append(d)
        self.data_crc_valid = False
        return d

    def check_data_crc(self, record: DataEnd, pos: int) -> None:
        if record.data_section_crc and self.data_crc_valid and \
                record.data_section_crc != self.data_crc:
            self.damage(pos, "data section", "CRC mismatch: damage outside the chunks "
                                             "(metadata or indexes)")

    def check_summary(self) -> None:
        rec = self.rec
        st = rec.statistics
        if st is not None and st.message_count != len(rec.messages) and not rec.damaged:
            self.damage(rec.bytes_read, "summary", f"it counts {st.message_count} messages, "
                                                   f"{len(rec.messages)} were readable")

    def take(self, record, pos: int, body: bytes) -> None:
        rec = self.rec
        if isinstance(record, Header):
            rec.header_seen = True
        elif isinstance(record, Chunk):
            self.chunks += 1
            self.pending = None
            try:
                records = _chunk_records(record)
            except Exception as exc:
                self.pending = self.damage(pos, f"chunk {self.chunks}", _why(exc), messages=0)
                return
            for r in records:
                self.take(r, pos, b"")
        elif isinstance(record, MessageIndex):
            if self.pending is not None:
                self.pending.messages += len(record.records)
        elif isinstance(record, Schema):
            rec.schemas[record.id] = record
        elif isinstance(record, Channel):
            rec.channels[record.id] = record
        elif isinstance(record, Message):
            ch = rec.channels.get(record.channel_id)
            if ch is None:
                self.damage(pos, "message", f"on unknown channel {record.channel_id}")
                return
            sc = rec.schemas.get(ch.schema_id)
            rec.messages.append(RecordedMessage(ch.topic, sc.name if sc else "",
                                                ch.message_encoding, record.log_time,
                                                record.publish_time, record.sequence,
                                                record.data, record.channel_id))
        elif isinstance(record, Metadata):
            rec.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Attachment):
            expected = struct.unpack_from("<I", body, len(body) - 4)[0]
            if expected and zlib.crc32(body[:-4]) != expected:
                self.damage(pos, f"attachment {record.name!r}", "CRC mismatch")
            else:
                rec.attachments.append(record)
        elif isinstance(record, Statistics):
            rec.statistics = record


def _chunk_records(chunk: Chunk) -> list:
    """The records inside a chunk, after its CRC check (raises on any damage)."""
    if chunk.compression == "zstd":
        import zstandard

        raw = zstandard.decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    elif chunk.compression == "lz4":
        import lz4.frame

        raw = lz4.frame.decompress(chunk.data)
    elif chunk.compression == "":
        raw = chunk.data
    else:
        raise ValueError(f"unknown compression {chunk.compression!r}")
    if len(raw) != chunk.uncompressed_size:
        raise ValueError(f"decompressed to {len(raw)} bytes, not {chunk.uncompressed_size}")
    if chunk.uncompressed_crc and zlib.crc32(raw) != chunk.uncompressed_crc:
        raise ValueError("CRC mismatch")
    out, pos = [], 0
    while pos < len(raw):
        opcode = raw[pos]
        (length,) = struct.unpack_from("<Q", raw, pos + 1)
        end = pos + 9 + length
        if end > len(raw):
            raise ValueError("a record runs past the end of its chunk")
        record = _parse(opcode, raw[pos + 9:end])
        if record is not None:
            out.append(record)
        pos = end
    return out


def _why(exc: Exception) -> str:
    text = str(exc)
    if "CRC" in text:
        return "CRC mismatch"
    return f"cannot be read ({type(exc).__name__}: {text[:80]})" if text else type(exc).__name__


def read_pieces(paths) -> Recording:
    """The pieces of one run (a restarted recorder starts a new file) as one recording:
    messages in log-time order, a message seen by two pieces kept once. ``complete`` only if
    every piece is."""
    recs = [read_recording(p) for p in paths]
    if len(recs) == 1:
        return recs[0]
    runs = {r.path.name: r.metadata.get("swarm.run", {}).get("run_id") for r in recs}
    if len(set(runs.values())) > 1:
        (a, ra), (b, rb) = [next((n, r) for n, r in runs.items() if r == x)
                            for x in sorted(set(runs.values()), key=str)[:2]]
        raise RecordingError(f"{a} is run {ra!r} and {b} is run {rb!r}: pieces of different "
                             "runs are not one recording")
    recs.sort(key=lambda r: min((m.log_time for m in r.messages), default=0))
    merged = Recording(path=recs[0].path, metadata=recs[0].metadata, header_seen=True,
                       footer_seen=all(r.footer_seen for r in recs), pieces=recs)
    for r in recs:
        merged.damaged += [Damage(d.offset, f"{r.path.name}: {d.what}", d.detail, d.messages)
                           for d in r.damaged]
        if not r.footer_seen:
            merged.cut = f"{r.path.name}: {r.cut}"
        merged.attachments += [a for a in r.attachments if a not in merged.attachments]
    _merge_channels(merged, recs)
    merged.messages = merge_messages(recs)
    merged.size = sum(r.size for r in recs)
    merged.bytes_read = sum(r.bytes_read for r in recs)
    return merged


def _merge_channels(merged: Recording, recs: list[Recording]) -> None:
    """Schemas by name and channels by topic, renumbered (each piece numbers its own)."""
    from dataclasses import replace

    schema_ids: dict[str, int] = {}
    topics: set[str] = set()
    for r in recs:
        for sc in r.schemas.values():
            if sc.name not in schema_ids:
                schema_ids[sc.name] = len(schema_ids) + 1
                merged.schemas[schema_ids[sc.name]] = replace(sc, id=schema_ids[sc.name])
        for c in r.channels.values():
            if c.topic not in topics:
                topics.add(c.topic)
                sc = r.schemas.get(c.schema_id)
                cid = len(merged.channels) + 1
                merged.channels[cid] = replace(c, id=cid, schema_id=schema_ids.get(
                    sc.name, 0) if sc is not None else 0)


def merge_messages(recordings: list[Recording]) -> list[RecordedMessage]:
    """All messages in log-time order; what a later piece recorded again is kept once.

    Within one piece every record is a message of its own (two equal ones were sent twice).
    Across pieces, a bus message (it carries sender and sequence, so its bytes identify it)
    recorded by two recorders is one message; anything else (liveliness, derived channels)
    must also have the same log and publish times to count as the same.
    """
    from swarm.kernel.messages import kind_of_key

    def identity(m):
        if kind_of_key(m.topic) is not None:
            return (m.topic, m.data)
        return (m.topic, m.log_time, m.publish_time, m.data)

    msgs: list[RecordedMessage] = []
    seen: Counter = Counter()
    for rec in recordings:
        mine = Counter(identity(m) for m in rec.messages)
        for m in rec.messages:
            key = identity(m)
            if seen[key] > 0:  # an earlier piece has this one: this is that copy
                seen[key] -= 1
                continue
            msgs.append(m)
        for key, n in mine.items():
            seen[key] += n
    msgs.sort(key=lambda m: m.log_time)
    return msgs
