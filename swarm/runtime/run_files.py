"""The files of one run in its output folder: claimed (a lock that goes with the process),
never overwritten without asking, released at the end.

``outputs`` is every file a run id writes; a run that failed to start (no recording) leaves
nothing that blocks its id, and no lock file outlives the run.
"""

from __future__ import annotations

import os
from pathlib import Path

from swarm.kernel.errors import UsageError


class RunFiles:
    """``<out>/<run-id>.mcap`` and its pieces, ``.toml`` (the scenario every child reads),
    ``.log``, the report files, and the lock ``.<run-id>.lock``."""

    def __init__(self, out: Path, run_id: str):
        self.out = Path(out)
        self.run_id = run_id
        self.mcap_path = self.out / f"{run_id}.mcap"
        self.scen_path = self.out / f"{run_id}.toml"
        self.log_path = self.out / f"{run_id}.log"
        self.lock = None

    def outputs(self) -> list[Path]:
        """Every file a run with this id writes into --out (what --overwrite replaces)."""
        r, out = self.run_id, self.out
        fixed = [out / f"{r}{suffix}" for suffix in (".mcap", ".toml", ".log", ".png",
                                                     "_timeline.png", "_summary.txt")]
        pieces = sorted(p for p in out.glob(f"{r}.*.mcap") if p.name[len(r) + 1:-5].isdigit())
        return [p for p in fixed if p.exists()] + pieces

    def claim(self, overwrite: bool) -> None:
        """Take the run id in --out for this process (a lock that goes with the process, so
        two runs at once cannot interleave one file) and refuse to overwrite an earlier run's
        files unless --overwrite. Writes nothing but the lock."""
        import fcntl

        self.out.mkdir(parents=True, exist_ok=True)
        self.lock = open(self.out / f".{self.run_id}.lock", "a+")
        os.set_inheritable(self.lock.fileno(), False)
        try:
            fcntl.flock(self.lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.lock.close()  # another run's lock: not ours to remove
            self.lock = None
            raise UsageError(f"run id {self.run_id!r} is in use by another swarm run writing "
                             f"to {self.out}") from None
        existing = self.outputs()
        recorded = [p for p in existing if p.suffix == ".mcap"]
        if recorded and not overwrite:
            self.release()
            raise UsageError(f"{recorded[0]} exists: run {self.run_id!r} was already recorded "
                             f"in {self.out} (another --run-id, or --overwrite to replace it)")
        for p in existing:  # without a recording: what a run that failed to start left
            p.unlink()

    def release(self) -> None:
        """The run id's lock file goes (unlinked while still held, so no other run of this
        id can have taken it meanwhile)."""
        if self.lock is not None:
            Path(self.lock.name).unlink(missing_ok=True)
            self.lock.close()
            self.lock = None
