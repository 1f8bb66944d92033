"""A UAV's journal on disk: every sample and event it published, one JSON line each.

A SIGKILL takes a process's memory, not its files: a UAV restarted after a kill reads what
its earlier lives published and answers for it (``uav/J/history``), so a recorder that was
down meanwhile still gets it, and a resuming fusion too. The file is named by
$SWARM_JOURNAL (the launcher gives each UAV one in the run's folder and removes them at the
end); without it nothing is written. Lines are flushed, not fsynced: the journal survives
its process, not its machine.
"""

from __future__ import annotations

import os

import msgspec

from swarm.kernel.messages import Event, RssSample

JOURNAL_ENV = "SWARM_JOURNAL"
_KINDS = {"rss": RssSample, "event": Event}


class Journal:
    def __init__(self, path: str | None = None):
        self.path = path if path is not None else os.environ.get(JOURNAL_ENV)
        self._fh = None

    def earlier(self) -> tuple[list, list]:
        """(samples, events) published by this UAV's earlier lives (a torn last line, from a
        kill in mid-write, is left out)."""
        samples, events = [], []
        if not self.path or not os.path.exists(self.path):
            return samples, events
        with open(self.path, "rb") as fh:
            for line in fh:
                kind, _, data = line.rstrip(b"\n").partition(b"\t")
                cls = _KINDS.get(kind.decode(errors="replace"))
                try:
                    msg = msgspec.json.decode(data, type=cls) if cls else None
                except (msgspec.DecodeError, msgspec.ValidationError):
                    continue
                if msg is not None:
                    (samples if cls is RssSample else events).append(msg)
        return samples, events

    def append(self, kind: str, data: bytes) -> None:
        if not self.path:
            return
        if self._fh is None:
            self._fh = open(self.path, "ab")
        self._fh.write(kind.encode() + b"\t" + data + b"\n")
        self._fh.flush()

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
