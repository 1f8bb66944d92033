"""Role specs (swarm.kernel.specs): every built-in service runs from its spec file alone
(``swarm router|record|fusion|uav --spec FILE``), a mission of such services equals ``swarm
sim`` bit for bit, the flags build the same spec, and a bad spec is one line."""

import json
import subprocess
import uuid

import pytest

from helpers import SWARM, Bus, kill_all, start, swarm_json, wait_token
from logs.reader import read_recording
from swarm.kernel.bus import free_port
from swarm.kernel.scenario import Scenario, with_overrides
from swarm.kernel.specs import (Bus as BusSpec, FusionSpec, RecorderSpec, RouterSpec, Time,
                                UavSpec, encode_spec, read_spec)

STEPS = 8


def test_a_mission_of_services_started_from_spec_files_alone_equals_sim(tmp_path):
    run_id = f"t-spec-{uuid.uuid4().hex[:6]}"
    ep = f"tcp/127.0.0.1:{free_port()}"
    scenario = with_overrides(Scenario(), uavs=3, seed=3, steps=STEPS).to_dict()
    client = BusSpec(connect=[ep])
    out = tmp_path / "from-specs.mcap"
    specs = {"router": RouterSpec(bus=BusSpec(listen=[ep])),
             "record": RecorderSpec(run_id=run_id, scenario=scenario, output=str(out),
                                    bus=client),
             "fusion": FusionSpec(run_id=run_id, scenario=scenario, bus=client, expect=3,
                                  time=Time(pace_s=0.02)),
             **{f"uav-{j}": UavSpec(run_id=run_id, uav_id=j, scenario=scenario, bus=client)
                for j in (1, 2, 3)}}
    files = {}
    for name, spec in specs.items():
        files[name] = tmp_path / f"{name}.json"
        files[name].write_bytes(encode_spec(spec))
    log = open(tmp_path / "services.log", "wb")
    procs, bus = {}, None
    try:
        procs["router"] = start("router", "--spec", str(files["router"]), log=log)
        bus = Bus(ep)
        procs["record"] = start("record", "--spec", str(files["record"]), log=log)
        wait_token(bus.session, f"swarm/{run_id}/alive/recorder/*")
        for j in (1, 2, 3):
            procs[f"uav-{j}"] = start("uav", "--spec", str(files[f"uav-{j}"]), log=log)
        procs["fusion"] = start("fusion", "--spec", str(files["fusion"]), log=log)
        for name in ("fusion", "uav-1", "uav-2", "uav-3"):
            assert procs[name].wait(120) == 0, (tmp_path / "services.log").read_text()[-2000:]
        procs["record"].send_signal(2)  # (Ctrl-C: it closes the file and exits 130)
        procs["record"].wait(30)
    finally:
        if bus is not None:
            bus.close()
        for p in procs.values():
            if p.poll() is None:
                p.kill()
        log.close()
        kill_all(run_id)
    rec = read_recording(out)
    assert rec.complete
    ests = {json.loads(m.data)["step"]: json.loads(m.data)["estimate"]
            for m in rec.by_topic("/fusion/estimate")}
    sim = swarm_json("sim", "--uavs", "3", "--steps", str(STEPS), "--seed", "3", "--trace",
                     "--quiet")
    assert [ests[t["step"]] for t in sim["trace"]] == [t["estimate"] for t in sim["trace"]]


def test_the_flags_build_the_spec_a_file_gives(tmp_path):
    """``swarm uav --id 2 --run-id r ...`` and the spec file it amounts to start the same UAV:
    the spec the flags make, written and read back, is the same struct."""
    import argparse

    from swarm.commands import role_specs, services

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    services.add_parsers(sub)
    args = parser.parse_args(["uav", "--id", "2", "--run-id", "r1", "--connect",
                              "tcp/127.0.0.1:7447", "--steps", "5", "--realtime"])
    made = role_specs.uav_spec(args)
    path = tmp_path / "uav.json"
    path.write_bytes(encode_spec(made))
    assert encode_spec(read_spec(str(path), "uav")) == encode_spec(made)
    args = parser.parse_args(["record", "--run-id", "r1", "--output", str(tmp_path / "a.mcap"),
                              "--no-foxglove", "--run-options", '{"pace": 0.1}'])
    rec = role_specs.recorder_spec(args)
    assert (rec.run_id, rec.foxglove, rec.run_options) == ("r1", False, '{"pace": 0.1}')
    args = parser.parse_args(["router", "--listen", "tcp/127.0.0.1:7447", "--lease-s", "3"])
    assert role_specs.router_spec(args) == RouterSpec(bus=BusSpec(listen=["tcp/127.0.0.1:7447"]),
                                                      lease_s=3.0)


@pytest.mark.parametrize("role", ["router", "record"])
def test_a_bad_spec_file_is_one_line(tmp_path, role):
    bad = tmp_path / "bad.json"
    bad.write_text('{"role": "uav", "uav_id": "two"}')
    p = subprocess.run([*SWARM, role, "--spec", str(bad)], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert str(bad) in p.stderr
