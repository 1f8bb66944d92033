"""``swarm router``: a Zenoh router in a Python session (no zenohd binary needed)."""

from __future__ import annotations

import os
import re
import sys

from swarm.kernel.bus import DEFAULT_PORT, StopFlag, make_config, open_session


def main(config, stop: StopFlag, ready=None) -> int:
    session = open_session(config, retries=0)
    try:
        if ready:
            ready(session)
        while not stop.wait(0.5):
            pass
    finally:
        session.close()
    return stop.exit_code


# Zenoh's access control names what it refuses only at trace level, beside every message it
# lets through, and a refused TLS handshake at warn level (its log goes to stdout): a secure
# router logs at those levels and keeps, of them, one line per refusal (what the run's summary
# counts).
DENIAL_LOG = "zenoh::net::routing::interceptor::access_control=trace,zenoh_link_tls=warn"
DENIAL = re.compile(rb"(?:(\w{16,}) on \S*CertCommonName\(([^)]*)\)\S*|Using cached result: "
                    rb"(\w{16,})) is (un)?authorized to ([\w /]+?) \((\w+)\) on (\S+)")
DENIED_PREFIX = "swarm router: denied"
REFUSED_PREFIX = "swarm router: refused a link"
TLS_REFUSAL = re.compile(rb"zenoh_link_tls::unicast\S*: (.*)")


def log_denials() -> None:
    """From now on this process's output (Zenoh's log, ours) goes through a filter thread
    that drops what the access control let through and turns each refusal into one line:
    ``swarm router: denied uav-1 put (ingress) on swarm/R/uav/2/rss`` or ``swarm router:
    refused a link: <why>``. Set before the session opens (Zenoh reads RUST_LOG then)."""
    import threading

    rust = os.environ.get("RUST_LOG")
    os.environ["RUST_LOG"] = f"{rust},{DENIAL_LOG}" if rust else f"error,{DENIAL_LOG}"
    read_end, write_end = os.pipe()
    real = os.dup(2)
    for fd in (1, 2):
        os.dup2(write_end, fd)
    os.close(write_end)
    names: dict = {}  # session id -> its certificate's common name; "sweeps": see below

    def pump() -> None:
        with os.fdopen(read_end, "rb") as src, os.fdopen(real, "wb", buffering=0) as dst:
            for line in src:
                out = denial_line(ANSI.sub(b"", line), names)
                if out is not None:
                    dst.write(out)

    threading.Thread(target=pump, daemon=True, name="denials").start()


SWEEP = re.compile(rb"ACL \((\w+)\): caching permissions for `([^`]*)`")
ACTIONS = 9  # the message kinds a sweep rules on, one line each


def denial_line(line: bytes, names: dict) -> bytes | None:
    """What a line of the router's output becomes: itself, its one-line refusal, or nothing
    (the access control's own line about a message it let through, or one of the lines with
    which it works out, for a key just declared, what every kind of message on it would get:
    rulings, not refusals)."""
    sweeps = names.setdefault(b"sweeps", {})  # (flow, key) -> lines of its sweep still due
    w = SWEEP.search(line)
    if w:
        sweeps[(w.group(1).lower(), w.group(2))] = ACTIONS
        return None
    m = DENIAL.search(line)
    if m:
        zid, cn, cached, un, action, flow, key = m.groups()
        if cn is not None:
            names[zid] = cn.decode(errors="replace")
        due = sweeps.get((flow.lower(), key), 0)
        if cached is None and due:
            sweeps[(flow.lower(), key)] = due - 1
            return None
        if not un:
            return None
        who = names.get(zid or cached, "?")
        what = action.decode().strip().lower().replace(" ", "-")
        return f"{DENIED_PREFIX} {who} {what} ({flow.decode()}) on {key.decode()}\n".encode()
    if b"zenoh::net::routing::interceptor::access_control" in line:
        return None  # its other trace lines (a policy's set-up)
    t = TLS_REFUSAL.search(line)
    if t and (b"WARN" in line or b"ERROR" in line):
        return f"{REFUSED_PREFIX}: {t.group(1).decode(errors='replace').strip()}\n".encode()
    if b"Skipping name verification" in line:
        return None  # (the routers' mesh: each checks the other's certificate, not its name)
    return line


ANSI = re.compile(rb"\x1b\[[0-9;]*m")


def router_config(listen=(), config_file=None):
    """Router mode, listening on ``listen`` (default tcp/0.0.0.0:7447), no multicast scouting."""
    if not listen and not config_file:
        listen = [f"tcp/0.0.0.0:{DEFAULT_PORT}"]
    # a session per UAV: Zenoh's default cap of 1000 sessions is below a 1000-UAV run's count
    extra = None if config_file else {"transport/unicast/max_sessions": MAX_SESSIONS}
    return make_config("router", listen=list(listen), config_file=config_file, extra=extra)


MAX_SESSIONS = 10100  # the scenario's largest swarm (10 000 UAVs) and the run's services


# Zenoh closes a link that lost its peer with SO_LINGER (10 s): the close blocks the thread
# of the link's receive pool while unsent data stays queued. With the default two threads,
# two UAVs cut off silently at once stalled this router (every other link) for 10 s; more
# threads leave the others served. Read by Zenoh from the environment at its first use.
RUNTIME = "(rx: (worker_threads: 8))"


def run_from_spec(spec) -> int:
    """The router a ``swarm.kernel.specs.RouterSpec`` describes, until stopped."""
    os.environ.setdefault("ZENOH_RUNTIME", RUNTIME)
    if spec.log_denials:
        log_denials()
    stop = StopFlag()
    bus = spec.bus
    conf = router_config(bus.listen, bus.zenoh_config)
    import json

    if bus.connect:  # a mesh of routers: a lost peer is retried within a second
        conf.insert_json5("connect/endpoints", json.dumps(bus.connect))
        conf.insert_json5("connect/retry", json.dumps(
            {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}))
    if spec.lease_s:
        conf.insert_json5("transport/link/tx/lease", json.dumps(int(spec.lease_s * 1000)))
        # a link that cannot take what is sent (a peer cut off silently) is closed within
        # the lease too, rather than blocking what this router forwards to everyone else
        conf.insert_json5("transport/link/tx/queue/congestion_control/block/wait_before_close",
                          json.dumps(int(spec.lease_s * 1e6)))

    def ready(session):
        where = ', '.join(bus.listen) or (bus.zenoh_config and f"the endpoints of "
                                          f"{bus.zenoh_config}") or f"tcp/0.0.0.0:{DEFAULT_PORT}"
        print(f"swarm router {session.info.zid()} listening on {where}", file=sys.stderr,
              flush=True)

    return main(conf, stop, ready)
