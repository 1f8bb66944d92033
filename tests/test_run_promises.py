"""What an exit 0 of ``swarm run`` promises, row by row of README's table: each way of not
keeping a promise is one line naming it (the live runs that produce them are in
tests/fault/test_verdicts.py; a recording whose last piece is cut is made here by hand)."""

import pytest

from crafted import rewrite
from logs.reader import read_pieces, read_recording
from swarm.kernel.errors import SwarmError
from swarm.runtime.run_summary import check_promises, count_lost_goodbyes


def summary(**kw):
    base = {"lost": 0, "loss": {}, "complete": True, "recording_problem": None,
            "mcap": "runs/r.mcap"}
    return {**base, **kw}


def test_kept_promises_pass():
    check_promises(summary())


@pytest.mark.parametrize("kw,failures,text", [
    ({"lost": 2, "loss": {"fusion": {"lost": 2}}}, (), "data lost: 2 message(s) sent are not "
                                                        "in the recording (fusion 2)"),
    ({"complete": False, "recording_problem": "no footer (file cut off)"}, (),
     "recording not complete: no footer (file cut off)"),
    ({}, ("fault 1: its heal failed: NetError: x",), "a fault was not healed: fault 1"),
])
def test_each_broken_promise_is_one_line(kw, failures, text):
    with pytest.raises(SwarmError) as exc:
        check_promises(summary(**kw), failures)
    assert text in str(exc.value) and "\n" not in str(exc.value)


def test_a_goodbye_due_and_not_recorded_is_a_lost_message():
    """Seen at 300 UAVs: 22 exited 0, their goodbyes never reached the recording, and the run
    said lost 0 (a sender without a goodbye was counted by its highest sequence)."""
    loss = {"lost": 0, "senders": {
        "uav/1": {"sent": 7, "recorded": 7, "lost": 0, "declared": True},
        "uav/2": {"sent": 6, "recorded": 6, "lost": 0, "declared": False}}}
    out = count_lost_goodbyes(loss, {"uav/1", "uav/2"})
    assert out["lost"] == 1 and out["senders"]["uav/2"]["lost"] == 1
    assert out["senders"]["uav/1"]["lost"] == 0  # its goodbye is there
    with pytest.raises(SwarmError) as exc:
        check_promises(summary(lost=out["lost"], loss=out["senders"]))
    assert "uav/2 1 (its goodbye)" in str(exc.value)
    # a UAV that did not exit cleanly (killed) owes no goodbye
    assert count_lost_goodbyes({"lost": 0, "senders": {}}, ())["lost"] == 0


def test_a_cut_last_piece_is_not_whole_but_a_cut_first_one_continued_is(tmp_path):
    from helpers import swarm_json

    s = swarm_json("run", "--steps", "4", "--out", str(tmp_path), "--run-id", "t-whole",
                   "--quiet", "--no-report")
    rec = read_recording(s["mcap"])
    first = rewrite(rec, tmp_path / "t-whole.1.mcap", chunk_size=1024)
    data = first.read_bytes()
    cut = tmp_path / "t-whole.2.mcap"
    cut.write_bytes(data[:len(data) * 2 // 3])
    assert read_pieces([first]).whole_run
    assert not read_recording(cut).whole_run  # a single piece, cut: not whole
    late = tmp_path / "t-whole.3.mcap"
    late.write_bytes(data)  # a finished piece beside the cut one: the run is whole
    assert read_pieces([cut, late]).whole_run
