"""``swarm view``: watch a run live (in a browser and in Foxglove), or play a recording back
on the same page."""

from __future__ import annotations

from swarm.commands.options import add_zenoh, human
from swarm.kernel.errors import UsageError

DEFAULT_HTTP = "127.0.0.1:8080"
DEFAULT_FOXGLOVE = "127.0.0.1:8765"


def cmd_view(args) -> int:
    from swarm.kernel.bus import StopFlag, config_from_args
    from swarm.kernel.messages import check_run_id
    from swarm.runtime.launcher import as_child
    from swarm.view.server import main

    as_child()
    stop = StopFlag()
    stream = human(args)
    say = lambda text: print(text, file=stream, flush=True)  # noqa: E731
    fox = None if args.no_foxglove else args.foxglove
    if args.file:
        if args.metrics:
            raise UsageError("--metrics: a live run's metrics (a recording has no live ones: "
                             "swarm info and swarm analyze read it)")
        from logs.history import run_ids
        from logs.reader import read_recording

        rec = read_recording(args.file)
        ids = sorted(run_ids(rec))
        run_id = args.run_id or (ids[0] if ids else None)
        if run_id is None:
            raise UsageError(f"{args.file}: not a swarm recording (no run in it)")
        return main(None, run_id, args.http, fox, stop, recording=rec, say=say)
    run_id = check_run_id(args.run_id) if args.run_id else None
    if not args.metrics:
        return main(config_from_args(args), run_id, args.http, fox, stop, say=say)
    from logs.live_metrics import RunMetrics
    from swarm.commands.metrics import check_metrics_address, serve_metrics

    check_metrics_address(args, [("--http", args.http)] + ([("--foxglove", fox)] if fox else []))
    metrics = RunMetrics(run_id)  # (without --run-id: the first run seen, as the page)
    served = serve_metrics(args.metrics, metrics.registry, say)
    try:
        return main(config_from_args(args), run_id, args.http, fox, stop, say=say,
                    tap=metrics.take)
    finally:
        served.close()


def add_view_options(p) -> None:
    """``--view`` on ``swarm run`` and ``swarm replay``: a viewer beside them."""
    g = p.add_argument_group("viewer")
    g.add_argument("--view", action="store_true",
                   help="start a viewer beside it and print its addresses")
    g.add_argument("--view-http", default=DEFAULT_HTTP, metavar="HOST:PORT",
                   help=f"the viewer's page (default {DEFAULT_HTTP})")
    g.add_argument("--view-foxglove", default=DEFAULT_FOXGLOVE, metavar="HOST:PORT",
                   help=f"the viewer's Foxglove server (default {DEFAULT_FOXGLOVE})")


def check_view_ports(args) -> None:
    """A port in use is an error now, before anything starts (exit 2, one line)."""
    from swarm.view.server import check_addresses

    check_addresses([("--view-http", args.view_http), ("--view-foxglove", args.view_foxglove)])


def start_viewer(launcher, run_id: str, args, say) -> None:
    """The viewer as a child of ``launcher`` (it dies with us); returns once it listens."""
    from swarm.runtime.launcher import wait_port
    from swarm.view.server import split_address

    child = launcher.spawn("viewer", "view", "--run-id", run_id, "--http", args.view_http,
                           "--foxglove", args.view_foxglove)
    host, port = split_address(args.view_http, "--view-http")
    wait_port("127.0.0.1" if host in ("0.0.0.0", "") else host, port, 30.0, child)
    child.expected_exit = True  # a viewer that dies costs the run nothing
    say(f"viewer: http://{args.view_http}/ (page) and ws://{args.view_foxglove} (Foxglove)")


def add_parsers(sub) -> None:
    from swarm.commands.metrics import add_metrics_option

    p = sub.add_parser("view", help="watch a run live in a browser and in Foxglove, or play a "
                                    "recording back")
    p.add_argument("file", nargs="?", metavar="FILE.mcap",
                   help="play this recording back instead of following the bus")
    p.add_argument("--run-id", metavar="ID",
                   help="the run to follow (default: the first one seen, and it says which)")
    p.add_argument("--http", default=DEFAULT_HTTP, metavar="HOST:PORT",
                   help=f"where the page is served (default {DEFAULT_HTTP}; 0.0.0.0:8080 for "
                        "other machines)")
    p.add_argument("--foxglove", default=DEFAULT_FOXGLOVE, metavar="HOST:PORT",
                   help=f"the Foxglove WebSocket server (default {DEFAULT_FOXGLOVE})")
    p.add_argument("--no-foxglove", action="store_true", help="no Foxglove server")
    p.add_argument("--json", action="store_true", help="(addresses on stderr)")
    add_metrics_option(p, "the followed run's live")
    add_zenoh(p)
    p.set_defaults(func=cmd_view)
