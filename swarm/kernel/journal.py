"""A process's journal on disk: every message it published, one line each (``kind``, a tab,
the message's JSON).

A SIGKILL takes a process's memory, not its files: a process started again after a kill (a
UAV respawned, a fusion resuming, a host rebooted) reads what its earlier lives published and
answers for it, so a recorder that was down meanwhile still gets it. The file is named by
$SWARM_JOURNAL (the launcher gives each process one in the run's folder and removes them at
the end); without it nothing is written. Lines are flushed, not fsynced: the journal survives
its process, not its machine's disk.
"""

from __future__ import annotations

import os

JOURNAL_ENV = "SWARM_JOURNAL"


class LineJournal:
    def __init__(self, path: str | None = None):
        self.path = path if path is not None else os.environ.get(JOURNAL_ENV)
        self._fh = None

    def entries(self) -> list[tuple[str, bytes]]:
        """(kind, data) of every line the earlier lives wrote; a torn last line (a kill in
        mid-write) is left out."""
        out = []
        if not self.path or not os.path.exists(self.path):
            return out
        with open(self.path, "rb") as fh:
            for line in fh:
                if not line.endswith(b"\n"):
                    continue
                kind, tab, data = line[:-1].partition(b"\t")
                if tab:
                    out.append((kind.decode(errors="replace"), data))
        return out

    def append(self, kind: str, data: bytes) -> None:
        self.append_all([(kind, data)])

    def append_all(self, entries) -> None:
        """(kind, data) lines in one write and one flush."""
        if not self.path or not entries:
            return
        if self._fh is None:
            self._fh = open(self.path, "ab")
        self._fh.write(b"".join(kind.encode() + b"\t" + data + b"\n" for kind, data in entries))
        self._fh.flush()

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
