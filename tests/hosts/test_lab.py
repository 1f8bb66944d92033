"""``swarm lab``: hosts made and removed for real (namespaces, a bridge, an sshd each),
reached over ssh with the lab's own keys; a lab in use, a lab whose ``up`` failed half-way and
a lab whose run crashed are all removed by ``down``, which is safe twice."""

import json
import subprocess
import tomllib

import pytest

from helpers import SWARM, wait_gone
from swarm.runtime.hostlab import HostLab, namespaces

pytestmark = pytest.mark.root


def lab_cmd(*args, timeout=120) -> subprocess.CompletedProcess:
    return subprocess.run([*SWARM, "lab", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_up_status_down_twice(tmp_path):
    d = tmp_path / "lab"
    p = lab_cmd("up", "--hosts", "2", "--uavs", "3", "--out", str(d), "--json")
    try:
        assert p.returncode == 0, p.stderr
        made = json.loads(p.stdout)
        cluster = tomllib.loads((d / "cluster.toml").read_text())
        assert [h["roles"] for h in cluster["host"]] == [
            ["router", "recorder", "fusion", "uav/1", "uav/3"], ["router", "uav/2"]]
        for h in cluster["host"]:  # reached over ssh with the lab's key and known_hosts
            q = subprocess.run(["ssh", "-o", "BatchMode=yes", *cluster["ssh"]["options"],
                                h["ssh"], "ip", "-4", "-o", "addr"], capture_output=True,
                               text=True, timeout=30)
            assert q.returncode == 0 and h["address"] in q.stdout, q.stderr
        again = lab_cmd("up", "--hosts", "2", "--out", str(d))
        assert again.returncode == 2 and "a lab is in use there" in again.stderr
        st = json.loads(lab_cmd("status", str(d), "--json").stdout)
        assert [h["exists"] for h in st["hosts"]] == [True, True]
        assert all(any("sshd" in x for x in h["processes"]) for h in st["hosts"])
    finally:
        down = lab_cmd("down", str(d))
    assert down.returncode == 0 and "removed" in down.stdout
    assert not {h["namespace"] for h in made["hosts"]} & set(namespaces())
    assert not (d / "lab.json").exists() and not (d / "id_ed25519").exists()
    twice = lab_cmd("down", str(d))
    assert twice.returncode == 0 and "nothing to remove" in twice.stdout


def test_an_up_that_fails_half_way_leaves_nothing(tmp_path):
    d = tmp_path / "half"
    blocker = f"{HostLab(d).name}br"  # the bridge's name taken: up fails after the keys
    subprocess.run(["ip", "link", "add", blocker, "type", "bridge"], check=True)
    try:
        p = lab_cmd("up", "--hosts", "2", "--out", str(d))
        assert p.returncode != 0 and len(p.stderr.strip().splitlines()) == 1, p.stderr
        assert not (d / "lab.json").exists() and not (d / "id_ed25519").exists()
        assert not [n for n in namespaces() if n.startswith(HostLab(d).name)]
    finally:
        subprocess.run(["ip", "link", "del", blocker], check=True)
    assert lab_cmd("down", str(d)).returncode == 0


def test_down_after_a_crashed_run_removes_every_process(tmp_path):
    d = tmp_path / "crashed"
    assert lab_cmd("up", "--hosts", "2", "--out", str(d)).returncode == 0
    lab = HostLab.open(d)
    run = subprocess.Popen([*SWARM, "run", "--hosts", str(d / "cluster.toml"), "--out",
                            str(tmp_path / "out"), "--steps", "500", "--pace", "0.2",
                            "--quiet", "--no-report", "--run-id", "t-labcrash"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        import time

        end = time.monotonic() + 60
        while time.monotonic() < end and not any(
                "uav" in x for h in lab.status() for x in h["processes"]):
            time.sleep(0.2)
        assert any("uav" in x for h in lab.status() for x in h["processes"])
        run.kill()  # the controller dies: its hosts are left as they are
        run.wait(10)
    finally:
        down = lab_cmd("down", str(d))
    assert down.returncode == 0, down.stderr
    assert not [n for n in namespaces() if n.startswith(lab.name)]
    assert wait_gone("t-labcrash") == []  # the guardian's and down's work, together


def test_the_ready_schedules_fit_a_lab_of_three():
    from pathlib import Path

    from swarm.runtime.faults.schedule import load

    files = sorted((Path(__file__).parents[2] / "docs" / "faults").glob("*.toml"))
    assert {f.stem for f in files} >= {"host-crash", "leader-isolated", "bridge-partition",
                                       "lossy-link"}
    for f in files:
        s = load(f, uavs=3, steps=20, realtime=False, hosts=("lab-1", "lab-2", "lab-3"))
        assert s.faults and all(t.startswith("host/") or t == "fusion/leader"
                                for x in s.faults for t in x.targets)


def test_a_lab_with_replicas_places_them_and_three_etcd_members(tmp_path):
    from swarm.runtime.cluster import parse
    from swarm.runtime.hostlab import HostLab

    roles = HostLab(tmp_path / "lab", 4).default_roles(uavs=5, replicas=2)
    hosts = [{"name": f"lab-{i}", "ssh": "local", "address": f"198.18.9.{i}", "roles": r}
             for i, r in enumerate(roles, 1)]
    c = parse({"host": hosts})
    assert [h.name for h in c.fusion_hosts] == ["lab-1", "lab-2"]
    assert [h.name for h in c.etcd_hosts] == ["lab-1", "lab-2", "lab-3"]
    assert c.uav_ids == [1, 2, 3, 4, 5] and c.host_of("recorder").name == "lab-1"
    assert "etcd" not in str(HostLab(tmp_path / "one", 3).default_roles())


def test_lab_hosts_run_commands_without_the_operators_startup_files(tmp_path):
    """`swarm lab up` with no --out makes ./lab; a command over ssh on a lab host runs in a
    shell that read none of root's start-up files (on this machine ~/.bashrc runs pyenv,
    whose lock, left by a host crash, once hung every later command), while the real
    machine's files stay as they are."""
    import hashlib
    import pwd
    from pathlib import Path

    home = Path(pwd.getpwnam("root").pw_dir)
    before = {f: hashlib.sha256(f.read_bytes()).hexdigest() for f in home.glob(".*rc")
              if f.is_file()}
    p = subprocess.run([*SWARM, "lab", "up", "--hosts", "1"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    d = tmp_path / "lab"
    try:
        assert p.returncode == 0, p.stderr
        cluster = tomllib.loads((d / "cluster.toml").read_text())
        probe = ("for f in ~/.bashrc ~/.profile ~/.bash_profile; do [ -e $f ] && "
                 "printf '%s %s\\n' $f $(wc -c < $f); done; echo PYENV_ROOT=$PYENV_ROOT")
        q = subprocess.run(["ssh", "-o", "BatchMode=yes", *cluster["ssh"]["options"],
                            cluster["host"][0]["ssh"], probe], capture_output=True,
                           text=True, timeout=30)
        assert q.returncode == 0, q.stderr
        lines = q.stdout.splitlines()
        assert lines[-1] == "PYENV_ROOT=", q.stdout  # what root's ~/.bashrc exports
        assert all(line.endswith(" 0") for line in lines[:-1]), q.stdout
        assert f"{home}/.bashrc 0" in lines or not (home / ".bashrc").exists()
    finally:
        assert lab_cmd("down", str(d)).returncode == 0
    after = {f: hashlib.sha256(f.read_bytes()).hexdigest() for f in home.glob(".*rc")
             if f.is_file()}
    assert after == before


def test_startup_files_are_masked_only_inside_the_namespace(tmp_path):
    """What the lab's sshd runs in: a mount namespace of its own in which each start-up file
    of the home reads empty; outside it, the files are unchanged."""
    from swarm.runtime.hostlab import without_startup_files

    home = tmp_path / "home"
    home.mkdir()
    (home / ".bashrc").write_text("echo SOURCED\n")
    (home / ".profile").write_text("sleep 600\n")
    empty = tmp_path / "empty"
    empty.write_bytes(b"")
    argv = without_startup_files(["sh", "-c", f"cat {home}/.bashrc {home}/.profile; echo end"],
                                 empty, home=str(home))
    p = subprocess.run(argv, capture_output=True, text=True, timeout=30)
    assert p.returncode == 0 and p.stdout == "end\n", (p.stdout, p.stderr)
    assert (home / ".bashrc").read_text() == "echo SOURCED\n"  # untouched out here
