"""Zenoh session helpers shared by every service: config from common flags, publishers, inbox.

Rules learnt on this stack: multicast scouting off, explicit endpoints;
reliable + BLOCK congestion control where loss matters; never call Zenoh or block inside a
callback (callbacks only put into a queue); close the session explicitly on exit (an open
session keeps the interpreter alive).
"""

from __future__ import annotations

import collections
import json
import os
import queue
import re
import signal
import socket
import threading
import time

import msgspec
import zenoh

from swarm.kernel.errors import UsageError

DEFAULT_PORT = 7447
ENDPOINT_RE = re.compile(r"^(?P<proto>[a-z][a-z0-9-]*)/(?P<addr>[^/?#].*)$")
HOST_PORT_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")
JSON = zenoh.Encoding.APPLICATION_JSON


def check_endpoint(endpoint: str, flag: str = "--connect") -> str:
    """A Zenoh endpoint ``<protocol>/<address>``; host:port protocols need a valid port."""
    m = ENDPOINT_RE.match(endpoint or "")
    ok = m is not None
    if ok and m["proto"] in HOST_PORT_PROTOCOLS:
        host, _, port = m["addr"].split("?")[0].split("#")[0].rpartition(":")
        ok = bool(host) and port.isdigit() and 0 < int(port) < 65536
    if not ok:
        raise UsageError(f"{flag} {endpoint!r}: not a Zenoh endpoint (expected "
                         f"<protocol>/<host>:<port>, e.g. tcp/198.18.0.1:7447)")
    return endpoint


def _zenoh_message(exc: Exception) -> str:
    """A ZError's text without the Rust source location."""
    return str(exc).split(" at /", 1)[0].strip()


def free_port() -> int:
    """A TCP port that was free a moment ago (bind 0, read, release)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def make_config(mode: str = "client", connect=(), listen=(), config_file: str | None = None,
                extra: dict | None = None) -> "zenoh.Config":
    """A Zenoh config: the file (if any) first, then the flags, which win."""
    for ep in connect:
        check_endpoint(ep, "--connect")
    for ep in listen:
        check_endpoint(ep, "--listen")
    if config_file:
        try:
            conf = zenoh.Config.from_file(config_file)
        except Exception as exc:  # zenoh raises ZError with the parser's message
            raise UsageError(f"--zenoh-config {config_file}: {_zenoh_message(exc)}") from None
    else:
        conf = zenoh.Config()
        conf.insert_json5("scouting/multicast/enabled", "false")
        # Zenoh's shared memory gives each session a counter from one machine-wide segment:
        # past ~353 sessions a router refuses the next ("No available SHM counters", seen
        # at 354 of 1000 UAVs). Our messages are small (SHM starts at 3 KB): none needed.
        conf.insert_json5("transport/shared_memory/enabled", "false")
    try:
        conf.insert_json5("mode", json.dumps(mode))
        if connect:
            conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
        if listen:
            conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
        if mode != "router" and not connect and not config_file:
            conf.insert_json5("connect/endpoints",
                              json.dumps([f"tcp/127.0.0.1:{DEFAULT_PORT}"]))
        for key, value in (extra or {}).items():
            conf.insert_json5(key, json.dumps(value))
    except zenoh.ZError as exc:
        raise UsageError(f"Zenoh configuration: {_zenoh_message(exc)}") from None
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
        except zenoh.ZError as exc:
            if time.monotonic() > deadline:
                try:
                    where = ", ".join(json.loads(conf.get_json("connect/endpoints"))) or \
                        "the configured endpoints"
                except (zenoh.ZError, ValueError, TypeError):
                    where = "the configured endpoints"
                raise UsageError(f"cannot reach a Zenoh router at {where} "
                                 f"({_zenoh_message(exc)})") from None
            time.sleep(0.2)


def leave(*declared, flushed: bool = False, drain_s: float = 0.05) -> None:
    """A service's way out: undeclare tokens, queryables and subscribers (the caller closes
    the session). Unless ``flush`` saw what it published delivered (``flushed``), it first
    gives the reliable queue ``drain_s`` to drain: a guess, and at a thousand UAVs ending at
    once not enough (goodbyes were lost)."""
    if not flushed:
        time.sleep(drain_s)
    for entity in declared:
        entity.undeclare()


class _Upto(msgspec.Struct):
    sender: str
    seq: int


def flush(session, key: str, timeout: float = 2.0, upto: tuple[str, int] | None = None
          ) -> bool:
    """Wait until everything ``session`` put before has reached ``key``'s queryables (the
    recorders' ``recorder/flush``; a wildcard reaches each); every answer is waited for.
    ``upto`` (sender, seq): the last message to wait for, which the recorder answers once it
    has it: Zenoh orders per key, not across keys, and a query may overtake a message put
    before it (goodbyes were lost so at N = 1000). Without, the answer comes behind what
    arrived before the query. False: none in time (or nobody answers)."""
    payload = msgspec.json.encode(_Upto(*upto)) if upto is not None else None
    try:
        return any([reply.ok is not None
                    for reply in session.get(key, timeout=timeout, payload=payload)])
    except zenoh.ZError:  # (a session already closing)
        return False


def read_upto(payload: bytes) -> tuple[str, int] | None:
    """A flush query's (sender, seq), or None (an empty or foreign payload: answer at once)."""
    try:
        u = msgspec.json.decode(payload, type=_Upto) if payload else None
    except (msgspec.ValidationError, msgspec.DecodeError):
        return None
    return None if u is None else (u.sender, u.seq)


def ask_all(session, key: str, timeout: float):
    """Every reply to a query, also several on one key (the leader's and each standby's
    ``fusion/history``): Zenoh's default consolidation would keep one of them."""
    return session.get(key, timeout=timeout, consolidation=zenoh.ConsolidationMode.NONE)


def reliable_publisher(session, key: str, encoding=JSON):
    """Reliable, BLOCK congestion control (nothing dropped), payloads tagged with their
    encoding (application/json) so that any Zenoh tool can decode them."""
    return session.declare_publisher(key, encoding=encoding,
                                     congestion_control=zenoh.CongestionControl.BLOCK,
                                     reliability=zenoh.Reliability.RELIABLE)


def live_tokens(session, key: str, timeout: float = 2.0) -> list[str]:
    """Keys of the liveliness tokens matching ``key`` that are held right now (the router
    answers at once; the timeout only bounds a router that does not)."""
    return sorted(str(r.ok.key_expr) for r in session.liveliness().get(key, timeout=timeout)
                  if r.ok is not None)


def asked_uav(query) -> int | None:
    """The UAV a query names with ``?uav=J`` (None: none, or not an id): a queryable that
    answers for every UAV answers for that one alone."""
    try:
        value = query.parameters.get("uav")
        return int(value) if value is not None else None
    except (ValueError, zenoh.ZError):
        return None


def refuse_if_live(session, key: str, what: str) -> None:
    """A second process in the same role would take the first one's messages as its own."""
    held = live_tokens(session, key)
    if held:
        raise UsageError(f"{what} is already live on this router ({held[0]}"
                         f"{f' and {len(held) - 1} more' if len(held) > 1 else ''})")


WAKE = ("wake", "", b"", False, None)  # in an Inbox's queue: a signal came, look at the stop flag


class Inbox:
    """A thread-safe queue fed by Zenoh callbacks; the service loop reads it with timeouts."""

    def __init__(self):
        self._q: queue.Queue = queue.Queue()
        self._front: collections.deque = collections.deque()  # (put_back: the reader's own)
        self.on_query = None  # queries put here are answered by get(), in the caller's thread
        self.wakes_on_signals = False  # (see wake_on_signals)

    def callback(self, tag: str):
        def cb(sample):
            # Copy out of Zenoh objects here: nothing else happens in the callback.
            self._q.put((tag, str(sample.key_expr), sample.payload.to_bytes(),
                         sample.kind == zenoh.SampleKind.DELETE, sample.timestamp))

        return cb

    def wake_on_signals(self) -> bool:
        """Let a signal (a stop: SIGINT, SIGTERM) end a wait in ``get`` at once, so that a
        service may wait long: each timed wake-up costs CPU (~0.2 ms on this machine's VM;
        a thousand UAVs waking five times a second took most of a core). Python's signal
        handling writes to a pipe (``signal.set_wakeup_fd``); a thread blocked on it puts
        a wake-up in the queue. False (nothing done) outside the main thread."""
        if threading.current_thread() is not threading.main_thread():
            return False
        r, w = os.pipe()
        os.set_blocking(w, False)
        signal.set_wakeup_fd(w, warn_on_full_buffer=False)

        def watch():
            while os.read(r, 64):
                self._q.put(WAKE)

        threading.Thread(target=watch, name="signal-wake", daemon=True).start()
        self.wakes_on_signals = True
        return True

    def get(self, timeout: float | None):
        """The next item, or None after ``timeout`` seconds (or sooner, on a signal)."""
        if self._front:
            return self._front.popleft()
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if end is None else max(0.0, end - time.monotonic())
            try:
                item = self._q.get(timeout=left)
            except queue.Empty:
                return None
            if item is WAKE:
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

    def put_back(self, items) -> None:
        """Items the reader took out of turn, got again before anything else, in their order
        (putting them at the back let newer ones overtake them: a UAV back from a pause then
        skipped ticks, or not, as the arrivals fell). The reading thread's only."""
        self._front.extendleft(reversed(list(items)))


class StopFlag:
    """Set by SIGINT/SIGTERM so that service loops end cleanly and close their session.

    A plain attribute, not a threading.Event: setting an Event from a signal handler can
    deadlock on the Event's own lock when the signal lands inside ``Event.wait``.
    """

    def __init__(self, install: bool = True):
        self._set = False
        self.signum: int | None = None
        if install:
            for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
                signal.signal(sig, self._handler)

    def _handler(self, signum, frame):
        self._set = True
        self.signum = signum

    @property
    def exit_code(self) -> int:
        """0, or 128 + the signal that stopped the service (130 Ctrl-C, 143 SIGTERM)."""
        return 128 + self.signum if self.signum else 0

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
