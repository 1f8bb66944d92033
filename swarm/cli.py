"""``swarm``: the command line. Thin: assemble the commands' parsers, run one, turn errors
into one clear line and an exit code.

Exit codes: 0 ok, 1 a check failed (e.g. ``rerun`` found a difference), 2 bad input,
130 interrupted. Each command lives in its own module of ``swarm.commands`` and imports its
heavy dependencies only when it runs, so that ``swarm uav`` (many run at once) loads zenoh +
numpy only.
"""

from __future__ import annotations

import argparse
import sys

from swarm.commands import bench, recordings, report, run, services, sim

COMMAND_MODULES = (run, sim, services, recordings, report, bench)


def build_parser() -> argparse.ArgumentParser:
    from swarm import __version__

    parser = argparse.ArgumentParser(
        prog="swarm",
        description="Distributed UAV swarm simulator for passive RSS localisation of a radio "
                    "source, on Eclipse Zenoh, recorded to MCAP.")
    parser.add_argument("--version", action="version", version=f"swarm {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module in COMMAND_MODULES:
        module.add_parsers(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from swarm.kernel.errors import SwarmError
    from swarm.kernel.scenario import ScenarioError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ScenarioError, SwarmError) as exc:
        code = 2 if isinstance(exc, ScenarioError) else exc.exit_code
        print(f"swarm {args.command}: error: {exc}", file=sys.stderr)
        return code
    except KeyboardInterrupt:
        print(f"swarm {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    except OSError as exc:  # a path we cannot create, read or write: the user's to fix
        print(f"swarm {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
