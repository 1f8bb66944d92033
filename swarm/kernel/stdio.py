"""The stdio protocol, version 1: a UAV or a fusion written in any language, as a program that
reads one JSON object per line on stdin and writes one per line on stdout (its stderr goes to
the run's log), as Maelstrom's nodes do. The adapter (``swarm uav/fusion --spec`` with an
``exec``) owns the bus: the Zenoh session, liveliness, sequence numbers, journals, backfill
and the lockstep barrier; the program only does the domain logic.

``StdioProgram`` is the adapter's side of the pipe: it starts the program in the adapter's
own process group (so a fault's kill, stop or pause takes both), sends messages, reads
replies with a deadline, and turns anything outside the protocol into a
``ProtocolViolation`` naming the role, the step and the line. The messages themselves are
in ``docs/design/protocol.md``.
"""

from __future__ import annotations

import json
import math
import queue
import subprocess
import threading

from swarm.kernel.errors import SwarmError

PROTOCOL = 1
REPLY_TIMEOUT_S = 60.0  # how long a tick or a close may take the program to answer
STOP_S = 5.0  # a program told to stop exits 0 within this
EXIT_PROTOCOL = 5  # the adapter's exit status when its program broke the protocol


class ProtocolViolation(SwarmError):
    """The program broke the stdio protocol; the message names role, step and line."""

    exit_code = EXIT_PROTOCOL

    def __init__(self, role: str, step, why: str, line: str | None = None):
        where = f"step {step}" if step is not None else "start"
        shown = f": {line.strip()[:200]!r}" if line is not None else ""
        super().__init__(f"protocol violation: {role} program at {where}: {why}{shown}")


class StdioProgram:
    def __init__(self, argv: list[str], role: str, timeout_s: float = REPLY_TIMEOUT_S):
        self.role = role
        self.argv = list(argv)
        self.timeout_s = timeout_s
        try:
            self.proc = subprocess.Popen(self.argv, stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE, bufsize=0)
        except OSError as exc:
            raise ProtocolViolation(role, None, f"cannot start {self.argv[0]!r}: "
                                                f"{exc.strerror or exc}") from None
        self.lines: queue.Queue = queue.Queue()
        threading.Thread(target=self._read, daemon=True, name=f"{role} stdout").start()

    def _read(self) -> None:
        for raw in self.proc.stdout:
            self.lines.put(raw.decode(errors="replace"))
        self.lines.put(None)  # end of output: the program closed it or exited

    # -- out ----------------------------------------------------------------------------------
    def send(self, message: dict, step=None) -> None:
        try:
            self.proc.stdin.write(json.dumps(message, allow_nan=False).encode() + b"\n")
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError, ValueError):
            raise ProtocolViolation(self.role, step, "exited early"
                                    + self._exit_note()) from None

    # -- in -----------------------------------------------------------------------------------
    def receive(self, step, expected: tuple[str, ...]) -> dict:
        """The next message, which must be one of ``expected`` types."""
        try:
            line = self.lines.get(timeout=self.timeout_s)
        except queue.Empty:
            raise ProtocolViolation(self.role, step, f"no answer within {self.timeout_s:g} s "
                                    f"(expected {' or '.join(expected)})") from None
        if line is None:
            raise ProtocolViolation(self.role, step, "exited early" + self._exit_note())
        try:
            msg = json.loads(line, parse_constant=_no_constant)
        except ValueError as exc:
            raise ProtocolViolation(self.role, step, f"not one JSON object: {exc}",
                                    line) from None
        if not isinstance(msg, dict) or msg.get("type") not in expected:
            got = msg.get("type") if isinstance(msg, dict) else type(msg).__name__
            raise ProtocolViolation(self.role, step, f"a {got!r} message where "
                                    f"{' or '.join(expected)} was due", line)
        msg["_line"] = line
        return msg

    def extra_line(self) -> str | None:
        """A line the program wrote that nobody asked for, if there is one now."""
        try:
            return self.lines.get_nowait()
        except queue.Empty:
            return None

    # -- end ----------------------------------------------------------------------------------
    def stop(self, step=None) -> None:
        """``{"type":"stop"}``; the program must exit 0 within ``STOP_S``."""
        try:
            self.send({"type": "stop"}, step)
            self.proc.stdin.close()
        except ProtocolViolation:
            pass  # it already exited: its status decides below
        try:
            code = self.proc.wait(STOP_S)
        except subprocess.TimeoutExpired:
            self.kill()
            raise ProtocolViolation(self.role, step, f"still running {STOP_S:g} s after "
                                                     "stop") from None
        if code != 0:
            raise ProtocolViolation(self.role, step, f"exited with {code} after stop")

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)

    def _exit_note(self) -> str:
        try:
            code = self.proc.wait(1.0)
        except subprocess.TimeoutExpired:
            return " (closed its output)"
        return f" (exit status {code})"


def _no_constant(name: str):
    raise ValueError(f"{name} is not a number of JSON")


def number(msg: dict, key: str, role: str, step) -> float:
    """A finite number field of a program's message."""
    v = msg.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ProtocolViolation(role, step, f"{key!r} must be a finite number, got {v!r}",
                                msg.get("_line"))
    return float(v)


def point(msg: dict, key: str, role: str, step) -> tuple[float, float]:
    """A ``[x, y]`` field of finite numbers."""
    v = msg.get(key)
    if not (isinstance(v, list) and len(v) == 2):
        raise ProtocolViolation(role, step, f"{key!r} must be [x, y], got {v!r}",
                                msg.get("_line"))
    return number({"x": v[0]}, "x", role, step), number({"y": v[1]}, "y", role, step)


def integer(msg: dict, key: str, role: str, step) -> int:
    v = msg.get(key)
    if isinstance(v, bool) or not isinstance(v, int):
        raise ProtocolViolation(role, step, f"{key!r} must be an integer, got {v!r}",
                                msg.get("_line"))
    return v
