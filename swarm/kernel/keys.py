"""The bus contract's keys: every key expression of a run (``swarm/<run>/...``), in one
place; the reference's bus page is made from their docstrings."""

from __future__ import annotations


class Keys:
    """The bus contract for one run: every key of ``swarm/<run>/...``. Each key's docstring
    says who publishes it, to whom, and what (the reference's bus page is made from them).
    A UAV's key with ``"*"`` for its id is every UAV's; ``Keys("*")`` is every run's."""

    def __init__(self, run: str):
        self.run = run
        self.prefix = f"swarm/{run}"

    @classmethod
    def of_runs(cls, run: str | None) -> "Keys":
        """Run ``run``'s keys, or every run's (None: a recorder or viewer of the whole bus)."""
        return cls(run or "*")

    @classmethod
    def whole_bus(cls) -> "Keys":
        """The own keys of a recorder of every run (``swarm record`` without a run id): its
        token and queryables under ``swarm/`` itself, in no run."""
        keys = cls("*")
        keys.run, keys.prefix = None, "swarm"
        return keys

    @staticmethod
    def every_recorder_flush() -> str:
        """every recorder's ``recorder/flush``, of any run or of the whole bus (a replay's
        last word)."""
        return "swarm/**/recorder/flush"

    def rss(self, uav_id) -> str:
        """UAV -> all: one RSS sample per step, with the UAV's pose (``RssSample``)."""
        return f"{self.prefix}/uav/{uav_id}/rss"

    def history(self, uav_id) -> str:
        """UAV, queryable: the samples and events it published, and which step fused each
        (a resuming fusion's and a backfilling recorder's source)."""
        return f"{self.prefix}/uav/{uav_id}/history"

    def waypoint(self, uav_id) -> str:
        """fusion -> UAV: its next waypoint and heading (``Waypoint``); to a UAV whose
        sample was fused, also its tick and the acknowledgement of that sample."""
        return f"{self.prefix}/uav/{uav_id}/waypoint"

    def tick(self, uav_id) -> str:
        """fusion -> UAV: step k is closed, when no waypoint says so (``Tick``): a new
        member, a UAV not fused at k, the mission's end."""
        return f"{self.prefix}/uav/{uav_id}/tick"

    @property
    def estimate(self) -> str:
        """fusion -> all: estimate, P, information, members, fused samples (``Estimate``):
        the recorder's, a viewer's, a standby's. Built-in UAVs tick on their own waypoint or
        tick, not on it (a UAV of protocol v1 still may). Also a queryable: the latest one."""
        return f"{self.prefix}/fusion/estimate"

    @property
    def poses(self) -> str:
        """fusion, queryable: every UAV's last pose and sequence (a restarted UAV rejoins
        there)."""
        return f"{self.prefix}/fusion/poses"

    @property
    def fusion_history(self) -> str:
        """fusion, queryable: every message it published (a backfilling recorder's source)."""
        return f"{self.prefix}/fusion/history"

    @property
    def launcher_history(self) -> str:
        """launcher, queryable: every event and control it published."""
        return f"{self.prefix}/launcher/history"

    @property
    def recorder_status(self) -> str:
        """recorder, queryable: what it has recorded so far (counts, goodbyes, backfills)."""
        return f"{self.prefix}/recorder/status"

    @property
    def recorder_flush(self) -> str:
        """recorder, queryable: an empty answer, given once everything the asking session
        put before its query has reached the recorder (a service's last word, before it
        closes its session: ``swarm.kernel.bus.flush``)."""
        return f"{self.prefix}/recorder/flush"

    @property
    def recorder_sync(self) -> str:
        """recorder, queryable: answered once everything that reached the recorder before the
        query is written and on disk (a scheduled fault on the recorder asks first, so that
        what the recording saw before it is kept, the same every time)."""
        return f"{self.prefix}/recorder/sync"

    @property
    def recorder_history(self) -> str:
        """recorder, queryable: every sample and each step's fused list (for a fusion that
        resumes after a crash that took the UAVs' histories with it)."""
        return f"{self.prefix}/recorder/history"

    @property
    def truth(self) -> str:
        """launcher (or a recorder with --publish-truth) -> recorder: the ground truth
        (``Truth``), never read by the fusion."""
        return f"{self.prefix}/truth"

    @property
    def event(self) -> str:
        """any -> all: joins, leaves, rejections, clips, faults, goodbyes (``Event``)."""
        return f"{self.prefix}/event"

    @property
    def control(self) -> str:
        """launcher <-> fusion: the fault scheduler's barriers, resumes and backfill requests
        (``Control``)."""
        return f"{self.prefix}/control"

    def alive(self, role: str, ident) -> str:
        """liveliness token of every process (role uav, fusion, standby, recorder, ...)."""
        return f"{self.prefix}/alive/{role}/{ident}"

    @property
    def tokens(self) -> str:
        """every liveliness token of the run (what the recorder and the launcher watch)."""
        return f"{self.prefix}/alive/**"

    @property
    def all(self) -> str:
        """every key of the run (what the recorder subscribes to)."""
        return f"{self.prefix}/**"
