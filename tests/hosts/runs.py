"""What the multi-host tests share: a run over the lab, its verdict, its events."""

import json
import subprocess
import uuid

from helpers import SWARM
from hosts.leftover import leftovers
from logs.reader import read_recording


def rid(tag: str) -> str:
    return f"t-{tag}-{uuid.uuid4().hex[:6]}"


def run(lab, tmp_path, run_id, *args, check_exit=0, timeout=300, cluster=None):
    """``swarm run --hosts`` the lab's cluster file (or ``cluster``): its summary."""
    p = subprocess.run([*SWARM, "run", "--hosts", str(cluster or lab.dir / "cluster.toml"),
                        "--out", str(tmp_path), "--run-id", run_id, "--quiet", "--no-report",
                        "--json", *args], capture_output=True, text=True, timeout=timeout)
    assert p.returncode == check_exit, p.stderr[-3000:]
    return json.loads(p.stdout) if p.stdout.strip() else None


def check(path) -> subprocess.CompletedProcess:
    return subprocess.run([*SWARM, "check", str(path)], capture_output=True, text=True,
                          timeout=120)


def events(path) -> list[dict]:
    rec = read_recording(path)
    return [json.loads(m.data) for m in rec.messages if m.topic.endswith("/event")]


def schedule(tmp_path, text: str):
    p = tmp_path / "faults.toml"
    p.write_text(text)
    return str(p)


def faulted(lab, tmp_path, tag: str, faults: str, *args, cluster=None) -> dict:
    """A run with the schedule ``faults``; nothing of it left on any host, even if it
    failed."""
    run_id = rid(tag)
    try:
        return run(lab, tmp_path, run_id, *args, "--faults", schedule(tmp_path, faults),
                   cluster=cluster)
    finally:
        assert leftovers(lab, run_id) == []
