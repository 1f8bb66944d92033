"""Zenoh session helpers shared by every service: config from common flags, publishers, inbox.

Rules learnt on this stack (see DESIGN.md): multicast scouting off, explicit endpoints;
reliable + BLOCK congestion control where loss matters; never call Zenoh or block inside a
callback (callbacks only put into a queue); close the session explicitly on exit (an open
session keeps the interpreter alive).
"""

from __future__ import annotations

import json
import queue
import signal
import socket
import time

import zenoh

DEFAULT_PORT = 7447


def free_port() -> int:
    """A TCP port that was free a moment ago (bind 0, read, release)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def make_config(mode: str = "client", connect=(), listen=(), config_file: str | None = None,
                extra: dict | None = None) -> "zenoh.Config":
    """A Zenoh config: the file (if any) first, then the flags, which win."""
    if config_file:
        try:
            conf = zenoh.Config.from_file(config_file)
        except Exception as exc:  # zenoh raises ZError with the parser's message
            from swarm.kernel.errors import UsageError

            raise UsageError(f"--zenoh-config {config_file}: {exc}") from None
    else:
        conf = zenoh.Config()
        conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("mode", json.dumps(mode))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if mode != "router" and not connect and not config_file:
        conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{DEFAULT_PORT}"]))
    for key, value in (extra or {}).items():
        conf.insert_json5(key, json.dumps(value))
    return conf


def config_from_args(args, mode: str = "client") -> "zenoh.Config":
    return make_config(mode, connect=getattr(args, "connect", []) or [],
                       listen=getattr(args, "listen", []) or [],
                       config_file=getattr(args, "zenoh_config", None))


def open_session(conf, retries: float = 10.0):
    """Open a session, retrying while the router is not up yet (services may start first).

    Zenoh's own logging follows RUST_LOG (e.g. ``RUST_LOG=zenoh=debug``), as in its examples.
    """
    zenoh.try_init_log_from_env()
    deadline = time.monotonic() + retries
    while True:
        try:
            return zenoh.open(conf)
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def leave(*declared, drain_s: float = 0.05) -> None:
    """A service's way out: let the reliable queue drain, then undeclare tokens, queryables
    and subscribers (the caller closes the session)."""
    time.sleep(drain_s)
    for entity in declared:
        entity.undeclare()


def reliable_publisher(session, key: str):
    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                     reliability=zenoh.Reliability.RELIABLE)


class Inbox:
    """A thread-safe queue fed by Zenoh callbacks; the service loop reads it with timeouts."""

    def __init__(self):
        self._q: queue.Queue = queue.Queue()
        self.on_query = None  # queries put here are answered by get(), in the caller's thread

    def callback(self, tag: str):
        def cb(sample):
            # Copy out of Zenoh objects here: nothing else happens in the callback.
            self._q.put((tag, str(sample.key_expr), sample.payload.to_bytes(),
                         sample.kind == zenoh.SampleKind.DELETE, sample.timestamp))

        return cb

    def get(self, timeout: float | None):
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if end is None else max(0.0, end - time.monotonic())
            try:
                item = self._q.get(timeout=left)
            except queue.Empty:
                return None
            if item[0] == "query" and self.on_query is not None:
                try:
                    self.on_query(item[2])
                finally:
                    del item
                continue
            return item

    def put(self, item) -> None:
        self._q.put(item)


class StopFlag:
    """Set by SIGINT/SIGTERM so that service loops end cleanly and close their session.

    A plain attribute, not a threading.Event: setting an Event from a signal handler can
    deadlock on the Event's own lock when the signal lands inside ``Event.wait``.
    """

    def __init__(self, install: bool = True):
        self._set = False
        if install:
            for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
                signal.signal(sig, self._handler)

    def _handler(self, signum, frame):
        self._set = True

    def __bool__(self) -> bool:
        return self._set

    def set(self) -> None:
        self._set = True

    def wait(self, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while not self._set:
            left = end - time.monotonic()
            if left <= 0:
                break
            time.sleep(min(left, 0.05))
        return self._set


def timestamp_seconds(ts) -> float | None:
    """A Zenoh timestamp (NTP64 inside) as float seconds since the epoch."""
    if ts is None:
        return None
    try:
        return ts.get_time().timestamp()
    except Exception:
        return None
