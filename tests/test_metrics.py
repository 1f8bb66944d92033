"""Live metrics for Prometheus: the metrics of crafted messages exactly, and a real Prometheus
(Debian's package, started here on loopback) scraping a paced ``swarm run --metrics`` and a
``swarm view --metrics`` beside it, whose query API shows ``swarm_step`` rising."""

import json
import shutil
import socket
import subprocess
import time
import urllib.parse
import urllib.request
import uuid
from pathlib import Path
from types import SimpleNamespace

import pytest
from prometheus_client import generate_latest
from prometheus_client.parser import text_string_to_metric_families

from helpers import SWARM, kill_all, start, wait_gone
from logs.live_metrics import (METRICS, FusionCollector, RecorderCollector, RunMetrics,
                               collector_registry)
from swarm.kernel.bus import free_port

ROOT = Path(__file__).resolve().parents[1]
PROMETHEUS = shutil.which("prometheus") or "/usr/bin/prometheus"


def samples(registry) -> dict:
    """{(name, sorted labels without run): value} of everything the registry serves."""
    out = {}
    for family in text_string_to_metric_families(generate_latest(registry).decode()):
        for s in family.samples:
            labels = tuple(sorted((k, v) for k, v in s.labels.items() if k != "run"))
            out[(s.name, labels)] = s.value
    return out


def estimate(step, t, fused=(), rejected=None, members=(1, 2, 3), term=0, run="r1", seq=None):
    return json.dumps({"run": run, "sender": "fusion", "seq": seq or 10 * step + 1,
                       "step": step, "t_wall": t, "members": list(members), "term": term,
                       "fused": [{"uav_id": j, "seq": step} for j in fused],
                       "rejected": rejected or {}}).encode()


def event(kind, index, action, seq, window=True, run="r1"):
    entry = {"kind": action, "step": 3, **({"until_step": 6} if window else {})}
    return json.dumps({"run": run, "sender": "launcher", "seq": seq, "step": 3, "kind": kind,
                       "text": "", "detail": {"index": index, "action": action,
                                              "entry": entry}}).encode()


def test_crafted_messages_give_exact_metrics():
    m = RunMetrics("r1")
    est, ev = "swarm/r1/fusion/estimate", "swarm/r1/event"
    m.take(est, estimate(0, 100.0), now=100.0)
    m.take(est, estimate(1, 100.5, fused=[1, 2, 3], rejected={"jump": 2}), now=100.5)
    m.take(est, estimate(1, 102.0, fused=[1, 2, 3], rejected={"jump": 2}, seq=13))  # a repeat
    m.take(est, estimate(2, 101.5, fused=[1, 2], rejected={"jump": 3, "stale": 1},
                         members=(1, 2)), now=101.5)
    # a restarted fusion: its gate counts from 0 again, added to the earlier ones
    m.take(est, estimate(3, 103.5, fused=[1, 2, 3], rejected={"jump": 1}, term=4), now=103.5)
    m.take(ev, event("fault", 1, "pause", 1), now=101.0)
    m.take(ev, event("fault", 2, "kill", 2), now=101.0)
    m.take(ev, event("fault", 3, "inject", 3, window=False), now=101.0)  # no window: not open
    m.take(ev, event("heal", 2, "kill", 4), now=102.0)
    m.take("swarm/r2/fusion/estimate", estimate(9, 1.0, run="r2"))  # another run
    m.take(est, b"{not json")
    m.take(est, json.dumps({"run": "r1", "sender": "fusion", "step": "x"}).encode())
    m.take("swarm/r1/uav/1/rss", estimate(7, 1.0))  # not a key the metrics read
    s = samples(m.registry)
    assert s[("swarm_step", ())] == 3 and s[("swarm_members", ())] == 3
    assert s[("swarm_leader_term", ())] == 4
    assert s[("swarm_samples_fused_total", ())] == 3 + 2 + 3
    assert s[("swarm_samples_rejected_total", (("kind", "jump"),))] == 3 + 1
    assert s[("swarm_samples_rejected_total", (("kind", "stale"),))] == 1
    assert s[("swarm_samples_rejected_total", (("kind", "spoofed"),))] == 0  # every kind
    assert s[("swarm_faults_active", (("kind", "pause"),))] == 1
    assert s[("swarm_faults_active", (("kind", "kill"),))] == 0
    assert s[("swarm_faults_active", (("kind", "inject"),))] == 0
    # steps 0->1, 1->2 and 2->3 by the fusion's clock (the repeat of step 1 counts for none)
    assert s[("swarm_step_seconds_count", ())] == 3
    assert s[("swarm_step_seconds_sum", ())] == pytest.approx(0.5 + 1.0 + 2.0)
    assert s[("swarm_step_seconds_bucket", (("le", "0.5"),))] == 1
    assert s[("swarm_step_seconds_bucket", (("le", "1.0"),))] == 2
    assert s[("swarm_messages_lost_total", ())] == 0
    assert ("swarm_recorder_lag_seconds", ()) not in s  # no recorder answer yet
    m.set_lost(2)
    assert samples(m.registry)[("swarm_messages_lost_total", ())] == 2
    text = generate_latest(m.registry).decode()
    assert 'swarm_step{run="r1"} 3.0' in text and "r2" not in text


def test_the_recorder_lag_is_the_wait_of_the_oldest_message_it_lacks():
    m, t0 = RunMetrics("r1"), time.time()
    m.take("swarm/r1/event", event("fault", 1, "pause", 1), now=t0 - 4)
    m.take("swarm/r1/event", event("heal", 1, "pause", 2), now=t0 - 3)
    m.take("swarm/r1/fusion/estimate", estimate(2, t0, seq=21), now=t0 - 2)
    lag = lambda: samples(m.registry).get(("swarm_recorder_lag_seconds", ()))  # noqa: E731
    m.recorder_status(None, now=t0)
    assert lag() is None  # never answered: nothing known
    m.recorder_status({"max_seq": {"fusion": 20, "launcher": 1}}, now=t0)
    assert lag() == pytest.approx(3.0)  # the launcher's second event, seen at t0 - 3
    m.recorder_status(None, now=t0 + 1)  # no answer: it grows
    assert lag() == pytest.approx(4.0)
    m.recorder_status({"max_seq": {"fusion": 21, "launcher": 2}}, now=t0 + 1)
    assert lag() == 0  # it has everything seen
    m.take("swarm/r1/fusion/estimate", estimate(3, t0, seq=31), now=t0 - 5)
    m.recorder_status({"max_seq": {"fusion": 21, "launcher": 2}}, now=t0 - 10)
    # silent since t0 - 10 (over ANSWER_STALE_S): measured at the scrape, from t0 - 5
    assert lag() == pytest.approx(time.time() - (t0 - 5), abs=0.5)


def test_a_viewer_without_a_run_id_takes_the_first_run_it_sees():
    m = RunMetrics()
    m.take("swarm/first/fusion/estimate", estimate(2, 1.0, run="first"))
    m.take("swarm/second/fusion/estimate", estimate(5, 2.0, run="second"))
    assert 'swarm_step{run="first"} 2.0' in generate_latest(m.registry).decode()


def test_the_fusion_and_the_recorder_serve_their_own():
    from collections import Counter

    svc = SimpleNamespace(run="r1", step=7, term=2, fused_total=13, intake=SimpleNamespace(
        members={1, 2}, gate=SimpleNamespace(counts=Counter(duplicate=4))))
    s = samples(collector_registry(FusionCollector(svc)))
    assert (s[("swarm_step", ())], s[("swarm_members", ())], s[("swarm_leader_term", ())],
            s[("swarm_samples_fused_total", ())]) == (7, 2, 2, 13)
    assert s[("swarm_samples_rejected_total", (("kind", "duplicate"),))] == 4
    import queue

    q = queue.Queue()
    loop = SimpleNamespace(q=q, last_arrival_ns=time.time_ns() - 2_000_000_000,
                           rec=SimpleNamespace(messages=40))
    registry = collector_registry(RecorderCollector(loop, "r1"))
    s = samples(registry)
    assert s[("swarm_recorder_messages_total", ())] == 40 and s[("swarm_recorder_queued", ())] == 0
    assert s[("swarm_recorder_lag_seconds", ())] == 0  # nothing waits
    q.put("m")
    s = samples(registry)
    assert s[("swarm_recorder_queued", ())] == 1 and s[("swarm_recorder_lag_seconds", ())] >= 2


def test_the_dashboard_names_only_metrics_that_exist():
    import re

    board = json.loads((ROOT / "docs" / "grafana-dashboard.json").read_text())
    exprs = [t["expr"] for p in board["panels"] for t in p.get("targets", [])]
    assert len(board["panels"]) >= 7 and len(exprs) >= len(board["panels"])
    base = {re.sub(r"_(bucket|sum|count)$", "", m) for m in METRICS}
    for expr in exprs:
        names = set(re.findall(r"\b(swarm_[a-z_]+)", expr))
        assert names, expr
        for name in names:
            assert re.sub(r"_(bucket|sum|count)$", "", name) in base, (name, expr)
    served = {n for (n, _) in samples(RunMetrics("r").registry)} | {"swarm_step_seconds"}
    assert {"swarm_samples_fused_total", "swarm_faults_active"} <= served | set(METRICS)


def test_a_port_in_use_is_refused_with_one_line(tmp_path):
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    port = busy.getsockname()[1]
    try:
        for argv in (["run", "--metrics", f"127.0.0.1:{port}", "--out", str(tmp_path)],
                     ["view", "--metrics", f"127.0.0.1:{port}", "--no-foxglove", "--http",
                      f"127.0.0.1:{free_port()}"]):
            p = subprocess.run([*SWARM, *argv], capture_output=True, text=True, timeout=60)
            assert p.returncode == 2, p.stderr
            assert p.stderr.strip() == (f"swarm {argv[0]}: error: --metrics 127.0.0.1:{port}: "
                                        "the port is in use")
        free = free_port()
        p = subprocess.run([*SWARM, "run", "--view", "--view-http", f"127.0.0.1:{free}",
                            "--metrics", f"127.0.0.1:{free}", "--out", str(tmp_path)],
                           capture_output=True, text=True, timeout=60)
        assert p.returncode == 2 and "the same port as --view-http" in p.stderr
        assert len(p.stderr.strip().splitlines()) == 1
        assert not list(tmp_path.glob("*.mcap"))
        p = subprocess.run([*SWARM, "view", str(tmp_path / "a.mcap"), "--metrics",
                            f"127.0.0.1:{free_port()}"], capture_output=True, text=True,
                           timeout=60)
        assert p.returncode == 2 and "--metrics: a live run's metrics" in p.stderr
    finally:
        busy.close()


def query(prom: int, expr: str) -> list:
    url = f"http://127.0.0.1:{prom}/api/v1/query?" + urllib.parse.urlencode({"query": expr})
    with urllib.request.urlopen(url, timeout=5) as r:
        answer = json.loads(r.read())
    assert answer["status"] == "success", answer
    return answer["data"]["result"]


def wait_for(what, predicate, timeout: float):
    """``predicate()``'s first true value, polled until ``timeout`` (a deadline, not a
    sleep that guesses)."""
    end, last = time.monotonic() + timeout, None
    while time.monotonic() < end:
        try:
            last = predicate()
            if last:
                return last
        except OSError as exc:  # (Prometheus not listening yet)
            last = exc
        time.sleep(0.3)
    raise TimeoutError(f"{what}: not within {timeout} s (last: {last!r})")


def guide_scrape_config() -> dict:
    """The scrape configuration docs/guides/demo.md shows (its only YAML block)."""
    import re

    import yaml

    text = (ROOT / "docs" / "guides" / "demo.md").read_text()
    section = text.split("## Watching a run in Prometheus and Grafana", 1)[1]
    (block,) = re.findall(r"```yaml\n(.*?)```", section, re.S)
    return yaml.safe_load(block)


def start_prometheus(tmp_path, targets: list[str]):
    """Debian's prometheus on a free loopback port, scraping ``targets`` with the guide's
    configuration."""
    prom = free_port()
    settings = guide_scrape_config()
    assert settings["global"]["scrape_interval"] == "1s"
    settings["scrape_configs"][0]["static_configs"] = [{"targets": targets}]
    config = tmp_path / "prometheus.yml"
    config.write_text(json.dumps(settings))  # (YAML reads JSON)
    data = tmp_path / f"tsdb-{uuid.uuid4().hex[:8]}"
    proc = subprocess.Popen([PROMETHEUS, f"--config.file={config}",
                             f"--storage.tsdb.path={data}",
                             f"--web.listen-address=127.0.0.1:{prom}",
                             "--storage.tsdb.retention.time=1h"],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=open(tmp_path / "prometheus.log", "w"))

    def ready():
        with urllib.request.urlopen(f"http://127.0.0.1:{prom}/-/ready", timeout=2) as r:
            return r.status == 200
    wait_for("prometheus ready", ready, 60)
    return proc, prom, str(data)


def rising(prom: int, expr: str, seen: list):
    """True once two scrapes of ``expr`` have shown a higher value after a lower one."""
    result = query(prom, expr)
    if result:
        value = float(result[0]["value"][1])
        if not seen or seen[-1] != value:
            seen.append(value)
    return len(seen) >= 2 and seen[-1] > seen[0]


@pytest.mark.skipif(not Path(PROMETHEUS).exists(),
                    reason="prometheus missing (bash tests/run installs Debian's)")
def test_a_real_prometheus_sees_a_paced_runs_step_rise(tmp_path):
    run_id = f"met-{uuid.uuid4().hex[:8]}"
    router_port, run_metrics, view_metrics = free_port(), free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{router_port}"
    schedule = tmp_path / "faults.toml"
    schedule.write_text('[[fault]]\nkind = "pause"\ntarget = "uav/2"\nstep = 6\n'
                        'until_step = 20\n')
    prometheus, prom, data = start_prometheus(
        tmp_path, [f"127.0.0.1:{run_metrics}", f"127.0.0.1:{view_metrics}"])
    log = open(tmp_path / "run.log", "w")
    router = start("router", "--listen", endpoint, log=log)
    viewer = run = None
    try:
        viewer = start("view", "--run-id", run_id, "--connect", endpoint, "--no-foxglove",
                       "--http", f"127.0.0.1:{free_port()}", "--metrics",
                       f"127.0.0.1:{view_metrics}", log=log)
        run = subprocess.Popen([*SWARM, "run", "--connect", endpoint, "--run-id", run_id,
                                "--metrics", f"127.0.0.1:{run_metrics}", "--steps", "40",
                                "--pace", "0.3", "--faults", str(schedule), "--quiet",
                                "--no-report", "--out", str(tmp_path / "runs")],
                               stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
        for instance in (run_metrics, view_metrics):
            seen = []
            expr = f'swarm_step{{run="{run_id}",instance="127.0.0.1:{instance}"}}'
            wait_for(f"{expr} rising", lambda: rising(prom, expr, seen), 120)
            assert seen[-1] > seen[0] >= 0
        of = f'{{run="{run_id}",instance="127.0.0.1:{run_metrics}"}}'
        assert float(query(prom, f"swarm_members{of}")[0]["value"][1]) == 3
        assert float(query(prom, f"swarm_samples_fused_total{of}")[0]["value"][1]) > 0
        assert query(prom, f"swarm_recorder_lag_seconds{of}")
        assert query(prom, f"swarm_samples_rejected_total{of}")
        # the pause of uav/2 over steps 6-20 (4 s at 0.3 s a step) is seen open
        wait_for("the pause seen open", lambda: query(
            prom, f'max_over_time(swarm_faults_active{{run="{run_id}",kind="pause"}}[2m])'
            ' == 1'), 120)
        board = json.loads((ROOT / "docs" / "grafana-dashboard.json").read_text())
        for panel in board["panels"]:  # every query of the dashboard, taken by Prometheus
            for target in panel["targets"]:
                query(prom, target["expr"].replace("$run", run_id).replace("$instance", ".*"))
        out, _ = run.communicate(timeout=240)
        assert run.returncode == 0, out[-3000:]
        assert f"metrics: http://127.0.0.1:{run_metrics}/metrics" in out
    finally:
        for p in (run, viewer, router, prometheus):
            if p is not None and p.poll() is None:
                p.terminate()
        for p in (run, viewer, router, prometheus):
            if p is not None:
                try:
                    p.wait(30)
                except subprocess.TimeoutExpired:
                    p.kill()
        log.close()
    assert wait_gone(run_id, 30) == [] and wait_gone(data, 30) == []
    kill_all(run_id)


def scrape(port: int) -> dict:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=5) as r:
        text = r.read().decode()
    return {s.name: s.value for f in text_string_to_metric_families(text) for s in f.samples
            if not s.labels.get("kind")}


def test_a_fusion_and_a_recorder_started_by_hand_serve_their_own(tmp_path):
    """A multi-host run's services, each on its host: ``swarm fusion --metrics`` and ``swarm
    record --metrics`` (here on one machine), scraped while the mission goes on."""
    run_id = f"met-{uuid.uuid4().hex[:8]}"
    router_port, fusion_metrics, recorder_metrics = free_port(), free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{router_port}"
    log = open(tmp_path / "services.log", "w")
    common = ["--connect", endpoint, "--run-id", run_id, "--steps", "40"]
    procs = [start("router", "--listen", endpoint, log=log)]
    try:
        procs.append(start("record", "--connect", endpoint, "--run-id", run_id, "--output",
                           str(tmp_path / "r.mcap"), "--metrics",
                           f"127.0.0.1:{recorder_metrics}", log=log))
        procs.append(start("fusion", *common, "--expect", "3", "--pace", "0.2",
                           "--wait-recorder", "30", "--metrics",
                           f"127.0.0.1:{fusion_metrics}", log=log))
        procs += [start("uav", *common, "--id", str(j), log=log) for j in (1, 2, 3)]
        first = wait_for("the fusion's step", lambda: scrape(fusion_metrics).get(
            "swarm_step", 0) >= 1 and scrape(fusion_metrics), 90)
        later = wait_for("its step rising", lambda: (s := scrape(fusion_metrics))[
            "swarm_step"] > first["swarm_step"] and s, 60)
        assert later["swarm_members"] == 3 and later["swarm_samples_fused_total"] >= 3
        rec = scrape(recorder_metrics)
        assert rec["swarm_recorder_messages_total"] > 0 and "swarm_recorder_lag_seconds" in rec
        assert procs[2].wait(120) == 0  # the mission's end: the fusion exits, and so its server
        with pytest.raises(OSError):
            scrape(fusion_metrics)
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
        log.close()
    assert wait_gone(run_id, 30) == []
