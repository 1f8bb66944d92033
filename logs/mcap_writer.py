"""The MCAP file a recorder writes: a writer with lazily registered channels (one per key,
the JSON Schema of each message kind, the liveliness schema), zstd chunks flushed to disk
every half second (a crash loses at most the last second: the half second since the last
flush, the turn that writes it and the flush's own time), and the error that ends a recording
whose disk failed.

Lifecycle as the mcap library's own: ``start``, ``add``..., ``finish``.
"""

from __future__ import annotations

import json
import os
import time
from collections import Counter
from contextlib import contextmanager
from pathlib import Path

from mcap.writer import CompressionType, Writer

from swarm import __version__
from swarm.kernel.errors import EXIT_WRITE_FAILED, SwarmError, UsageError
from swarm.kernel.messages import KINDS, json_schema, kind_of_key, schema_name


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
                 flush_interval_s: float = 0.5, chunk_size: int = 1 << 20,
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


@contextmanager
def written(path):
    """An OSError while writing (disk full, read-only, I/O error) ends the recording: named."""
    try:
        yield
    except OSError as exc:
        raise WriteFailed(path, exc) from None
