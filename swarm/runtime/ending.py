"""A mission's end (a ``Mission`` component): open fault windows closed, the children
finishing by themselves, the recorder's last backfill, and every sender's goodbye recorded
before the summary; and the backfill request the nemesis makes after a heal.
"""

from __future__ import annotations

import time

EXIT_QUIET_S = 15.0  # children finishing are waited for until none exited for this long
BYE_QUIET_S = 10.0  # the recorder's goodbyes are waited for until none came for this long


def wait_while_coming(missing, quiet_s: float, pause_s: float) -> None:
    """Until ``missing()`` (what is still awaited: children alive, goodbyes not recorded) is
    0, or it has not gone down for ``quiet_s``: a wait on progress, not a fixed time."""
    end, left = time.monotonic() + quiet_s, None
    while time.monotonic() < end:
        now = missing()
        if not now:
            return
        if left is not None and now < left:  # still coming in, one after the other
            end = time.monotonic() + quiet_s
        left = now
        time.sleep(pause_s)


class Ending:
    """A mission's end, over its ``launcher``, ``supervisor``, ``voice`` (the launcher's
    word on the bus), bus ``watch``, ``session`` and ``keys``."""

    def __init__(self, *, launcher, supervisor, voice, watch, session, keys, run_id: str):
        self.launcher, self.supervisor, self.voice = launcher, supervisor, voice
        self.watch, self.session, self.keys, self.run_id = watch, session, keys, run_id

    def wind_down(self, nemesis) -> set[str]:
        """Mission over: the UAVs and the fusion finish by themselves; then wait until the
        recorder has every sender's goodbye (nothing still in flight). Returns the UAVs
        whose goodbye is due (they exited cleanly)."""
        from swarm.runtime.watch import recorder_status

        if nemesis is not None:
            from swarm.runtime.fault_setup import check_schedule_done

            nemesis.heal_all(mission_over=True)  # windows open at the end: said so
            check_schedule_done(nemesis)
        from swarm.runtime.launcher import serves_to_the_end

        # (etcd members counted once among these: every run with standbys waited 15 s here)
        wait_while_coming(lambda: sum(c.alive for c in self.launcher.children
                                      if not serves_to_the_end(c.name)), EXIT_QUIET_S, 0.05)
        self.supervisor.check_protocol()  # (a program that broke it on its way out too)
        self.final_backfill(nemesis)
        self.voice.event("bye", f"launcher done: {self.run_id}", sent=self.voice.me.seq + 1)
        # a UAV that exited 0 published its goodbye as its last word: one not recorded is
        # a message lost (the summary counts it), not a sender with nothing to declare
        due = {f"uav/{c.name[4:]}" for c in self.launcher.children
               if c.name.startswith("uav-") and c.proc.poll() == 0}
        expected = {"launcher", "fusion"} | due
        status_key = self.keys.recorder_status

        def goodbyes_missing() -> int:
            st = recorder_status(self.session, status_key)
            return len(expected - set(st.get("byes", []) if st is not None else ()))

        # (a thousand goodbyes take longer than ten seconds)
        wait_while_coming(goodbyes_missing, BYE_QUIET_S, 0.1)
        return due

    def final_backfill(self, nemesis, timeout: float = 15.0) -> None:
        """After a run with faults: the recorder records what anyone kept and it missed (a
        message lost live while it was cut off)."""
        if nemesis is not None:
            self.request_backfill(timeout)

    def request_backfill(self, timeout: float = 15.0) -> bool:
        """Ask the recorder to record what anyone kept and it missed, and wait until it has
        done this very request (its number is the request's sequence number). A request
        sent the moment a cut-off recorder is back can miss it (its subscriber not yet
        declared again at the router), so one the idle recorder has not seen is sent again:
        otherwise what only the fusion kept would be lost with the fusion's exit."""
        from swarm.runtime.watch import recorder_status

        key = self.keys.recorder_status
        end = time.monotonic() + timeout
        ticket, sent = 0, 0.0
        while time.monotonic() < end:
            st = recorder_status(self.session, key)  # None: busy (a backfill) or not there
            if st is not None and ticket and st.get("answered", 0) >= ticket \
                    and not st.get("queued"):
                return True
            if st is not None and not st.get("queued") and time.monotonic() - sent > 1.0:
                ticket = self.voice.me.seq + 1
                self.voice.control("backfill", ticket)
                sent = time.monotonic()
            self.watch.pump(0.1)  # answers the recorder's query for our own journal
        return False  # no recorder answers: the loss count will say what is missing
