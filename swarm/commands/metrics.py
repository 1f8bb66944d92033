"""``--metrics HOST:PORT`` on ``swarm run``, ``swarm view``, ``swarm fusion`` and ``swarm
record``: live metrics for Prometheus (``logs.live_metrics``), the address checked like the
viewer's (a port in use: exit 2, one line), served by prometheus-client's HTTP server."""

from __future__ import annotations


def add_metrics_option(p, what: str) -> None:
    p.add_argument("--metrics", metavar="HOST:PORT",
                   help=f"serve {what} metrics for Prometheus (OpenMetrics text at "
                        "http://HOST:PORT/metrics, labelled by run; docs/guides/demo.md)")


def check_metrics_address(args, others=()) -> None:
    """--metrics can be listened on, and is none of ``others`` ((flag, HOST:PORT) of the
    same command): exit 2, one line, before anything starts."""
    if not getattr(args, "metrics", None):
        return
    from swarm.view.server import check_addresses

    check_addresses([*others, ("--metrics", args.metrics)])


def serve_metrics(address: str, registry, say=None):
    """prometheus-client's server for ``registry`` on ``address`` (``logs.live_metrics.
    Served``; its ``close()`` stops it); ``say`` is told where."""
    from logs.live_metrics import Served
    from swarm.kernel.errors import UsageError
    from swarm.view.server import split_address

    host, port = split_address(address, "--metrics")
    try:
        served = Served(registry, host, port)
    except OSError as exc:  # (taken since it was checked)
        raise UsageError(f"--metrics {address}: {exc.strerror or exc}") from None
    if say is not None:
        say(f"metrics: http://{address}/metrics (Prometheus)")
    return served


def with_metrics(args, collector_of, run):
    """``run(hook)`` (a service's main), with ``hook(obj)`` serving ``collector_of(obj)``'s
    metrics on --metrics from the moment the service tells it its state (``swarm fusion``:
    ``FusionCollector``; ``swarm record``: ``RecorderCollector``) until ``run`` returns.
    Without --metrics, ``run(None)``."""
    if not getattr(args, "metrics", None):
        return run(None)
    from logs.live_metrics import collector_registry

    check_metrics_address(args)
    held = []
    try:
        return run(lambda obj: held.append(serve_metrics(args.metrics, collector_registry(
            collector_of(obj)))))
    finally:
        for served in held:
            served.close()
