"""Human output: a rich Console that leaves a broken pipe to the command line.

rich answers a reader that went away (``swarm info FILE | head -1``) with ``SystemExit(1)``;
the command line's convention is the shell's (no message, exit 141), so the Console here
raises BrokenPipeError instead and ``swarm.cli`` decides.
"""

from __future__ import annotations


def console(stream, **kwargs):
    from rich.console import Console

    class PipeAwareConsole(Console):
        def on_broken_pipe(self) -> None:
            raise BrokenPipeError

    return PipeAwareConsole(file=stream, **kwargs)
