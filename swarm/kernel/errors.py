"""Errors that the CLI turns into one clear line and an exit code."""


EXIT_WRITE_FAILED = 74  # sysexits' EX_IOERR: a service could not write its output (disk full)


class SwarmError(Exception):
    """The command did not do what it was asked (a check failed, data was lost, a process it
    needed died, a run differs from another), named in one line.

    ``exit_code`` is what the command returns."""

    exit_code = 1


class UsageError(SwarmError):
    """Bad arguments or input (exit 2)."""

    exit_code = 2


class Undecided(SwarmError):
    """A verdict that could not be reached: nothing was refuted, but what would decide it
    could not be seen (a recording cut before anything could be checked or compared): exit
    3, the checker's "unknown"."""

    exit_code = 3


class RecordingError(SwarmError):
    """A recording cannot be read (exit 2: bad input)."""

    exit_code = 2


class Interrupted(KeyboardInterrupt):
    """Stopped by a signal: the exit code is 128 + its number (130 Ctrl-C, 143 SIGTERM,
    129 SIGHUP), the shell's convention."""

    def __init__(self, signum: int = 2):
        super().__init__(signum)
        self.signum = signum
        self.exit_code = 128 + signum
