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
# lets through, and a refused TLS handshake at warn level: a secure router logs at those
# levels and keeps, of them, one line per refusal (what the run's summary counts).
DENIAL_LOG = "zenoh::net::routing::interceptor::access_control=trace,zenoh_link_tls=warn"
DENIED = re.compile(rb"CertCommonName\(([^)]*)\).* is unauthorized to (\w+) \((\w+)\) on (\S+)")
DENIED_PREFIX = "swarm router: denied"
REFUSED_PREFIX = "swarm router: refused a link"


def log_denials() -> None:
    """From now on this process's stderr (Zenoh's log, ours) goes through a filter thread
    that drops the access control's "authorized" lines and turns each refusal into one
    line: ``swarm router: denied uav-1 put (ingress) on swarm/R/uav/2/rss`` or ``swarm router:
    refused a link: <why>``. Set before the session opens (Zenoh reads RUST_LOG then)."""
    import threading

    rust = os.environ.get("RUST_LOG")
    os.environ["RUST_LOG"] = f"{rust},{DENIAL_LOG}" if rust else f"error,{DENIAL_LOG}"
    read_end, write_end = os.pipe()
    real = os.dup(2)
    os.dup2(write_end, 2)
    os.close(write_end)

    def pump() -> None:
        with os.fdopen(read_end, "rb") as src, os.fdopen(real, "wb", buffering=0) as dst:
            for line in src:
                if b" is authorized to " in line:
                    continue
                m = DENIED.search(line)
                if m:
                    who, action, flow, key = (g.decode(errors="replace") for g in m.groups())
                    line = f"{DENIED_PREFIX} {who} {action.lower()} ({flow}) on {key}\n".encode()
                elif b"zenoh_link_tls" in line and (b"WARN" in line or b"ERROR" in line):
                    why = ANSI.sub(b"", line).split(b"zenoh_link_tls::unicast:", 1)[-1]
                    line = f"{REFUSED_PREFIX}: {why.decode(errors='replace').strip()}\n".encode()
                dst.write(line)

    threading.Thread(target=pump, daemon=True, name="denials").start()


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


def run_from_args(args) -> int:
    os.environ.setdefault("ZENOH_RUNTIME", RUNTIME)
    if getattr(args, "log_denials", False):
        log_denials()
    stop = StopFlag()
    conf = router_config(args.listen, args.zenoh_config)
    import json

    if args.connect:  # a mesh of routers: a lost peer is retried within a second
        conf.insert_json5("connect/endpoints", json.dumps(args.connect))
        conf.insert_json5("connect/retry", json.dumps(
            {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}))
    if getattr(args, "lease_s", None):
        conf.insert_json5("transport/link/tx/lease", json.dumps(int(args.lease_s * 1000)))
        # a link that cannot take what is sent (a peer cut off silently) is closed within
        # the lease too, rather than blocking what this router forwards to everyone else
        conf.insert_json5("transport/link/tx/queue/congestion_control/block/wait_before_close",
                          json.dumps(int(args.lease_s * 1e6)))

    def ready(session):
        where = ', '.join(args.listen) or (args.zenoh_config and f"the endpoints of "
                                           f"{args.zenoh_config}") or f"tcp/0.0.0.0:{DEFAULT_PORT}"
        print(f"swarm router {session.info.zid()} listening on {where}", file=sys.stderr,
              flush=True)

    return main(conf, stop, ready)
