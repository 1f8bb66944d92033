"""Verdicts that do not lie: what ``swarm run`` and ``swarm chaos`` promise by exiting 0,
and the schedules they refuse, with real processes and real faults."""

import json
import subprocess
import uuid
from pathlib import Path

from helpers import SWARM, wait_gone
from logs.reader import read_pieces


def cli(*args, timeout=300, **kw):
    return subprocess.run([*SWARM, *args], capture_output=True, text=True, timeout=timeout,
                          **kw)


def schedule(tmp_path, text: str) -> Path:
    f = tmp_path / f"faults-{uuid.uuid4().hex[:6]}.toml"
    f.write_text(text)
    return f


def run(tmp_path, sched, steps, *extra, tag="v"):
    run_id = f"t-{tag}-{uuid.uuid4().hex[:8]}"
    p = cli("run", "--steps", str(steps), "--out", str(tmp_path), "--run-id", run_id,
            "--faults", str(sched), "--quiet", "--json", *extra)
    assert wait_gone(run_id) == []
    return p, (json.loads(p.stdout) if p.stdout.strip() else None)


def test_a_run_that_lost_data_exits_1_naming_the_loss(tmp_path):
    """The recorder down over steps 5-8 while UAV 2 is killed for good at 6: what UAV 2
    published at step 5 went nowhere (no recorder, and no next life reads its journal).
    Exit 1, one line naming who lost what."""
    sched = schedule(tmp_path, '[[fault]]\nstep = 5\nkind = "kill"\ntarget = "recorder"\n'
                               'until_step = 8\n\n[[fault]]\nstep = 6\nkind = "kill"\n'
                               'target = "uav/2"\n')
    p, s = run(tmp_path, sched, 10, "--no-report", tag="lost")
    assert s is not None and s["lost"] > 0, p.stderr[-1500:]
    assert p.returncode == 1, p.stderr[-1500:]
    last = p.stderr.strip().splitlines()[-1]
    assert last.startswith("swarm run: error: data lost:") and "uav/2" in last, last


def test_a_killed_fusion_keeps_its_journal_so_a_recorder_down_meanwhile_loses_nothing(
        tmp_path):
    """The recorder down over 5-8 while the fusion is killed at 6 (and resumes): what the
    fusion published at step 5 is in its journal on disk, which its next life answers for
    (this lost data before the fusion journaled): lost 0, exit 0."""
    sched = schedule(tmp_path, '[[fault]]\nstep = 5\nkind = "kill"\ntarget = "recorder"\n'
                               'until_step = 8\n\n[[fault]]\nstep = 6\nkind = "kill"\n'
                               'target = "fusion"\n')
    p, s = run(tmp_path, sched, 10, "--no-report", tag="fjournal")
    assert p.returncode == 0 and s["lost"] == 0, p.stderr[-1500:]


def test_a_killed_uav_keeps_its_journal_so_a_recorder_down_meanwhile_loses_nothing(tmp_path):
    """The recorder down over 5-8 while UAV 2 is killed over 6-8: UAV 2's step-5 sample is in
    its journal on disk, which its next life answers for: lost 0, exit 0."""
    sched = schedule(tmp_path, '[[fault]]\nstep = 5\nkind = "kill"\ntarget = "recorder"\n'
                               'until_step = 8\n\n[[fault]]\nstep = 6\nkind = "kill"\n'
                               'target = "uav/2"\nuntil_step = 8\n')
    p, s = run(tmp_path, sched, 10, "--no-report", tag="journal")
    assert p.returncode == 0 and s["lost"] == 0, p.stderr[-1500:]
    assert not list(tmp_path.glob(".*.journals"))  # removed with the run


def test_paused_uavs_and_a_recorder_down_lose_nothing_and_the_report_reads_every_piece(
        tmp_path):
    """Recorder killed over 3-8 while every UAV is paused over 4-8: the backfill waits until
    the UAVs run again, so nothing is lost; the report covers the whole mission."""
    sched = schedule(tmp_path, '[[fault]]\nstep = 3\nkind = "kill"\ntarget = "recorder"\n'
                               'until_step = 8\n\n[[fault]]\nstep = 4\nkind = "pause"\n'
                               'target = "uav/*"\nuntil_step = 8\n')
    p, s = run(tmp_path, sched, 12, tag="pieces")
    assert p.returncode == 0 and s["lost"] == 0 and s["complete"], p.stderr[-1500:]
    assert len(s["pieces"]) == 2
    text = Path(s["mcap"]).with_name(Path(s["mcap"]).stem + "_summary.txt").read_text()
    assert "steps 12;" in text, text
    v = cli("check", *s["pieces"], "--json")
    verdict = json.loads(v.stdout)
    assert verdict["status"] in ("ok", "unknown") and not verdict["violations"], verdict
    # the recorder was down: what it could not see is said, never called ok
    assert v.returncode == (0 if verdict["status"] == "ok" else 3)
    first = cli("check", s["pieces"][0], "--json")  # a piece alone is not the run
    assert first.returncode in (1, 3), first.stderr  # (cut before any estimate: one line)
    assert not first.stdout.strip() or json.loads(first.stdout)["status"] != "ok"


def test_a_window_that_would_heal_after_the_end_restarts_nothing(tmp_path):
    sched = schedule(tmp_path, '[[fault]]\nstep = 5\nkind = "kill"\ntarget = "uav/2"\n'
                               'for_s = 600\n')
    p, s = run(tmp_path, sched, 6, "--no-report", tag="late")
    assert p.returncode == 0, p.stderr[-1500:]
    rec = read_pieces(s["pieces"])
    steps = [json.loads(m.data)["step"] for m in rec.by_topic("/fusion/estimate")]
    assert steps.count(6) == 1 and max(steps) == 6
    events = [json.loads(m.data) for m in rec.by_topic("/event")]
    heal = [e for e in events if e["kind"] == "heal"]
    assert heal and "nothing restarted" in heal[0]["text"]
    joins = [e for e in events if e["kind"] == "join" and e["sender"] == "uav/2"]
    assert len(joins) == 1  # never back after the last step
    assert cli("check", *s["pieces"]).returncode == 0


def test_overlapping_windows_on_one_process_are_refused_naming_both(tmp_path):
    cases = [
        ('[[fault]]\nstep = 3\nkind = "pause"\ntarget = "uav/1"\nuntil_step = 10\n\n'
         '[[fault]]\nstep = 5\nkind = "pause"\ntarget = "uav/1"\nuntil_step = 7\n',
         "faults 1 (pause) and 2 (pause) both hold uav/1 at step 5"),
        ('[[fault]]\nstep = 3\nkind = "partition"\ntarget = "uav/1"\nuntil_step = 12\n\n'
         '[[fault]]\nstep = 5\nkind = "loss"\npercent = 10\ntarget = "uav/1"\n'
         'until_step = 7\n', "faults 1 (partition) and 2 (loss) both hold uav/1"),
        ('[[fault]]\nstep = 3\nkind = "kill"\ntarget = "uav/2"\nuntil_step = 6\n\n'
         '[[fault]]\nstep = 4\nkind = "kill"\ntarget = "uav/2"\nuntil_step = 8\n',
         "faults 1 (kill) and 2 (kill) both hold uav/2 at step 4"),
    ]
    for text, expect in cases:
        p = cli("run", "--steps", "14", "--faults", str(schedule(tmp_path, text)), "--out",
                str(tmp_path / "o"))
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and expect in lines[0], p.stderr
    assert not list((tmp_path / "o").glob("*.mcap"))


def test_a_run_that_failed_to_start_does_not_block_its_id_and_no_lock_is_left(tmp_path):
    run_id = f"t-start-{uuid.uuid4().hex[:8]}"
    bad = cli("run", "--steps", "3", "--out", str(tmp_path), "--run-id", run_id,
              "--connect", "tcp/127.0.0.1:9")  # nothing listens there: refused at start
    assert bad.returncode == 2
    ok = cli("run", "--steps", "3", "--out", str(tmp_path), "--run-id", run_id, "--quiet",
             "--no-report")
    assert ok.returncode == 0, ok.stderr[-1500:]
    assert not list(tmp_path.glob(".*.lock"))
    again = cli("run", "--steps", "3", "--out", str(tmp_path), "--run-id", run_id)
    assert again.returncode == 2 and "already recorded" in again.stderr


def test_chaos_refuses_empty_kinds_and_an_earlier_session_and_fails_a_timed_out_run(tmp_path):
    empty = cli("chaos", "--kinds", "", "--out", str(tmp_path / "c"))
    assert empty.returncode == 2 and "--kinds is empty" in empty.stderr
    out = tmp_path / "chaos"
    p = cli("chaos", "--seed", "3", "--runs", "1", "--steps", "12", "--kinds", "pause",
            "--run-timeout", "10", "--pace", "2", "--out", str(out), "--quiet", "--json",
            timeout=240)
    summary = json.loads((out / "summary.json").read_text())
    (row,) = summary["runs"]
    assert p.returncode == 1 and row["status"] == "failed", p.stderr[-1500:]
    assert "--run-timeout" in row["violations"][0]["text"]
    again = cli("chaos", "--seed", "3", "--runs", "1", "--kinds", "pause", "--out", str(out))
    assert again.returncode == 2 and "earlier chaos session" in again.stderr
    assert wait_gone("chaos-3") == []


def test_a_step_with_no_member_alive_closes_at_once(tmp_path):
    """Every UAV killed over steps 3-7 with a 30 s deadline: each of those steps closes as
    soon as it starts (nobody to wait for), not after 30 s (4 steps: 2 minutes before)."""
    sched = schedule(tmp_path, '[[fault]]\nstep = 3\nkind = "kill"\ntarget = "uav/*"\n'
                               'until_step = 7\n')
    p, s = run(tmp_path, sched, 8, "--no-report", "--deadline", "30", tag="empty")
    assert p.returncode == 0, p.stderr[-1500:]
    assert s["wall_s"] < 60, s["wall_s"]
    rec = read_pieces(s["pieces"])
    fused = {json.loads(m.data)["step"]: json.loads(m.data)["fused"]
             for m in rec.by_topic("/fusion/estimate")}
    assert all(not fused[k] for k in (3, 4, 5, 6)) and all(fused[k] for k in (7, 8))


def test_ctrl_c_of_chaos_stops_the_run_cleanly_and_writes_the_summary(tmp_path):
    import os
    import signal
    import time

    out = tmp_path / "chaos"
    proc = subprocess.Popen([*SWARM, "chaos", "--seed", "5", "--runs", "3", "--steps", "30",
                             "--kinds", "pause", "--pace", "0.5", "--out", str(out),
                             "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        mcap = out / "run-5" / "chaos-5.mcap"
        end = time.monotonic() + 120
        while not mcap.exists() and time.monotonic() < end:
            time.sleep(0.2)
        assert mcap.exists(), "the first run never started recording"
        time.sleep(2.0)  # a few paced steps in (not a wait for correctness: any point works)
        os.kill(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-1500:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] and len(summary["runs"]) == 1
    assert summary["runs"][0]["status"] == "failed"
    assert "interrupted" in summary["runs"][0]["violations"][0]["text"]
    assert wait_gone("chaos-5") == []
    from logs.reader import read_recording

    assert read_recording(mcap).footer_seen  # the run finished its recording


def test_a_heal_that_cannot_be_done_fails_the_run_naming_it(tmp_path):
    """UAV 1's link is cut over steps 3-6; meanwhile its link disappears from under the
    nemesis (someone deleted it): the heal cannot bring it back, and the run says so."""
    import time
    import zlib

    from swarm.runtime.faults.netns import leftovers, sh

    sched = schedule(tmp_path, '[[fault]]\nstep = 3\nkind = "partition"\ntarget = "uav/1"\n'
                               'until_step = 6\n')
    run_id = f"t-heal-{uuid.uuid4().hex[:8]}"
    prefix = f"sw{zlib.crc32(run_id.encode()) % 16**6:06x}"
    proc = subprocess.Popen([*SWARM, "run", "--steps", "10", "--out", str(tmp_path),
                             "--run-id", run_id, "--faults", str(sched), "--quiet",
                             "--no-report", "--pace", "0.3"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        link, was_up = None, False
        end = time.monotonic() + 60
        while link is None and time.monotonic() < end:  # the cut: uav-1's link, up, goes down
            for line in sh("ip", "-o", "link", "show", check=False).stdout.splitlines():
                name = line.split(":")[1].strip().split("@")[0]
                if name == f"{prefix[-6:]}h2":
                    up = "UP" in line.split("<", 1)[1].split(">", 1)[0].split(",")
                    if was_up and not up:
                        link = name
                    was_up = was_up or up
            time.sleep(0.05)
        assert link is not None, "the partition never took"
        sh("ip", "link", "del", link)
        _, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, err[-1500:]
    last = err.strip().splitlines()[-1]
    assert last.startswith("swarm run: error:") and link in last, last
    assert wait_gone(run_id) == [] and leftovers(prefix) == []


def test_a_viewer_beside_the_run_does_not_hold_its_end(tmp_path):
    """The viewer never exits by itself: the run's wind-down must not wait for it (it added
    15 s to every run)."""
    from swarm.kernel.bus import free_port

    run_id = f"t-vend-{uuid.uuid4().hex[:8]}"
    p = cli("run", "--steps", "3", "--out", str(tmp_path), "--run-id", run_id, "--quiet",
            "--no-report", "--json", "--view", "--view-http", f"127.0.0.1:{free_port()}",
            "--view-foxglove", f"127.0.0.1:{free_port()}")
    assert p.returncode == 0, p.stderr[-1500:]
    assert json.loads(p.stdout)["wall_s"] < 12  # the old wind-down alone waited 15 s
    assert wait_gone(run_id) == []


def test_the_runs_word_is_the_checkers_unknown_only_where_the_recorder_was_down(tmp_path):
    """The recorder killed at step 4 until 9 while every UAV is paused 5-9: lost 0, complete,
    exit 0; and the run's summary carries the checker's verdict, the very one `swarm check`
    gives on the pieces: unknown for the estimates published while no recorder ran (3-7),
    everything else verified."""
    sched = schedule(tmp_path, '[[fault]]\nstep = 4\nkind = "kill"\ntarget = "recorder"\n'
                               'until_step = 9\n\n[[fault]]\nstep = 5\nkind = "pause"\n'
                               'target = "uav/*"\nuntil_step = 9\n')
    p, s = run(tmp_path, sched, 16, "--no-report", tag="agree")
    assert p.returncode == 0, p.stderr[-1500:]
    assert s["lost"] == 0 and s["complete"] and len(s["pieces"]) == 2
    assert s["check"]["status"] == "unknown" and s["check"]["violations"] == []
    blind = ("steps 3-7: the recording did not see the tokens then (a fault on the recorder "
             "or the router, or a gap between pieces)")
    assert s["check"]["unknown"] == [f"members_only: {blind}",
                                     f"membership: estimates of {blind}"]
    c = cli("check", *s["pieces"], "--json")
    assert c.returncode == 3 and json.loads(c.stdout)["unknown"] == s["check"]["unknown"]
    assert "not verified: members_only: steps 3-7" in p.stderr.replace("\n", " ")


def test_same_as_names_another_seed_first_and_a_cut_copy_is_unknown(tmp_path):
    """Two runs of different seeds are not compared step by step: the set-up differs and
    is said first. A copy cut before its end equals the original as far as read: unknown
    (exit 3), never "same"; a file cut before any estimate: check exits 3 too."""
    runs = {}
    for seed in ("1", "2"):
        run_id = f"t-seed{seed}-{uuid.uuid4().hex[:6]}"
        p = cli("run", "--steps", "4", "--seed", seed, "--out", str(tmp_path), "--run-id",
                run_id, "--quiet", "--no-report", "--no-check")
        assert p.returncode == 0, p.stderr[-1500:]
        runs[seed] = tmp_path / f"{run_id}.mcap"
    d = cli("check", str(runs["1"]), "--same-as", str(runs["2"]), "--json")
    out = json.loads(d.stdout)
    assert d.returncode == 1 and out["first_difference"]["what"] == "seed"
    assert "DIFFERENT: not runs of one set-up: scenario: run.seed differs (1 vs 2)" in d.stderr
    data = runs["1"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:len(data) - 40])  # the footer and some of the summary lost
    d = cli("check", str(runs["1"]), "--same-as", str(cut), "--json")
    assert d.returncode == 3 and json.loads(d.stdout)["status"] == "unknown", d.stderr
    assert "UNKNOWN: the same up to step 4 as far as read; the second recording is not whole" \
        in d.stderr
    head = tmp_path / "head.mcap"
    head.write_bytes(data[:600])
    c = cli("check", str(head))
    assert c.returncode == 3 and "nothing of the run can be checked" in c.stderr
    assert len(c.stderr.strip().splitlines()) == 1
