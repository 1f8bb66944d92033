"""A command of the tool run as a child with a time bound, stopped the way Ctrl-C stops it
(what chaos, conform, mutants and shrink run their missions with)."""

from __future__ import annotations

import subprocess


def run_bounded(cmd: list[str], timeout: float):
    """Run ``cmd`` in its own process group. Past ``timeout``, or when we are interrupted,
    it is stopped as Ctrl-C stops a run (SIGINT: it heals, finishes its recording and says
    its verdict), then killed. Returns (result, "timeout" | "interrupted" | None)."""
    import os
    import signal

    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    why = None
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        why = "timeout"
    except KeyboardInterrupt:
        why = "interrupted"
    if why is not None:
        out, err = "", ""
        for sig, wait in ((signal.SIGINT, 60), (signal.SIGKILL, 10)):
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                out, err = proc.communicate(timeout=wait)
                break
            except (subprocess.TimeoutExpired, KeyboardInterrupt):
                continue  # a second Ctrl-C, or deaf: the next signal
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err), why
