"""Errors that the CLI turns into one clear line and an exit code."""


class SwarmError(Exception):
    """A failure the user can act on; ``exit_code`` is what the command returns."""

    exit_code = 1


class UsageError(SwarmError):
    """Bad arguments or input (exit 2)."""

    exit_code = 2


class RecordingError(SwarmError):
    """A recording cannot be read (exit 2: bad input)."""

    exit_code = 2
