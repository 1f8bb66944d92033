"""A UAV's journal (``swarm.kernel.journal``): its samples and events, read back as typed
messages by its next life (``uav/J/history`` answers for them)."""

from __future__ import annotations

import msgspec

from swarm.kernel.journal import JOURNAL_ENV, LineJournal
from swarm.kernel.messages import Event, RssSample

__all__ = ["JOURNAL_ENV", "Journal"]
_KINDS = {"rss": RssSample, "event": Event}


class Journal(LineJournal):
    def earlier(self) -> tuple[list, list]:
        """(samples, events) published by this UAV's earlier lives."""
        samples, events = [], []
        for kind, data in self.entries():
            cls = _KINDS.get(kind)
            try:
                msg = msgspec.json.decode(data, type=cls) if cls else None
            except (msgspec.DecodeError, msgspec.ValidationError):
                continue
            if msg is not None:
                (samples if cls is RssSample else events).append(msg)
        return samples, events
