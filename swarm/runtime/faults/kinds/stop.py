"""``stop``: SIGTERM, a clean goodbye; with a window, the process is back when it ends."""

import signal

from swarm.runtime.faults.kinds import register
from swarm.runtime.faults.kinds.process import SignalKind


@register
class Stop(SignalKind):
    name = "stop"
    rank = 2
    doc = "SIGTERM the targets (a clean exit); a window restarts them when it ends"
    sig = signal.SIGTERM
