"""The launcher's view of the bus: the latest estimate and the liveliness tokens of a run."""

from __future__ import annotations

import json
import time

from swarm.kernel.bus import Inbox
from swarm.kernel.errors import SwarmError


CHECK_S = 0.05  # how often a wait calls ``check``, and the longest it pumps at a time


class BusWatch:
    """Estimates and tokens of one run, through an Inbox (nothing else runs in Zenoh
    callbacks than the reply to a query for the launcher's journal).

    ``check`` is called while waiting, so that a dead child ends a wait at once instead of
    after its timeout (the supervisor's ``check_fatal``).
    """

    def __init__(self, session, keys, check=None, journal=None):
        self.inbox = Inbox()
        self.session = session
        self.keys = keys
        self.check = check or (lambda: None)
        self.alive: set[str] = set()
        self.last_estimate: dict | None = None
        self.final = False
        self.barriers: list[int] = []  # steps the fusion waits before, not yet handled
        self.metrics = None  # fed the estimates and events (``feed``)
        self._subs = [
            session.declare_subscriber(keys.estimate, self.inbox.callback("est")),
            session.declare_subscriber(keys.control, self.inbox.callback("ctl")),
            session.liveliness().declare_subscriber(keys.tokens,
                                                    self.inbox.callback("alive"), history=True),
        ]
        if journal is not None:  # what we said, for a recorder that missed it (a backfill)
            from swarm.kernel.bus import JSON

            # answered at once, in Zenoh's thread (a snapshot of the journal): a launcher
            # blocked waiting for the recorder's backfill must not hold up that very backfill
            self._subs.append(session.declare_queryable(
                keys.launcher_history,
                lambda q: q.reply(keys.launcher_history, journal_answer(journal),
                                  encoding=JSON)))

    def feed(self, metrics) -> None:
        """From now on every estimate and event pumped goes to ``metrics.take(key, payload)``
        too (``logs.live_metrics.RunMetrics``)."""
        self.metrics = metrics
        self._subs.append(self.session.declare_subscriber(self.keys.event,
                                                          self.inbox.callback("evt")))

    def pump(self, timeout: float) -> None:
        item = self.inbox.get(timeout)
        while item is not None:
            tag, key, payload, deleted, _ = item
            if self.metrics is not None and tag in ("est", "evt"):
                self.metrics.take(key, payload)
            if tag == "alive":
                role_id = key.split("/alive/", 1)[1]
                (self.alive.discard if deleted else self.alive.add)(role_id)
            elif tag == "ctl":
                try:
                    c = json.loads(payload)
                except ValueError:
                    c = None
                if (isinstance(c, dict) and c.get("action") == "barrier"
                        and c.get("sender") == "fusion" and c.get("run") == self.keys.run
                        and isinstance(c.get("at_step"), int)):
                    self.barriers.append(c["at_step"])
            elif tag == "est":
                try:
                    est = json.loads(payload)
                except ValueError:
                    est = None
                if (isinstance(est, dict) and est.get("sender") == "fusion"
                        and est.get("run") == self.keys.run):
                    self.last_estimate = est
                    if est.get("step", 0) >= 1 and est.get("step") == est.get("mission_steps"):
                        self.final = True
            item = self.inbox.get(0)

    def forget(self, prefix: str) -> None:
        """Drop the tokens starting with ``prefix`` (a child known dead)."""
        self.alive = {a for a in self.alive if not a.startswith(prefix)}

    def wait_started(self, starting: dict[str, float], most: int, timeout: float,
                     log_path) -> None:
        """Pump the bus until at most ``most`` of ``starting`` (name -> when it was started)
        are not yet alive, dropping those that are from it; one not alive ``timeout`` s
        after its start is an error. ``check`` is called every CHECK_S, not once a token
        (the launcher's scans every child)."""
        checked = 0.0
        while True:
            for name in [n for n in starting if n in self.alive]:
                del starting[name]
            if len(starting) <= most:
                return
            late = sorted((n for n, t in starting.items() if time.monotonic() - t > timeout),
                          key=starting.get)
            if late:
                raise SwarmError(f"timed out waiting for {', '.join(late[:5])} to come up "
                                 f"(see {log_path})")
            if time.monotonic() - checked >= CHECK_S:
                self.check()
                checked = time.monotonic()
            self.pump(CHECK_S)

    def wait_prefix(self, prefix: str, timeout: float, log_path) -> None:
        end = time.monotonic() + timeout
        while not any(a.startswith(prefix) for a in self.alive):
            if time.monotonic() > end:
                raise SwarmError(f"timed out waiting for {prefix}* (see {log_path})")
            self.check()
            self.pump(0.05)

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


def recorder_status(session, key: str, timeout: float = 1.0) -> dict | None:
    """What the recorder answering on ``key`` has recorded so far (None: no answer)."""
    try:
        for reply in session.get(key, timeout=timeout):
            if reply.ok is not None:
                return json.loads(reply.ok.payload.to_bytes())
    except Exception:  # no recorder, or a garbled answer: the caller waits or gives up
        return None
    return None


def journal_answer(journal) -> bytes:
    """The launcher's journal ((publisher, bytes) of every event and control it sent) as a
    history reply: {"messages": [[key, text], ...]}, as the fusion answers."""
    return json.dumps({"messages": [[str(pub.key_expr), data.decode()]
                                    for pub, data in list(journal)]}).encode()
