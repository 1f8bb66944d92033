"""``swarm info FILE...``: what is in a recording, also one cut off mid-write or damaged.

``write_recording`` writes a finished copy of what could be read (``--repair OUT``) or joins
the pieces a restarted recorder leaves (``--merge OUT``): every record it could read is kept
as it was (message bytes, log and publish times, sequence numbers, channel metadata, schemas,
metadata and attachments); only a message that a later piece recorded again is kept once.
"""

from __future__ import annotations

import os
from collections import Counter
from pathlib import Path

from mcap.writer import CompressionType, Writer

from logs.reader import Recording, merge_messages
from swarm import __version__
from swarm.kernel.files import temporary_beside


def describe(rec: Recording) -> dict:
    counts = Counter(m.topic for m in rec.messages)
    times = [m.log_time for m in rec.messages]
    t0, t1 = (min(times), max(times)) if times else (0, 0)
    channels = {}
    for c in rec.channels.values():
        sc = rec.schemas.get(c.schema_id)
        channels.setdefault(c.topic, {"topic": c.topic, "schema": sc.name if sc else "",
                                      "encoding": c.message_encoding, "count": 0,
                                      "metadata": dict(c.metadata)})
    first = {}
    for m in rec.messages:
        first.setdefault(m.topic, m)
    for topic, n in counts.items():  # a merged recording may know a topic by its messages only
        m = first[topic]
        channels.setdefault(topic, {"topic": topic, "schema": m.schema,
                                    "encoding": m.encoding, "count": 0, "metadata": {}})
        channels[topic]["count"] = n
    return {
        "path": str(rec.path),
        "complete": rec.complete,
        "problem": rec.problem,
        "damaged": [{"offset": d.offset, "what": d.what, "detail": d.detail,
                     "messages": d.messages} for d in rec.damaged],
        "lost_in_damage": rec.lost_in_damage,
        "size_bytes": rec.size,
        "bytes_read": rec.bytes_read,
        "messages": len(rec.messages),
        "start_ns": t0,
        "end_ns": t1,
        "duration_s": (t1 - t0) / 1e9,
        "channels": sorted(channels.values(), key=lambda c: c["topic"]),
        "schemas": sorted({(s.name, s.encoding) for s in rec.schemas.values()}),
        "metadata": rec.metadata,
        "attachments": [{"name": a.name, "media_type": a.media_type, "bytes": len(a.data),
                         "log_time": a.log_time} for a in rec.attachments],
    }


def state_line(d: dict) -> str:
    """One line: complete, or what is wrong with the file and what could be read."""
    if d["complete"]:
        return "complete"
    what = "DAMAGED" if d["damaged"] else "CUT OFF"
    lost = d["lost_in_damage"]
    held = "" if not d["damaged"] else (
        f", {lost} messages lost in damaged chunks" if lost is not None else
        ", an unknown number of messages lost")
    return (f"{what} ({d['problem']}): salvaged {d['messages']} messages{held}, read up to "
            f"byte {d['bytes_read']} of {d['size_bytes']}")


def print_description(d: dict, stream) -> None:
    from rich.markup import escape
    from rich.table import Table

    from swarm.kernel.terminal import console

    c = console(stream, width=120)
    c.print(f"[bold]{escape(d['path'])}[/bold]: {escape(state_line(d))}")
    c.print(f"{d['messages']} messages over {d['duration_s']:.3f} s")
    t = Table()
    for col in ("topic", "schema", "encoding", "messages"):
        t.add_column(col)
    for ch in d["channels"]:
        t.add_row(escape(ch["topic"]), escape(ch["schema"]), escape(ch["encoding"]),
                  str(ch["count"]))
    c.print(t)
    c.print(escape("schemas: " + ", ".join(f"{n} ({e})" for n, e in d["schemas"])))
    for name, data in d["metadata"].items():
        short = {k: (v if len(v) < 60 else v[:57] + "...") for k, v in data.items()}
        c.print(escape(f"metadata {name}: {short}"))
    for a in d["attachments"]:
        c.print(escape(f"attachment {a['name']} ({a['media_type']}, {a['bytes']} bytes)"))


def write_recording(recordings: list[Recording], out: Path, overwrite: bool = False) -> int:
    """Write what ``recordings`` hold as one finished MCAP file; returns the message count.

    Written to a temporary file first and moved into place at the end, so a failure leaves
    no half file; an existing ``out`` is replaced only with ``overwrite``.
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    source = {}  # id(message) -> its recording, to map its channel
    for rec in recordings:
        for m in rec.messages:
            source[id(m)] = rec
    msgs = merge_messages(recordings)
    tmp = temporary_beside(out)
    try:
        with open(tmp, "xb") as fh:
            w = MergedWriter(Writer(fh, compression=CompressionType.ZSTD, enable_data_crcs=True))
            w.writer.start(profile="", library=f"swarm {__version__}")
            w.add_records(recordings)
            for m in msgs:
                w.writer.add_message(channel_id=w.channel_id(source[id(m)], m.channel_id),
                                     log_time=m.log_time, data=m.data,
                                     publish_time=m.publish_time, sequence=m.sequence)
            w.writer.finish()
            fh.flush()
            os.fsync(fh.fileno())
        if overwrite:
            os.replace(tmp, out)
        else:
            os.link(tmp, out)  # atomic, and fails if ``out`` exists: nothing is overwritten
    finally:
        tmp.unlink(missing_ok=True)
    return len(msgs)


class MergedWriter:
    """An MCAP writer fed by several recordings: each schema and channel registered once
    (by content), each metadata record and attachment written once."""

    def __init__(self, writer: Writer):
        self.writer = writer
        self.schema_ids: dict = {}
        self.channel_ids: dict = {}

    def schema_id(self, rec: Recording, sid: int) -> int:
        s = rec.schemas.get(sid)
        if s is None:
            return 0
        key = (s.name, s.encoding, s.data)
        if key not in self.schema_ids:
            self.schema_ids[key] = self.writer.register_schema(name=s.name, encoding=s.encoding,
                                                               data=s.data)
        return self.schema_ids[key]

    def channel_id(self, rec: Recording, cid: int) -> int:
        c = rec.channels[cid]
        key = (c.topic, c.message_encoding, self.schema_id(rec, c.schema_id),
               tuple(sorted(c.metadata.items())))
        if key not in self.channel_ids:
            self.channel_ids[key] = self.writer.register_channel(
                topic=c.topic, message_encoding=c.message_encoding, schema_id=key[2],
                metadata=dict(c.metadata))
        return self.channel_ids[key]

    def add_records(self, recordings: list[Recording]) -> None:
        """Metadata (the first of each name) and attachments (each distinct one)."""
        seen_meta, attachments = set(), []
        for rec in recordings:
            for name, data in rec.metadata.items():
                if name not in seen_meta:
                    seen_meta.add(name)
                    self.writer.add_metadata(name, data)
        for rec in recordings:
            for a in rec.attachments:
                if a not in attachments:
                    attachments.append(a)
                    self.writer.add_attachment(create_time=a.create_time, log_time=a.log_time,
                                               name=a.name, media_type=a.media_type,
                                               data=a.data)
