"""The fusion's words to one UAV, taken in the order of the steps they close.

A member hears one word at every close: its waypoint for step k + 1 when its sample of step
k was fused, else a tick for step k. They come on two keys, and Zenoh orders messages per
key, not across keys: measured here, a subscriber of two keys published in turn from one
session saw 31-38 of 4000 swapped after a 2 s SIGSTOP. A paused UAV that answered a later
tick before the waypoint still in flight would loiter where ``swarm sim`` flies, so a word
that comes after a gap waits (bounded) for the one missing, which every word's ``since``
(the close of the member's first word) says was sent.
"""

from __future__ import annotations

import heapq

import msgspec

GAP_WAIT_S = 5.0  # a word known to be sent but not here by then was lost: go on without it


class _Peek(msgspec.Struct):
    step: int
    since: int = 0


_peek = msgspec.json.Decoder(_Peek)


def close_of(tag: str, step: int) -> int:
    """The step a word says closed: a waypoint's (for ``step``) is the step before."""
    return step - 1 if tag == "wp" else step


class Words:
    """A reorder buffer of bus items (``"wp"`` or ``"tick"``) by the step each closes."""

    def __init__(self):
        self.held: list = []  # heap of (close, arrival, since, item)
        self.arrivals = 0
        self.gap_until: float | None = None

    def add(self, item) -> None:
        tag, payload = item[0], item[2]
        try:
            p = _peek.decode(payload)
        except (msgspec.ValidationError, msgspec.DecodeError):
            close, since = -1, 0  # garbage: handed on at once, to be refused and counted
        else:
            close, since = close_of(tag, p.step), p.since
        heapq.heappush(self.held, (close, self.arrivals, since, item))
        self.arrivals += 1

    def next(self, expected: int, now: float):
        """The next item to act on, or None. ``expected``: the close whose word the UAV has
        not had yet (its last step measured; 0: a new life, any word will do)."""
        if not self.held:
            return None
        close, _n, since, item = self.held[0]
        if 0 < expected < close and since <= expected:  # the word of close ``expected`` was
            if self.gap_until is None:  # sent (a member since) and is not here yet
                self.gap_until = now + GAP_WAIT_S
            if now < self.gap_until:
                return None
        self.gap_until = None
        heapq.heappop(self.held)
        return item

    def wait_s(self, now: float, idle: float) -> float:
        """How long to wait for the bus: ``idle``, or until a gap's wait ends."""
        return idle if self.gap_until is None else max(0.0, min(idle, self.gap_until - now))
