"""Recordings made by hand for tests: the mcap library's own writer, with whatever a test
needs (small chunks, odd topics, damaged payloads, attachments, channel metadata)."""

from __future__ import annotations

import struct
from pathlib import Path

from mcap.writer import CompressionType, Writer

from logs.reader import read_recording


def rewrite(src, dst: Path, chunk_size: int = 1 << 20, edit=None, extra=(),
            attachments=(), channel_metadata=None) -> Path:
    """Copy recording ``src`` (path or Recording) message by message into ``dst``.

    ``edit(message) -> bytes | None`` may change a payload (None drops the message);
    ``extra``: (topic, encoding, schema_name, log_time, data) messages added;
    ``channel_metadata``: {topic: {k: v}} on the channels."""
    rec = read_recording(src) if not hasattr(src, "messages") else src
    with open(dst, "wb") as fh:
        w = Writer(fh, chunk_size=chunk_size, compression=CompressionType.ZSTD,
                   enable_data_crcs=True)
        w.start(profile="", library="tests")
        sids = {s.name: w.register_schema(name=s.name, encoding=s.encoding, data=s.data)
                for s in rec.schemas.values()}
        cids = {}

        def cid(topic, enc, schema):
            if topic not in cids:
                cids[topic] = w.register_channel(topic=topic, message_encoding=enc,
                                                 schema_id=sids.get(schema, 0),
                                                 metadata=(channel_metadata or {}).get(topic,
                                                                                        {}))
            return cids[topic]

        for name, data in rec.metadata.items():
            w.add_metadata(name, data)
        for a in attachments:
            w.add_attachment(**a)
        for m in rec.messages:
            data = edit(m) if edit else m.data
            if data is None:
                continue
            w.add_message(channel_id=cid(m.topic, m.encoding, m.schema), log_time=m.log_time,
                          data=data, publish_time=m.publish_time, sequence=m.sequence)
        for topic, enc, schema, t, data in extra:
            w.add_message(channel_id=cid(topic, enc, schema), log_time=t, data=data,
                          publish_time=t, sequence=0)
        w.finish()
    return Path(dst)


def chunk_offsets(path) -> list[tuple[int, int]]:
    """(offset, length) of every chunk record of a file."""
    data = Path(path).read_bytes()
    pos, out = 8, []
    while pos + 9 <= len(data):
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        if op == 0x06:
            out.append((pos, length))
        if op == 0x02:
            break
        pos += 9 + length
    return out


def flip_byte(path, offset: int, dst: Path) -> Path:
    data = bytearray(Path(path).read_bytes())
    data[offset] ^= 0x5A
    dst.write_bytes(bytes(data))
    return dst


def foreign_mcap(path: Path) -> Path:
    """A valid MCAP file of somebody else's: one raw camera message, no swarm key."""
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        cid = w.register_channel(topic="/camera", message_encoding="raw", schema_id=0)
        w.add_message(channel_id=cid, log_time=1, publish_time=1, data=b"\x00")
        w.finish()
    return path
