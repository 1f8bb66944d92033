"""Fusion replicas elected and fenced through a real etcd (``--fusion-replicas``): a leader
SIGKILLed, a leader paused past its lease (the fencing case: it comes back, finds its lease
gone and stops), a standby killed. After each the estimates equal ``swarm sim`` bit for bit,
nothing is lost and ``swarm check`` (single_leader, failover, standby_state) exits 0."""

import json
import os
import subprocess
import uuid

import pytest

from helpers import SWARM, swarm_json, wait_gone


@pytest.fixture(scope="module")
def sim():
    return swarm_json("sim", "--uavs", "3", "--steps", "10", "--seed", "7", "--trace",
                      "--quiet")


def replicated(tmp_path, faults: str | None, *extra, env=None, steps: int = 10):
    run_id = f"t-rep-{uuid.uuid4().hex[:6]}"
    args = [*SWARM, "run", "--fusion-replicas", "2", "--steps", str(steps), "--seed", "7",
            "--out",
            str(tmp_path), "--run-id", run_id, "--quiet", "--no-report", "--json", "--trace",
            *extra]
    if faults:
        (tmp_path / "faults.toml").write_text(faults)
        args += ["--faults", str(tmp_path / "faults.toml")]
    try:
        p = subprocess.run(args, capture_output=True, text=True, timeout=300, env=env)
    finally:
        assert wait_gone(run_id) == []
    assert not list(tmp_path.glob(f".{run_id}.etcd"))  # the etcd member's data removed
    return p, (json.loads(p.stdout) if p.stdout.strip() else None)


def verdict(path) -> dict:
    p = subprocess.run([*SWARM, "check", path, "--json"], capture_output=True, text=True,
                       timeout=120)
    v = json.loads(p.stdout)
    assert p.returncode == 0, [r for r in v["checks"] if r["status"] != "ok"]
    return {r["name"]: r for r in v["checks"]}


def leaders(s) -> list[dict]:
    return [e for e in s["events"] if e["kind"] == "leader"]


def recorded_events(s) -> list[dict]:
    """The run's events as recorded, whole (their details and wall times)."""
    from logs.reader import read_recording

    return [json.loads(m.data) for m in read_recording(s["mcap"]).by_topic("/event")]


def test_two_replicas_without_faults_equal_sim(tmp_path, sim):
    p, s = replicated(tmp_path, None)
    assert p.returncode == 0, p.stderr[-2000:]
    assert s["trace"] == sim["trace"] and s["lost"] == 0
    assert len(leaders(s)) == 1
    assert {e["sender"] for e in s["events"] if e["kind"] == "standby"} == {"standby/1",
                                                                            "standby/2"}
    v = verdict(s["mcap"])
    assert "no standby" not in v["standby_state"]["detail"]


def test_standbys_follow_a_long_run_without_catching_up_and_the_run_ends_with_it(tmp_path):
    """400 undisturbed steps: an estimate heard before a sample it lists (Zenoh orders per
    key, not across keys) waits for it, not a catch-up from the UAVs' histories (each one
    re-fused the whole run: ~8 in 1000 steps here); and the launcher waits for the children
    that finish, not for the etcd member (it waited out the 15 s quiet period every time)."""
    from swarm.runtime.ending import EXIT_QUIET_S

    p, s = replicated(tmp_path, None, steps=400)
    assert p.returncode == 0, p.stderr[-2000:]
    assert s["lost"] == 0 and s["complete"]
    events = recorded_events(s)
    assert [e["text"] for e in events if e["kind"] == "standby-gap"] == []
    assert verdict(s["mcap"])["standby_state"]["status"] == "ok"
    bye = {e["sender"]: e["t_wall"] for e in events if e["kind"] == "bye"}
    assert bye["launcher"] - bye["fusion"] < EXIT_QUIET_S, bye


def test_the_leader_killed_a_standby_takes_over_from_its_shadow(tmp_path, sim):
    p, s = replicated(tmp_path, '[[fault]]\nstep = 5\nkind = "kill"\n'
                                'target = "fusion/leader"\n', "--lease-ttl", "2")
    assert p.returncode == 0, p.stderr[-2000:]
    assert s["trace"] == sim["trace"] and s["lost"] == 0  # as if nothing had happened
    terms = [e["text"].rsplit(" ", 1)[1] for e in leaders(s)]
    assert len(terms) == 2 and terms[0] != terms[1]
    v = verdict(s["mcap"])
    assert v["failover"]["detail"].startswith("1 failover(s)")


def test_a_leader_gone_from_the_bus_is_deposed_not_waited_out(tmp_path, sim):
    """SIGKILLed under a 30 s lease: a standby sees its liveliness token go, ends that
    term's lease in etcd and leads at once (its leader event names the term it deposed),
    long before the lease would have run out; the estimates are still sim's."""
    p, s = replicated(tmp_path, '[[fault]]\nstep = 5\nkind = "kill"\n'
                                'target = "fusion/leader"\n', "--lease-ttl", "30")
    assert p.returncode == 0, p.stderr[-2000:]
    assert s["trace"] == sim["trace"] and s["lost"] == 0
    events = recorded_events(s)
    first, second = [e for e in events if e["kind"] == "leader"]
    assert second["detail"]["deposed"] == first["detail"]["term"] < second["detail"]["term"]
    fault = next(e for e in events if e["kind"] == "fault")
    assert second["t_wall"] - fault["t_wall"] < 15.0  # (the lease alone: 30 s or more)
    verdict(s["mcap"])


@pytest.mark.root
def test_a_leader_cut_off_from_the_bus_is_deposed_and_publishes_nothing_beside(tmp_path):
    """Its link silently cut for 12 s (the process alive, a 30 s lease): once Zenoh's own
    lease (10 s) ends its token, a standby that still hears the UAVs deposes it and leads;
    the old leader, its members silent past the deadline, asks etcd before it publishes
    anything more and stops (fenced). One leader's orders at every step."""
    p, s = replicated(tmp_path, '[[fault]]\nstep = 5\nkind = "partition"\nmode = "silent"\n'
                                'target = "fusion/leader"\nfor_s = 12\n', "--lease-ttl", "30",
                      "--pace", "0.5", steps=16)
    assert p.returncode == 0, p.stderr[-2000:]
    sim = swarm_json("sim", "--uavs", "3", "--steps", "16", "--seed", "7", "--trace",
                     "--quiet")
    assert s["trace"] == sim["trace"] and s["lost"] == 0
    first, second = [e for e in recorded_events(s) if e["kind"] == "leader"][:2]
    assert second["detail"]["deposed"] == first["detail"]["term"]
    assert [e for e in s["events"] if e["kind"] == "fenced"]
    v = verdict(s["mcap"])
    assert v["single_leader"]["status"] == "ok" and v["failover"]["status"] == "ok"


def test_a_leader_paused_past_its_lease_is_fenced_off(tmp_path):
    """Paused 4 s with a 2 s lease: a standby leads (a new term); the old leader, continued
    while the mission goes on, finds its lease unrenewed and publishes nothing more (it
    exits, and comes back as a standby); no UAV flies an order of the old term after one of
    the new."""
    p, s = replicated(tmp_path, '[[fault]]\nstep = 5\nkind = "pause"\n'
                                'target = "fusion/leader"\nfor_s = 4\n', "--lease-ttl", "2",
                      "--pace", "0.5", steps=20)
    assert p.returncode == 0, p.stderr[-2000:]
    sim = swarm_json("sim", "--uavs", "3", "--steps", "20", "--seed", "7", "--trace",
                     "--quiet")
    assert s["trace"] == sim["trace"] and s["lost"] == 0
    assert len(leaders(s)) == 2
    assert [e for e in s["events"] if e["kind"] == "fenced"]
    v = verdict(s["mcap"])
    assert v["single_leader"]["status"] == "ok"


@pytest.mark.root
def test_a_leader_partitioned_from_etcd_alone_is_fenced_off(tmp_path):
    """Silently cut from the etcd members alone (the fencing case: it still reaches the
    UAVs and could go on ordering them): it cannot renew its lease and stops before the
    lease can expire; a standby leads (a new term) from its shadow. (Cut from everyone: the
    leader's host isolated, tests/hosts/test_hosts_replicas.py.)"""
    p, s = replicated(tmp_path, '[[fault]]\nstep = 5\nkind = "partition"\nmode = "silent"\n'
                                'target = "fusion/leader"\npeers = ["etcd"]\nfor_s = 4\n',
                      "--lease-ttl", "2", "--pace", "0.5", steps=20)
    assert p.returncode == 0, p.stderr[-2000:]
    sim = swarm_json("sim", "--uavs", "3", "--steps", "20", "--seed", "7", "--trace",
                     "--quiet")
    assert s["trace"] == sim["trace"] and s["lost"] == 0
    fault = next(e for e in s["events"] if e["kind"] == "fault")
    first = leaders(s)[0]["text"].split()[0]  # "fusion-R leads from ..."
    assert f"({first.replace('-', '/')} now)" in fault["text"]  # the replica that led
    assert len(leaders(s)) == 2 and [e for e in s["events"] if e["kind"] == "fenced"]
    v = verdict(s["mcap"])
    assert v["single_leader"]["status"] == "ok" and v["failover"]["status"] == "ok"


def test_a_standby_killed_changes_nothing(tmp_path, sim):
    p, s = replicated(tmp_path, '[[fault]]\nstep = 4\nkind = "kill"\n'
                                'target = "fusion/standby"\n')
    assert p.returncode == 0, p.stderr[-2000:]
    assert s["trace"] == sim["trace"] and s["lost"] == 0
    assert len(leaders(s)) == 1
    verdict(s["mcap"])


def test_replicas_without_etcd_or_with_a_plain_fusion_target_are_refused(tmp_path):
    env = dict(os.environ, PATH="/nonexistent")
    p = subprocess.run([*SWARM, "run", "--fusion-replicas", "2", "--steps", "3", "--out",
                        str(tmp_path), "--quiet"], capture_output=True, text=True, env=env,
                       timeout=60)
    assert p.returncode == 2 and "needs etcd, which is missing (Debian package etcd-server)" \
        in p.stderr and len(p.stderr.strip().splitlines()) == 1
    (tmp_path / "f.toml").write_text('[[fault]]\nstep = 2\nkind = "kill"\ntarget = "fusion"\n')
    p = subprocess.run([*SWARM, "run", "--fusion-replicas", "2", "--faults",
                        str(tmp_path / "f.toml"), "--steps", "4", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "names fusion/leader or fusion/standby" in p.stderr
    (tmp_path / "g.toml").write_text('[[fault]]\nstep = 2\nkind = "kill"\n'
                                     'target = "fusion/leader"\n')
    p = subprocess.run([*SWARM, "run", "--faults", str(tmp_path / "g.toml"), "--steps", "4",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "needs --fusion-replicas 2 or more" in p.stderr


def test_bench_rows_of_replicas(tmp_path):
    """`swarm bench --only replicas`: standbys' cost and failover time, measured for real
    (the figures are the bench's; the test checks they were measured, not how fast)."""
    p = subprocess.run([*SWARM, "bench", "--quick", "--only", "replicas", "--json", "--png",
                        ""], capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stderr[-2000:]
    rows = {r["name"]: r for r in json.loads(p.stdout)["results"]}
    assert rows["lockstep_step_time_2_standbys"]["ratio"] > 0
    assert rows["lockstep_step_time_2_standbys"]["lost"] == 0
    fo = rows["failover_leader_sigkill_ttl2"]
    assert fo["value"] is not None and fo["value"] > 0 and fo["lost"] == 0


def test_etcd_one_member_of_three_down_changes_nothing_two_down_wait_for_it(tmp_path):
    """Three etcd members: one killed, and nothing happens; then two stopped for 4 s: no
    quorum, the leader cannot renew and stops (fenced), no leader while it lasts, and the
    mission goes on once they are back, with the estimates of an undisturbed run."""
    p, s = replicated(tmp_path, '[[fault]]\nstep = 3\nkind = "kill"\ntarget = "etcd/1"\n',
                      "--etcd-members", "3", "--lease-ttl", "2")
    assert p.returncode == 0, p.stderr[-2000:]
    sim10 = swarm_json("sim", "--uavs", "3", "--steps", "10", "--seed", "7", "--trace",
                       "--quiet")
    assert s["trace"] == sim10["trace"] and s["lost"] == 0 and len(leaders(s)) == 1
    verdict(s["mcap"])
    p, s = replicated(tmp_path, '[[fault]]\nstep = 4\nkind = "stop"\n'
                                'target = ["etcd/2", "etcd/3"]\nfor_s = 4\n',
                      "--etcd-members", "3", "--lease-ttl", "2", "--pace", "0.5", steps=16)
    assert p.returncode == 0, p.stderr[-2000:]
    sim16 = swarm_json("sim", "--uavs", "3", "--steps", "16", "--seed", "7", "--trace",
                       "--quiet")
    assert s["trace"] == sim16["trace"] and s["lost"] == 0
    kinds = [e["kind"] for e in s["events"]]
    assert "fenced" in kinds and len(leaders(s)) == 2
    heal = next(e for e in s["events"] if e["kind"] == "heal")
    assert "mission" not in heal["text"], heal  # healed while the mission waited for it
    verdict(s["mcap"])


def test_chaos_with_replicas_hits_the_leader_a_standby_and_etcd(tmp_path):
    """`swarm chaos --fusion-replicas 2 --etcd-members 3`: the seed's schedule names
    fusion/leader, fusion/standby and an etcd member (asked of etcd when each applies), and
    the run passes the checker."""
    from swarm.runtime.faults.chaos import generate

    entries = generate(5, uavs=3, steps=12, kinds=["kill", "pause"], replicas=2,
                       etcd_members=3)
    named = {t for e in entries for t in ([e["target"]] if isinstance(e["target"], str)
                                          else e["target"])}
    assert {"fusion/leader", "fusion/standby"} <= named and any(t.startswith("etcd/")
                                                                 for t in named)
    assert not any(t.startswith("fusion/") for e in generate(5, uavs=3, steps=12,
                                                             kinds=["kill", "pause"])
                   for t in [str(e["target"])])
    p = subprocess.run([*SWARM, "chaos", "--seed", "5", "--runs", "1", "--steps", "12",
                        "--kinds", "kill,pause", "--fusion-replicas", "2", "--etcd-members",
                        "3", "--out", str(tmp_path), "--json", "--quiet"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    run = json.loads(p.stdout)["runs"][0]
    assert run["ok"] and run["lost"] == 0 and run["violations"] == [], run
    assert "--fusion-replicas 2 --etcd-members 3" in run["reproduce"]


def test_a_mission_said_over_in_etcd_outlives_its_leader(tmp_path):
    """The last leader says in etcd that the mission is over (a key without a lease), so a
    standby that missed the final estimate (cut off when it was published) finds out before
    it leads after it: a real etcd member."""
    from fusion.leadership import Leadership
    from swarm.runtime.etcd import Member

    m = Member(tmp_path / "e1").start(tmp_path / "etcd.log")
    try:
        a = Leadership(m.url, "t-done", "fusion-1", ttl=2.0)
        assert a.campaign() > 0 and not a.done()
        a.mark_done(10)
        a.resign()
        b = Leadership(m.url, "t-done", "fusion-2", ttl=2.0)
        assert b.done()  # what run_replica asks before it campaigns, and after it won
        assert not Leadership(m.url, "t-other", "fusion-2", ttl=2.0).done()
    finally:
        m.stop()
