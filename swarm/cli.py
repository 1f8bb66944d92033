"""``swarm``: the command line. Thin: assemble the commands' parsers, run one, turn errors
into one clear line and an exit code.

Exit codes: 0 ok, 1 a check failed (e.g. ``rerun`` found a difference), 2 bad input,
130 interrupted. Each command lives in its own module of ``swarm.commands`` and imports its
heavy dependencies only when it runs, so that ``swarm uav`` (many run at once) loads zenoh +
numpy only.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys

from swarm.commands import (analysis, bench, chaos, check, conform, lab, mutants, plugins,
                            recordings, reference, report, run, services, shrink, sim, view)

COMMAND_MODULES = (run, sim, services, recordings, report, check, chaos, conform, mutants,
                   shrink, view, analysis, plugins, reference, bench, lab)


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


def interrupt_on_signals() -> None:
    """SIGTERM and SIGHUP stop a command like Ctrl-C does (cleanup runs, files are finished),
    with the exit code of the signal. Installed explicitly, also for SIGINT: a command started
    in the background of a script inherits SIGINT ignored. Services replace these with their
    own stop flag."""
    from swarm.kernel.errors import Interrupted

    def handler(signum, frame):
        raise Interrupted(signum)

    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, handler)


def _quiet_stdout() -> None:
    """After a broken pipe: point stdout at /dev/null so that the interpreter's last flush
    does not print a second error."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def main(argv: list[str] | None = None, parser=None) -> int:
    """``parser``: one already built (the zygote builds it once for all the UAVs it forks:
    17 ms each, 17 s of CPU for a thousand)."""
    from swarm.kernel.errors import SwarmError
    from swarm.kernel.scenario import ScenarioError

    parser = parser or build_parser()
    args = parser.parse_args(argv)
    args.root_parser = parser  # (swarm reference documents the whole command line)
    interrupt_on_signals()
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # a reader that went away (| head) is seen here, not at exit
        return code
    except (ScenarioError, SwarmError) as exc:
        code = 2 if isinstance(exc, ScenarioError) else exc.exit_code
        print(f"swarm {args.command}: error: {exc}", file=sys.stderr)
        return code
    except KeyboardInterrupt as exc:
        print(f"swarm {args.command}: interrupted", file=sys.stderr)
        return getattr(exc, "exit_code", 130)
    except BrokenPipeError:  # the reader of our output left (| head -1): as cat would, quietly
        _quiet_stdout()
        return 128 + signal.SIGPIPE
    except OSError as exc:  # a path we cannot create, read or write: the user's to fix
        print(f"swarm {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
