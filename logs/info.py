"""``swarm info FILE...``: what is in a recording, also one cut off mid-write.

With ``--repair OUT`` it writes a finished copy of what could be salvaged; with several files
(the pieces a restarted recorder leaves) ``--merge OUT`` writes them as one file, messages in
log-time order, duplicates (same topic, same payload, same publish time) dropped.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from mcap.writer import CompressionType, Writer

from logs.reader import Recording, merge_messages
from swarm import __version__


def describe(rec: Recording) -> dict:
    counts = Counter(m.topic for m in rec.messages)
    schema_of = {}
    enc_of = {}
    for m in rec.messages:
        schema_of.setdefault(m.topic, m.schema)
        enc_of.setdefault(m.topic, m.encoding)
    times = [m.log_time for m in rec.messages]
    t0, t1 = (min(times), max(times)) if times else (0, 0)
    return {
        "path": str(rec.path),
        "complete": rec.complete,
        "problem": rec.problem,
        "size_bytes": rec.size,
        "bytes_read": rec.bytes_read,
        "messages": len(rec.messages),
        "start_ns": t0,
        "end_ns": t1,
        "duration_s": (t1 - t0) / 1e9,
        "channels": [{"topic": t, "schema": schema_of[t], "encoding": enc_of[t], "count": c}
                     for t, c in sorted(counts.items())],
        "schemas": sorted({(s.name, s.encoding) for s in rec.schemas.values()}),
        "metadata": rec.metadata,
    }


def print_description(d: dict, stream) -> None:
    from rich.console import Console
    from rich.table import Table

    from rich.markup import escape

    c = Console(file=stream, width=120)
    state = "complete" if d["complete"] else (
        f"CUT OFF ({d['problem']}): salvaged {d['messages']} messages, readable up to byte "
        f"{d['bytes_read']} of {d['size_bytes']}")
    c.print(f"[bold]{escape(d['path'])}[/bold]: {escape(state)}")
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


def write_recording(recordings: list[Recording], out: Path) -> int:
    """Write the messages of ``recordings`` as one finished MCAP file; returns the count."""
    out.parent.mkdir(parents=True, exist_ok=True)
    schema_data = {}
    for rec in recordings:
        for s in rec.schemas.values():
            schema_data.setdefault(s.name, (s.encoding, s.data))
    msgs = merge_messages(recordings)
    with open(out, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start(profile="", library=f"swarm {__version__}")
        sids = {name: w.register_schema(name=name, encoding=enc, data=data)
                for name, (enc, data) in schema_data.items()}
        cids = {}
        seq = Counter()
        for rec in recordings[:1]:
            for name, data in rec.metadata.items():
                w.add_metadata(name, data)
        for m in msgs:
            cid = cids.get(m.topic)
            if cid is None:
                cid = cids[m.topic] = w.register_channel(topic=m.topic,
                                                         message_encoding=m.encoding,
                                                         schema_id=sids.get(m.schema, 0))
            seq[m.topic] += 1
            w.add_message(channel_id=cid, log_time=m.log_time, data=m.data,
                          publish_time=m.publish_time, sequence=seq[m.topic])
        w.finish()
    return len(msgs)
