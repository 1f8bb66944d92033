"""Every invariant of ``swarm check`` shown to pass and to fail on histories built in memory
(no run needed), and the verdict's composition: failed > unknown > ok, a check that raises
is unknown with its error named, and what the recording cannot see is never ok."""

import math

import msgspec
import pytest

import histories as H
from logs.checks import FAILED, OK, UNKNOWN, run_checks
from logs.checks import base as checks_base
from swarm.kernel.messages import FusedRef


@pytest.fixture(scope="module")
def clean():
    return H.mission()


def fresh():
    b = H.mission()
    return b


def result(b, name, **facts):
    return run_checks(b.view(**facts)).result(name)


def test_the_clean_history_passes_every_invariant(clean):
    v = run_checks(clean.view())
    assert v.status == OK, [(r.name, r.violations, r.unseen) for r in v.results]
    assert {r.name for r in v.results} >= {
        "recording", "complete", "waypoints_recorded", "schedule", "acknowledged_recorded",
        "fused_once", "members_only", "steps", "membership", "speed_turn", "distance",
        "refusion", "nees"}


def test_recording_damaged_or_missing_a_piece_fails_and_cut_is_unknown(clean):
    assert result(clean, "recording", damaged=["chunk at byte 9: CRC mismatch"]).status == FAILED
    assert result(clean, "recording", missing_pieces=[2]).status == FAILED
    cut = run_checks(clean.view(footer_seen=False, cut="cut inside a record"))
    assert cut.result("recording").status == UNKNOWN and cut.status == UNKNOWN


def test_a_mission_without_its_last_steps_is_not_complete():
    b = fresh()
    for k in (4, 5, 6):
        b.drop(H.is_estimate(k))
    res = result(b, "complete")
    assert res.status == FAILED and "ends at step 3 of 6" in res.violations[0].text


def test_every_waypoint_removed_fails_and_refusion_cannot_compare_them():
    b = fresh()
    assert b.drop(lambda topic, msg, t: topic.endswith("/waypoint")) == 15
    v = run_checks(b.view())
    assert v.result("waypoints_recorded").status == FAILED
    assert v.result("refusion").status == UNKNOWN  # nothing compared is never "bit for bit"
    assert v.status == FAILED


def test_schedule_never_injected_and_never_healed():
    b = fresh()
    entry = {"step": 2, "kind": "pause", "target": "uav/1", "until_step": 4}
    b.schedule = [entry]
    assert "never injected" in result(b, "schedule").violations[0].text
    H.event(b, "launcher", "fault", H.step_time(2) - 10, index=1, entry=entry,
            targets=["uav/1"], action="pause")
    assert "never healed" in result(b, "schedule").violations[0].text
    H.event(b, "launcher", "heal", H.step_time(4) - 10, index=1, entry=entry,
            targets=["uav/1"], action="pause")
    assert result(b, "schedule").status == OK


def test_an_acknowledged_sample_missing_fails_or_is_unknown_in_a_cut_file():
    b = fresh()
    assert b.drop(lambda topic, msg, t: topic.endswith("uav/2/rss") and msg.step == 3) == 1
    assert result(b, "acknowledged_recorded").status == FAILED
    assert result(b, "acknowledged_recorded", footer_seen=False).status == UNKNOWN


def test_a_sample_fused_twice_fails():
    b = fresh()
    est3 = b.find(H.is_estimate(3))[0][1]
    est2 = b.find(H.is_estimate(2))[0][1]
    old = [r for r in est2.fused if r.uav_id == 1][0]
    est3.fused = [FusedRef(1, old.seq) if r.uav_id == 1 else r for r in est3.fused]
    res = result(b, "fused_once")
    assert res.status == FAILED and "fused at step 2 and again at step 3" in \
        res.violations[0].text


def test_a_fused_uav_without_a_token_fails_members_only_and_membership():
    b = fresh()
    b.drop(lambda topic, msg, t: topic.endswith("alive/uav/2"))
    v = run_checks(b.view())
    assert v.result("members_only").status == FAILED
    assert v.result("membership").status == FAILED


def test_a_uav_holding_its_token_but_left_out_of_members_fails_membership():
    b = fresh()
    b.find(H.is_estimate(5))[0][1].members = [1, 2]
    res = result(b, "membership")
    assert res.status == FAILED and "uav 3 held its token" in res.violations[0].text


def test_a_gap_in_the_steps_fails():
    b = fresh()
    b.drop(H.is_estimate(3))
    res = result(b, "steps")
    assert res.status == FAILED and "no estimate of step 3" in res.violations[0].text


def test_a_jump_fails_speed_turn():
    b = fresh()
    s = b.find(lambda topic, msg, t: topic.endswith("uav/1/rss") and msg.step == 4)[0][1]
    s.position = (s.position[0] + 1000.0, s.position[1])
    assert result(b, "speed_turn").status == FAILED


def test_pairs_closer_than_r_min_fail_distance():
    b = fresh()
    tight = msgspec.structs.replace(b.scenario.uavs, r_min_m=50_000.0, r_max_m=60_000.0)
    b.scenario = msgspec.structs.replace(b.scenario, uavs=tight)
    res = result(b, "distance")
    assert res.status == FAILED and "apart at step" in res.violations[0].text


def test_a_false_loiter_claim_is_a_violation_not_an_exemption():
    b = fresh()
    H.event(b, "uav/2", "loiter", H.step_time(4) - 5, step=4, for_step=4)
    res = result(b, "distance")
    assert res.status == FAILED and "says it loitered at step 4" in res.violations[0].text


def test_a_false_infeasible_claim_is_a_violation():
    b = fresh()
    H.event(b, "fusion", "infeasible", H.step_time(3) + 10, step=3, for_step=4,
            pairs=[[1, 2, 5.0]])
    res = result(b, "distance")
    assert res.status == FAILED and "do not show the pairs" in res.violations[0].text


def test_a_loiter_claim_the_path_bears_out_exempts_the_uav():
    b = fresh()
    lim = b.scenario.uavs
    prev = b.find(lambda topic, msg, t: topic.endswith("uav/1/rss") and msg.step == 3)[0][1]
    mine = b.find(lambda topic, msg, t: topic.endswith("uav/1/rss") and msg.step == 4)[0][1]
    heading = prev.heading + math.radians(lim.max_turn_deg)
    mine.position = (prev.position[0] + lim.step_m * math.cos(heading),
                     prev.position[1] + lim.step_m * math.sin(heading))
    mine.heading = heading
    H.event(b, "uav/1", "loiter", H.step_time(4) - 5, step=4, for_step=4)
    tight = msgspec.structs.replace(b.scenario.uavs, r_min_m=0.5, r_max_m=1.0)  # all fail
    b.scenario = msgspec.structs.replace(b.scenario, uavs=tight)
    texts = [v.text for v in result(b, "distance").violations]
    assert texts and not any("uav 1 says" in t for t in texts)
    assert not any(t.startswith("uavs 1 and") and "step 4" in t for t in texts)


def test_an_estimate_off_by_1e_9_fails_refusion():
    b = fresh()
    e = b.find(H.is_estimate(4))[0][1]
    e.estimate = (e.estimate[0] + 1e-9, e.estimate[1])
    res = result(b, "refusion")
    assert res.status == FAILED and "step 4" in res.violations[0].text


def test_a_difference_fused_on_other_numerics_is_unknown_not_a_violation():
    b = fresh()
    e = b.find(H.is_estimate(4))[0][1]
    e.estimate = (e.estimate[0] + 1e-9, e.estimate[1])
    for numerics, words in ((("0123456789abcdef",), "0123456789abcdef"),
                            ((), "no numerics fingerprint")):
        res = result(b, "refusion", numerics=numerics)
        assert res.status == UNKNOWN and not res.violations, res.status
        assert "differs at step 4" in res.unseen[0] and words in res.unseen[0]
    clean = fresh()  # and with nothing different, other numerics are no reason for doubt
    assert result(clean, "refusion", numerics=()).status == OK


def test_a_recorder_fault_makes_token_checks_unknown_not_ok():
    b = fresh()
    entry = {"step": 2, "kind": "pause", "target": "recorder", "for_s": 1.0}
    b.schedule = [entry]
    for kind, t in (("fault", H.step_time(2) - 10), ("heal", H.step_time(3))):
        H.event(b, "launcher", kind, t, index=1, entry=entry, targets=["recorder"],
                action="pause")
    v = run_checks(b.view())
    assert v.result("membership").status == UNKNOWN
    assert v.status == UNKNOWN and v.as_dict()["unknown"]


def test_a_recorder_fault_leaves_unknown_only_the_steps_it_was_blind_for():
    """The window is the fault's own (fault to heal): steps well before and after it are
    checked, and a UAV that was left out of a member list far from it still fails."""
    b = fresh()
    entry = {"step": 3, "kind": "pause", "target": "recorder", "until_step": 4}
    b.schedule = [entry]
    for kind, t in (("fault", H.step_time(3) - 10), ("heal", H.step_time(4) + 1)):
        H.event(b, "launcher", kind, t, index=1, entry=entry, targets=["recorder"],
                action="pause")
    v = run_checks(b.view())
    assert v.result("membership").status == UNKNOWN
    assert v.result("membership").unseen == [
        "estimates of steps 3: the recording did not see the tokens then (a fault on the "
        "recorder or the router, or a gap between pieces)"]
    b.find(H.is_estimate(6))[0][1].members = [1, 2]  # far from the window: still a violation
    res = run_checks(b.view()).result("membership")
    assert res.status == FAILED and res.violations[0].step == 6


def test_a_gap_between_pieces_is_unknown_for_its_own_steps_only():
    """A piece cut at step 2 and the next one's tokens from step 4: steps 3 (in the gap)
    unknown; what looks wrong within the slack of it unknown too; the rest checked."""
    gap = (H.step_time(2) + 700_000_000, H.step_time(4) - 100_000_000)
    v = run_checks(fresh().view(gaps=[gap]))
    assert v.result("membership").status == UNKNOWN
    assert "estimates of steps 3:" in v.result("membership").unseen[0]
    assert v.result("members_only").status == UNKNOWN
    assert "steps 3:" in v.result("members_only").unseen[0]


def test_a_member_whose_every_sample_was_refused_fails_members_heard():
    """UAV 3 holds its token and is a member, but signs its samples "uav-3" (not its sender
    name, "uav/3"): every one is refused, none fused. Not OK."""
    b = fresh()
    for topic, msg, t in b.find(lambda topic, msg, t: topic.endswith("uav/3/rss")):
        msg.sender = "uav-3"
    for _, est, _ in b.find(H.is_estimate()):
        est.fused = [f for f in est.fused if f.uav_id != 3]
    v = run_checks(b.view())
    res = v.result("members_heard")
    assert res.status == FAILED and res.violations[0].key.endswith("/uav/3/rss")
    assert "none of its 6 samples was fused; 6 of them not valid on its key: sender " \
           "'uav-3'" in res.violations[0].text
    assert v.status == FAILED
    assert result(fresh(), "members_heard").status == OK


def test_a_check_that_raises_is_unknown_and_the_others_still_run(clean, monkeypatch):
    def broken(view, res):
        res.detail = "never seen"
        raise ZeroDivisionError("boom")

    monkeypatch.setitem(checks_base.INVARIANTS, "broken", (broken, False))
    v = run_checks(clean.view())
    r = v.result("broken")
    assert r.status == UNKNOWN and "ZeroDivisionError: boom" in r.unseen[0]
    assert v.status == UNKNOWN
    assert all(x.status == OK for x in v.results if x.name != "broken")


def test_the_nees_warning_never_fails_a_run(clean):
    b = fresh()
    for it in b.find(H.is_estimate()):
        it[1].P = ((1e-6, 0.0), (0.0, 1e-6))  # absurdly confident: NEES far out of band
    v = run_checks(b.view(), names={"nees", "complete"})
    assert v.result("nees").status == FAILED and v.status == OK and v.warnings


# -- fusion replicas: single_leader, failover, standby_state ---------------------------------
def with_terms(b, term_of_step):
    """Every sample and estimate of step k stamped with ``term_of_step(k, uav)``."""
    for it in b.items:
        topic, msg, _t = it
        if topic.endswith("/rss"):
            it[1] = msgspec.structs.replace(msg, term=term_of_step(msg.step, msg.uav_id))
        elif topic.endswith("/fusion/estimate"):
            it[1] = msgspec.structs.replace(msg, term=term_of_step(msg.step, 0))
    return b


def test_single_leader_passes_one_term_per_step_and_fails_two_or_a_step_back():
    ok = with_terms(fresh(), lambda k, j: 2 if k < 4 else 5)
    assert result(ok, "single_leader").status == OK
    two = with_terms(fresh(), lambda k, j: 2 if (k < 3 or (k == 3 and j == 1)) else 5)
    r = result(two, "single_leader")
    assert r.status == FAILED and "step 3: the UAVs flew waypoints of terms [2, 5]" in \
        r.violations[0].text
    back = with_terms(fresh(), lambda k, j: 5 if (k == 3 and j == 2) else 2)
    r = result(back, "single_leader")
    assert r.status == FAILED
    assert any("uav 2 flew a waypoint of term 2 at step 4 after one of term 5" in v.text
               for v in r.violations)
    assert result(fresh(), "single_leader").detail.startswith("a single fusion")


def test_failover_fails_without_a_new_terms_estimate_and_passes_with_one():
    b = with_terms(fresh(), lambda k, j: 2 if k < 4 else 5)
    H.event(b, "fusion", "leader", H.step_time(0) + 1, replica=1, term=2, ttl=2.0,
            deadline=10.0)
    H.event(b, "launcher", "fault", H.step_time(3) + 700_000_000, step=4,
            targets=["fusion/leader"])
    H.event(b, "fusion", "leader", H.step_time(4), replica=2, term=5, ttl=2.0, deadline=10.0)
    r = result(b, "failover")
    assert r.status == OK and r.detail.startswith("1 failover(s)")
    stuck = with_terms(fresh(), lambda k, j: 2)  # no estimate of a new term ever comes
    H.event(stuck, "fusion", "leader", H.step_time(0) + 1, replica=1, term=2, ttl=2.0,
            deadline=10.0)
    H.event(stuck, "launcher", "fault", H.step_time(3) + 700_000_000, step=4,
            targets=["fusion/leader"])
    r = result(stuck, "failover")
    assert r.status == FAILED and "no estimate of a new term" in r.violations[0].text


def test_failover_counts_a_short_pause_the_leader_led_through_and_times_a_kill():
    def leader_hit(action: str):
        b = with_terms(fresh(), lambda k, j: 2)  # one term throughout
        H.event(b, "fusion", "leader", H.step_time(0) + 1, replica=1, term=2, ttl=2.0,
                deadline=10.0)
        H.event(b, "launcher", "fault", H.step_time(3) + 700_000_000, step=4, index=1,
                action=action, targets=["fusion/leader"])
        H.event(b, "launcher", "heal", H.step_time(3) + 900_000_000, step=4, index=1,
                action=action, targets=["fusion/leader"])
        return result(b, "failover")

    r = leader_hit("pause")  # 0.2 s, lease 2 s: it kept leading, nothing failed over
    assert r.status == OK and "1 fault(s) on the leader it led through" in r.detail
    r = leader_hit("kill")  # a killed leader is lost: a new term must come
    assert r.status == FAILED and "no estimate of a new term" in r.violations[0].text


def test_standby_state_fails_on_a_standby_that_diverged():
    b = fresh()
    H.event(b, "standby/1", "standby", H.step_time(0) + 2)
    assert result(b, "standby_state").status == OK
    H.event(b, "standby/1", "standby-diverged", H.step_time(3) + 800_000_000, step=3,
            step_of=3)
    r = result(b, "standby_state")
    assert r.status == FAILED and r.violations[0].step == 3


def test_the_package_page_names_every_invariant():
    """The list in ``logs.checks``' docstring is the registry's (it drifted once)."""
    import logs.checks

    doc = logs.checks.__doc__
    assert [n for n in checks_base.INVARIANTS if f"``{n}``" not in doc] == []


def test_near_limits_finds_every_pair_a_brute_force_scan_finds_in_its_order():
    """The distance invariant's vectorised scan: the same pairs outside [lo, hi] as every
    pair one by one, in the same order, across blocks of rows and at the limits."""
    import math
    import random

    from logs.checks.motion import near_limits

    rng = random.Random(3)
    pts = [(rng.uniform(0, 300), rng.uniform(0, 300)) for _ in range(70)]
    pts += [(0.0, 0.0), (10.0, 0.0), (0.0, 250.0)]  # exactly at the limits
    lo, hi = 10.0, 250.0
    brute = [(a, b) for a in range(len(pts)) for b in range(a + 1, len(pts))
             if not lo - 1e-6 <= math.dist(pts[a], pts[b]) <= hi + 1e-6]
    found = [(a, b) for a, b in near_limits(pts, lo, hi, rows=16)
             if not lo - 1e-6 <= math.dist(pts[a], pts[b]) <= hi + 1e-6]
    assert found == brute and brute
    assert list(near_limits([(1.0, 2.0)], lo, hi)) == [] and list(near_limits([], lo, hi)) == []
