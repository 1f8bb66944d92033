"""Cluster files and hosts refused before anything starts: one line naming the host (or the
key) and the cause, exit 2, nothing written to --out, nothing left on any host."""

import subprocess

import pytest

from helpers import SWARM
from hosts.leftover import leftovers
from swarm.kernel.errors import UsageError
from swarm.runtime.cluster import parse

GOOD = {"host": [{"name": "a", "ssh": "local", "address": "198.18.5.1",
                  "roles": ["router", "recorder", "fusion", "uav/1"]},
                 {"name": "b", "ssh": "root@198.18.5.2", "address": "198.18.5.2",
                  "roles": ["router", "uav/2"]}]}


def variant(**change) -> dict:
    import copy

    d = copy.deepcopy(GOOD)
    for path, value in change.items():
        i, key = path.split("__")
        if value is None:
            del d["host"][int(i)][key]
        else:
            d["host"][int(i)][key] = value
    return d


@pytest.mark.parametrize("data,message", [
    ({**GOOD, "extra": 1}, "unknown key 'extra'"),
    ({"host": []}, "no [[host]] table"),
    (variant(**{"1__name": "a"}), "host 'a': name is used by another host"),
    (variant(**{"1__name": "B!"}), "host 2: name: 'B!' is not [a-z][a-z0-9-]*"),
    (variant(**{"1__roles": ["router", "uav/1"]}), "uav/1 is already on host 'a'"),
    (variant(**{"1__roles": ["router", "uav/3"]}), "uav/2 is on no host"),
    (variant(**{"1__roles": ["router", "gpu"]}),
     "'gpu' is not router, recorder, fusion, etcd or uav/J"),
    (variant(**{"1__roles": ["router", "fusion", "uav/2"]}),
     "2 hosts run a fusion replica: their leader is elected through etcd, so 1, 3 or 5 hosts "
     "need the etcd role (0 have it)"),
    (variant(**{"1__roles": ["router", "etcd", "uav/2"]}),
     "etcd roles elect a leader among fusion replicas"),
    (variant(**{"0__roles": ["router", "recorder", "uav/1"]}), "no host has the fusion role"),
    (variant(**{"0__roles": ["router", "fusion", "uav/1"]}), "no host has the recorder role"),
    (variant(**{"0__roles": ["recorder", "fusion", "uav/1"], "1__roles": ["uav/2"]}),
     "no host has the router role"),
    (variant(**{"1__address": "198.18.5.1"}), "address '198.18.5.1': is given to two hosts"),
    (variant(**{"1__ssh": None}), "host 2: ssh is missing"),
    (variant(**{"1__port": 22}), "unknown key 'port'"),
    ({**GOOD, "ssh": {"swarm": ""}}, "ssh: swarm: must be a command"),
    ({**GOOD, "ssh": {"port": 0}}, "ssh: port: must be a port number"),
    ({**GOOD, "ssh": {"workdir": "tmp"}}, "ssh: workdir: must be an absolute path"),
])
def test_bad_cluster_files(data, message):
    with pytest.raises(UsageError) as e:
        parse(data, "c.toml")
    assert message in str(e.value) and str(e.value).startswith("c.toml: ")


def test_a_good_cluster_file_places_every_service():
    c = parse(GOOD, "c.toml")
    assert c.uav_ids == [1, 2] and c.host_of("fusion").name == "a"
    assert [h.name for h in c.fusion_hosts] == ["a"] and c.etcd_hosts == []
    r = parse(variant(**{"0__roles": ["router", "recorder", "fusion", "etcd", "uav/1"],
                         "1__roles": ["router", "fusion", "uav/2"]}), "r.toml")
    assert [h.name for h in r.fusion_hosts] == ["a", "b"]
    assert [h.name for h in r.etcd_hosts] == ["a"] and r.etcd_ports == (7448, 7449)
    assert c.connect_for(c.host("b")) == ["tcp/198.18.5.2:7447", "tcp/198.18.5.1:7447"]


def refused(tmp_path, cluster_text: str, *args) -> str:
    path = tmp_path / "cluster.toml"
    path.write_text(cluster_text)
    out = tmp_path / "out"
    p = subprocess.run([*SWARM, "run", "--hosts", str(path), "--out", str(out), "--quiet",
                        "--run-id", "t-refused", *args], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert not out.exists() or not list(out.glob("*.mcap"))
    return lines[0]


def test_uavs_must_agree_with_the_cluster(tmp_path, lab):
    text = (lab.dir / "cluster.toml").read_text()
    assert "places 3 UAVs" in refused(tmp_path, text, "--uavs", "4")
    assert "places 1 fusion(s) (a replica per fusion host)" in refused(
        tmp_path, text, "--fusion-replicas", "2")


@pytest.mark.root
def test_unreachable_host_missing_command_other_version(tmp_path, lab):
    text = (lab.dir / "cluster.toml").read_text()
    controller = lab.state["controller"]  # no sshd listens there
    first = lab.state["hosts"][0]["address"]
    line = refused(tmp_path, text.replace(f'ssh = "root@{first}"', f'ssh = "root@{controller}"'))
    assert line.startswith("swarm run: error: host lab-1: cannot be reached over ssh")
    swarm_line = next(x for x in text.splitlines() if x.startswith("swarm = "))
    line = refused(tmp_path, text.replace(swarm_line, 'swarm = "/nonexistent/swarm"'))
    assert "has no /nonexistent/swarm command" in line
    line = refused(tmp_path, text.replace(swarm_line, 'swarm = "echo swarm 0.0.0-other"'))
    assert "runs 'swarm 0.0.0-other --version', this is swarm " in line
    assert leftovers(lab, "t-refused") == []


@pytest.mark.root
def test_a_run_id_in_use_on_a_host_is_refused_and_left_alone(tmp_path, lab):
    d = f"/tmp/swarm-{lab.name}/t-refused/lab-2"
    subprocess.run(["mkdir", "-p", d], check=True)
    try:
        subprocess.run(["touch", f"{d}/keep-me"], check=True)
        line = refused(tmp_path, (lab.dir / "cluster.toml").read_text())
        assert "host lab-2: run id 't-refused' is in use there" in line
        assert subprocess.run(["test", "-e", f"{d}/keep-me"]).returncode == 0
    finally:
        subprocess.run(["rm", "-rf", f"/tmp/swarm-{lab.name}/t-refused"], check=True)
