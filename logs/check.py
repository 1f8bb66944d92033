"""``swarm check``: a checker that knows only the recording.

Like a Jepsen checker it reads the recorded history and never the system's own counters or
verdicts (an estimate's ``rejected`` counts, a ``bye``'s claims, the launcher's "lost 0"), so
it can disagree with the system. Each invariant is one function over the run's ``History``;
a violation names the check, the step, the key and the sequence number it is about.

Invariants:
- ``schedule``: every fault of the recorded schedule was injected, every windowed one healed
  (after it was injected), and no injection reported a failure;
- ``acknowledged_recorded``: every sample an estimate lists as fused is in the recording
  (the set checker's lost = {});
- ``fused_once``: no sample fused at two steps, no UAV fused twice in one step;
- ``members_only``: every fused UAV is a member of that estimate;
- ``membership``: members follow the recorded liveliness (a member holds a token; a UAV that
  held one for ``SLACK_S`` before an estimate is a member), except while the recorder or the
  router was under a fault (the recording cannot say);
- ``steps``: the fusion's steps advance by one, without gaps; a step published again (for a
  joiner, or by a resumed fusion) is the same estimate;
- ``speed_turn``: between consecutive samples of a UAV, the distance and the turn stay within
  the speed and turn limits;
- ``distance``: every pair of UAVs keeps r_min and r_max at every step, unless the fusion
  recorded that no heading set could (``infeasible``) or a UAV was not flying a plan
  (loitering, clipped, just (re)joined);
- ``refusion``: every estimate and waypoint is what an offline re-fusion of the recorded
  samples gives, bit for bit;
- ``nees`` (a warning, not a failure): the run's mean NEES within the chi-square band of a
  consistent filter.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field

from logs.history import History
from swarm.kernel.errors import RecordingError

SLACK_S = 2.0  # how long a token change may take to reach the fusion's member list
SPEED_TOLERANCE = 1.01  # as the fusion's gate: a UAV may not move faster than v T (+1 %)
FAULTED_TARGETS = ("recorder", "router")  # faults that leave the recording blind for a while


@dataclass
class Violation:
    check: str
    step: int | None
    key: str
    seq: int | None
    text: str

    def as_dict(self) -> dict:
        return {"check": self.check, "step": self.step, "key": self.key, "seq": self.seq,
                "text": self.text}


@dataclass
class Verdict:
    checks: list[dict] = field(default_factory=list)
    violations: list[Violation] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.violations

    def as_dict(self) -> dict:
        return {"ok": self.ok, "checks": self.checks,
                "violations": [v.as_dict() for v in self.violations],
                "warnings": self.warnings}


class Checker:
    def __init__(self, rec):
        self.rec = rec
        self.h = History.of(rec)
        self.sc = self.h.scenario(rec)
        self.verdict = Verdict()
        self.run = self.h.run_id
        self.ests = self.h.last_estimate_per_step()

    def key(self, tail: str) -> str:
        return f"swarm/{self.run}/{tail}"

    def fail(self, check: str, step, key: str, seq, text: str) -> None:
        self.verdict.violations.append(Violation(check, step, key, seq, text))

    def run_all(self) -> Verdict:
        if self.run is None or not self.h.estimates():
            raise RecordingError(f"{self.rec.path}: not a swarm recording (no fusion estimates"
                                 " of any run)")
        if self.sc is None:
            raise RecordingError(f"{self.rec.path}: no scenario recorded: the limits cannot be "
                                 "checked")
        checks = [("recording", self.check_recording), ("schedule", self.check_schedule),
                  ("acknowledged_recorded", self.check_acknowledged),
                  ("fused_once", self.check_fused_once), ("members_only", self.check_members),
                  ("membership", self.check_membership), ("steps", self.check_steps),
                  ("speed_turn", self.check_speed_turn), ("distance", self.check_distance),
                  ("refusion", self.check_refusion)]
        for name, fn in checks:
            before = len(self.verdict.violations)
            detail = fn() or ""
            found = len(self.verdict.violations) - before
            self.verdict.checks.append({"name": name, "ok": found == 0,
                                        "detail": detail if found == 0 else
                                        f"{found} violation(s)"})
        self.check_nees()
        return self.verdict

    # -- the invariants ---------------------------------------------------------------------
    def check_recording(self) -> str:
        for d in self.rec.damaged:
            self.fail("recording", None, str(self.rec.path), None,
                      f"damaged: {d} (the checks below saw only the rest)")
        return "every chunk read" if self.rec.footer_seen else \
            "cut off before its footer (checked up to the cut)"

    def fault_events(self):
        by_index = defaultdict(lambda: {"fault": None, "heal": None, "failed": []})
        for e in self.h.of_kind("event"):
            ev = e.msg
            if ev.sender != "launcher" or not isinstance(ev.detail.get("index"), int):
                continue
            slot = by_index[ev.detail["index"]]
            if ev.kind in ("fault", "heal") and slot[ev.kind] is None:
                slot[ev.kind] = e
            elif ev.kind == "fault-failed":
                slot["failed"].append(e)
        return by_index

    def schedule_entries(self) -> list[dict]:
        from swarm.kernel import toml_files

        text = self.rec.metadata.get("swarm.faults", {}).get("toml")
        if not text:
            return []
        try:
            return list(toml_files.parse(text, "metadata", ValueError).get("fault", []))
        except (ValueError, AttributeError):
            self.fail("schedule", None, "metadata swarm.faults", None, "not a valid schedule")
            return []

    def check_schedule(self) -> str:
        entries = self.schedule_entries()
        if not entries:
            return "no fault schedule recorded"
        events = self.fault_events()
        key = self.key("event")
        for i, entry in enumerate(entries, 1):
            slot = events.get(i)
            step = entry.get("step")
            what = f"fault {i} ({entry.get('kind')} {entry.get('target')})"
            if slot is None or slot["fault"] is None:
                self.fail("schedule", step, key, None, f"{what} was never injected")
                continue
            if slot["fault"].msg.detail.get("entry") != entry:
                self.fail("schedule", step, key, slot["fault"].msg.seq,
                          f"{what}: the injected entry is not the scheduled one")
            windowed = "until_step" in entry or "for_s" in entry
            heal = slot["heal"]
            if windowed and heal is None:
                self.fail("schedule", entry.get("until_step", step), key, None,
                          f"{what} was never healed")
            elif heal is not None and heal.log_time < slot["fault"].log_time:
                self.fail("schedule", step, key, heal.msg.seq, f"{what} healed before injected")
            for failed in slot["failed"]:
                self.fail("schedule", step, key, failed.msg.seq,
                          f"{what}: {failed.msg.text}")
        return f"{len(entries)} faults injected" + (
            f", {sum(1 for e in entries if 'until_step' in e or 'for_s' in e)} windows healed")

    def check_acknowledged(self) -> str:
        samples = self.h.samples()
        acked = 0
        for k, e in self.ests.items():
            for ref in e.fused:
                acked += 1
                if (ref.uav_id, ref.seq) not in samples:
                    self.fail("acknowledged_recorded", k, self.key(f"uav/{ref.uav_id}/rss"),
                              ref.seq, f"step {k} fused uav {ref.uav_id}'s sample {ref.seq}, "
                                       "which is not in the recording")
        return f"{acked} acknowledged samples, all recorded"

    def check_fused_once(self) -> str:
        first_step = {}
        for k, e in self.ests.items():
            seen = set()
            for ref in e.fused:
                if ref.uav_id in seen:
                    self.fail("fused_once", k, self.key(f"uav/{ref.uav_id}/rss"), ref.seq,
                              f"step {k} fused two samples of uav {ref.uav_id}")
                seen.add(ref.uav_id)
                where = first_step.setdefault((ref.uav_id, ref.seq), k)
                if where != k:
                    self.fail("fused_once", k, self.key(f"uav/{ref.uav_id}/rss"), ref.seq,
                              f"uav {ref.uav_id}'s sample {ref.seq} fused at step {where} "
                              f"and again at step {k}")
        return f"{len(first_step)} samples, each fused once"

    def check_members(self) -> str:
        """A fused UAV held its liveliness token while its step was gathered (the recorded
        tokens say so, not the estimate's own member list, which is who is in *now*)."""
        tokens = self.token_intervals()
        blind = self.blind_windows()
        slack = int(SLACK_S * 1e9)
        first_time = {}
        for e in self.h.estimates():
            first_time.setdefault(e.msg.step, e.log_time)
        prev = None
        checked = 0
        for k in sorted(first_time):
            t = first_time[k]
            start = (prev if prev is not None else t) - slack
            prev = t
            if k not in self.ests or any(a <= t <= b for a, b in blind):
                continue
            for ref in self.ests[k].fused:
                checked += 1
                if not any(up <= t + slack and down >= start
                           for up, down in tokens.get(ref.uav_id, [])):
                    self.fail("members_only", k, self.key(f"uav/{ref.uav_id}/rss"), ref.seq,
                              f"step {k} fused uav {ref.uav_id}, which held no liveliness "
                              "token while the step was gathered")
        return f"{checked} fused samples, each from a UAV holding its token"

    def blind_windows(self) -> list[tuple[int, int]]:
        """Log-time windows in which a fault on the recorder or the router kept the
        recording from seeing liveliness changes."""
        out = []
        events = self.fault_events()
        for slot in events.values():
            f = slot["fault"]
            if f is None or not set(f.msg.detail.get("targets", [])) & set(FAULTED_TARGETS):
                continue
            end = slot["heal"].log_time if slot["heal"] is not None else math.inf
            out.append((f.log_time, end + int(3 * SLACK_S * 1e9)))
        return out

    def token_intervals(self) -> dict[int, list[list[float]]]:
        """uav id -> [[up, down], ...] in log time (down = inf while it holds the token)."""
        out: dict[int, list[list[float]]] = defaultdict(list)
        for e in self.h.of_kind("alive"):
            role = e.topic.split("/alive/", 1)[1]
            if not role.startswith("uav/") or not role[4:].isdigit():
                continue
            j = int(role[4:])
            spans = out[j]
            if e.msg.alive:
                if not spans or spans[-1][1] != math.inf:
                    spans.append([e.log_time, math.inf])
            elif spans and spans[-1][1] == math.inf:
                spans[-1][1] = e.log_time
        return out

    def check_membership(self) -> str:
        tokens = self.token_intervals()
        blind = self.blind_windows()
        slack = int(SLACK_S * 1e9)
        checked = 0
        for e in self.h.estimates():
            t = e.log_time
            if any(a <= t <= b for a, b in blind):
                continue
            checked += 1
            est = e.msg
            for j in est.members:
                if not any(up - slack <= t and down >= t - slack for up, down in tokens.get(j, [])):
                    self.fail("membership", est.step, e.topic, est.seq,
                              f"uav {j} is a member of step {est.step}'s estimate without a "
                              "liveliness token")
            for j, spans in tokens.items():
                held = any(up <= t - slack and down >= t for up, down in spans)
                if held and j not in est.members:
                    self.fail("membership", est.step, e.topic, est.seq,
                              f"uav {j} held its token for {SLACK_S:g} s before step "
                              f"{est.step}'s estimate but is not a member")
        return f"{checked} estimates against the recorded tokens" + (
            f" ({len(blind)} windows the recording could not see skipped)" if blind else "")

    def check_steps(self) -> str:
        latest = {}
        top = 0
        for e in self.h.estimates():
            est = e.msg
            if est.step > top + 1:
                for missing in range(top + 1, est.step):
                    self.fail("steps", missing, e.topic, est.seq,
                              f"no estimate of step {missing} (from step {top} to {est.step})")
            if est.step in latest:
                a = latest[est.step]
                if (a.estimate, a.P, [(f.uav_id, f.seq) for f in a.fused]) != \
                        (est.estimate, est.P, [(f.uav_id, f.seq) for f in est.fused]):
                    self.fail("steps", est.step, e.topic, est.seq,
                              f"step {est.step} published again with a different estimate "
                              f"(seq {a.seq} then {est.seq})")
            elif est.step < top:
                self.fail("steps", est.step, e.topic, est.seq,
                          f"step {est.step} published after step {top}")
            latest.setdefault(est.step, est)
            top = max(top, est.step)
        return f"steps 0..{top}, each once"

    def injected_uavs(self) -> set[int]:
        """UAVs whose keys an ``inject`` fault forged samples on."""
        out = set()
        for entry in self.schedule_entries():
            if entry.get("kind") != "inject":
                continue
            targets = entry.get("target")
            for t in targets if isinstance(targets, list) else [targets]:
                if t == "uav/*":
                    out |= {s.uav_id for s in self.h.samples().values()}
                elif isinstance(t, str) and t.startswith("uav/") and t[4:].isdigit():
                    out.add(int(t[4:]))
        return out

    def check_speed_turn(self) -> str:
        """Between consecutive samples of each UAV. On a key that the schedule forged samples
        on, a sample no estimate fused is taken for a forgery (by content it cannot be told
        apart: that is what --secure is for) and left out; anywhere else it counts."""
        u = self.sc.uavs
        step_m, max_turn = u.step_m, math.radians(u.max_turn_deg)
        fused = {(r.uav_id, r.seq) for e in self.ests.values() for r in e.fused}
        forged_keys = self.injected_uavs()
        by_uav: dict[int, dict[int, object]] = defaultdict(dict)
        left_out = 0
        for s in self.h.samples().values():
            if s.uav_id in forged_keys and (s.uav_id, s.seq) not in fused:
                left_out += 1
                continue
            by_uav[s.uav_id].setdefault(s.step, s)
        pairs = 0
        for j, per_step in by_uav.items():
            steps = sorted(per_step)
            for a, b in zip(steps, steps[1:]):
                s0, s1 = per_step[a], per_step[b]
                n = b - a
                pairs += 1
                d = math.dist(s0.position, s1.position)
                if d > SPEED_TOLERANCE * step_m * n + 1.0:
                    self.fail("speed_turn", b, self.key(f"uav/{j}/rss"), s1.seq,
                              f"uav {j} moved {d:.1f} m from step {a} to {b}, more than "
                              f"{step_m * n:.1f} m")
                turn = abs((s1.heading - s0.heading + math.pi) % (2 * math.pi) - math.pi)
                if turn > min(max_turn * n, math.pi) + 1e-6:
                    self.fail("speed_turn", b, self.key(f"uav/{j}/rss"), s1.seq,
                              f"uav {j} turned {math.degrees(turn):.2f} deg from step {a} to "
                              f"{b}, more than {math.degrees(max_turn) * n:.1f}")
        return f"{pairs} consecutive sample pairs" + (
            f" ({left_out} unfused samples on forged keys left out)" if left_out else "")

    def unplanned(self) -> set[tuple[int, int]]:
        """(uav, step) where a UAV was not where a plan put it: it loitered, was clipped, or
        it is its first sample (a start, a restart, a rejoin after a gap)."""
        out = set()
        for ev in self.h.events():
            if ev.kind in ("loiter", "clip") and ev.sender.startswith("uav/") and \
                    isinstance(ev.detail.get("for_step"), int):
                out.add((int(ev.sender[4:]), ev.detail["for_step"]))
        steps_of = defaultdict(set)
        for s in self.h.samples().values():
            steps_of[s.uav_id].add(s.step)
        for j, steps in steps_of.items():
            out |= {(j, k) for k in steps if k - 1 not in steps}
        return out

    def check_distance(self) -> str:
        u = self.sc.uavs
        infeasible = {ev.detail.get("for_step") for ev in self.h.events()
                      if ev.kind == "infeasible" and ev.sender == "fusion"}
        unplanned = self.unplanned()
        samples = self.h.samples()
        checked = 0
        for k, e in self.ests.items():
            if k in infeasible:
                continue
            pos = {}
            for ref in e.fused:
                s = samples.get((ref.uav_id, ref.seq))
                if s is not None:
                    pos[ref.uav_id] = s
            ids = sorted(pos)
            for a in range(len(ids)):
                for b in range(a + 1, len(ids)):
                    i, j = ids[a], ids[b]
                    if (i, k) in unplanned or (j, k) in unplanned:
                        continue
                    checked += 1
                    d = math.dist(pos[i].position, pos[j].position)
                    if d < u.r_min_m - 1e-6 or d > u.r_max_m + 1e-6:
                        self.fail("distance", k, self.key(f"uav/{j}/rss"), pos[j].seq,
                                  f"uavs {i} and {j} are {d:.1f} m apart at step {k}, outside "
                                  f"[{u.r_min_m:g}, {u.r_max_m:g}] m")
        return f"{checked} pairs of planned positions"

    def check_refusion(self) -> str:
        from logs.rerun import rerun

        try:
            res = rerun(self.rec)
        except RecordingError as exc:
            self.fail("refusion", None, self.key("fusion/estimate"), None,
                      f"cannot re-fuse the recording: {exc}")
            return ""
        d = res["first_difference"]
        if d is not None:
            est = self.ests.get(d["step"])
            self.fail("refusion", d["step"], self.key("fusion/estimate"),
                      est.seq if est is not None else None,
                      f"step {d['step']}: the recorded {d['what']} {d['recorded']} is not "
                      f"what re-fusing the recorded samples gives {d['rerun']}")
            return ""
        c = res["compared"]
        return f"{c['estimates']} estimates and {c['waypoints']} waypoints, bit for bit"

    def check_nees(self) -> None:
        from fusion.metrics import nees

        truth = self.h.truth()
        if truth is None or not self.ests:
            self.verdict.warnings.append("nees: no truth recorded")
            return
        values = [float(nees(e.estimate, e.P, truth.source)) for e in self.ests.values()]
        values = [v for v in values if math.isfinite(v)]
        if not values:
            return
        k = len(values)
        mean = sum(values) / k
        lo, hi = chi2_band(2 * k) if k else (0, math.inf)
        entry = {"name": "nees", "ok": lo / k <= mean <= hi / k,
                 "detail": f"mean NEES {mean:.2f} over {k} steps; 95 % band of a consistent "
                           f"filter [{lo / k:.2f}, {hi / k:.2f}] (steps are correlated: "
                           "indicative)", "warning": True}
        self.verdict.checks.append(entry)
        if not entry["ok"]:
            self.verdict.warnings.append(entry["detail"])


def chi2_band(dof: int, z: float = 1.959964) -> tuple[float, float]:
    """2.5 % and 97.5 % points of chi-square with ``dof`` degrees of freedom
    (Wilson-Hilferty: within a percent for dof >= 10)."""
    def point(sign):
        c = 2.0 / (9.0 * dof)
        return dof * max(1.0 - c + sign * z * math.sqrt(c), 0.0) ** 3

    return point(-1), point(+1)


def check(rec) -> Verdict:
    return Checker(rec).run_all()
