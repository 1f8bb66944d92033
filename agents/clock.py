"""A UAV's wall clock: the system's, plus an offset that a ``clock`` fault sets.

The fault scheduler writes the offset in seconds to the file named by $SWARM_CLOCK_FILE (a
missing file means 0); the clock re-reads it when the file changes, so a skew starts and
ends while the UAV runs. Only real-time runs read a clock: in lockstep the fusion's estimate
is every UAV's tick.
"""

from __future__ import annotations

import os
import time

CLOCK_FILE_ENV = "SWARM_CLOCK_FILE"


class Clock:
    def __init__(self, path: str | None = None):
        self.path = path if path is not None else os.environ.get(CLOCK_FILE_ENV)
        self.offset = 0.0
        self._stamp = None

    def now(self) -> float:
        if self.path:
            try:
                st = os.stat(self.path)
                stamp = (st.st_mtime_ns, st.st_size)
            except OSError:
                stamp = None
            if stamp != self._stamp:
                self._stamp = stamp
                try:
                    self.offset = float(open(self.path).read().strip() or 0.0)
                except (OSError, ValueError):
                    self.offset = 0.0
        return time.time() + self.offset
