"""The viewer's page under load, measured in headless Chromium over its DevTools protocol:
``swarm view RECORDING`` serves the page, Chromium opens it (real time: a virtual-time budget
would make every duration read 0), and the page draws each step of the recording in turn;
the page's own account of each update (``renderStats``: drawing and the layout it causes)
is read back."""

from __future__ import annotations

import json
import shutil
import subprocess
import tempfile
import time
import urllib.request

from swarm.bench.core import stop_group, stop_process
from swarm.kernel.bus import free_port
from swarm.kernel.interpreter import swarm_command

DRAW_EVERY_STEP = """(() => { RENDER_MS.length = 0;
  for (let k = 0; k < S.frames.length; k++) { S.follow = false; S.cursor = k; render(); }
  return renderStats(); })()"""


def page_render_times(mcap: str, frames: int, timeout: float = 120.0) -> dict | None:
    """{count, median_ms, p95_ms, max_ms} of the page drawing each of ``frames`` steps of
    ``mcap``; None without a Chromium on this machine."""
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        return None
    http, devtools = free_port(), free_port()
    viewer = subprocess.Popen([*swarm_command(), "view", mcap, "--http",
                               f"127.0.0.1:{http}", "--no-foxglove"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        with tempfile.TemporaryDirectory() as profile:
            browser = subprocess.Popen([exe, "--headless", "--no-sandbox", "--disable-gpu",
                                        "--no-first-run", "--window-size=1400,900",
                                        f"--remote-debugging-port={devtools}",
                                        f"--user-data-dir={profile}", "about:blank"],
                                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                       start_new_session=True)
            try:
                return measure(devtools, f"http://127.0.0.1:{http}/", frames, timeout)
            finally:
                stop_group(browser)  # (its renderers write into the profile until gone)
    finally:
        stop_process(viewer)


def measure(devtools: int, url: str, frames: int, timeout: float) -> dict:
    from websockets.sync.client import connect

    end = time.monotonic() + timeout
    page = until(end, lambda: next((t for t in devtools_targets(devtools)
                                    if t.get("type") == "page"), None))
    with connect(page["webSocketDebuggerUrl"], max_size=None) as ws:
        calls = iter(range(1, 10**6))

        def evaluate(expression: str):
            n = next(calls)
            ws.send(json.dumps({"id": n, "method": "Runtime.evaluate", "params": {
                "expression": expression, "returnByValue": True}}))
            while True:
                msg = json.loads(ws.recv(timeout=max(1.0, end - time.monotonic())))
                if msg.get("id") == n:
                    return msg.get("result", {}).get("result", {}).get("value")

        evaluate(f"location.href = {json.dumps(url)}")
        until(end, lambda: (evaluate("typeof S === 'object' && S.frames.length") or 0) >= frames)
        return evaluate(DRAW_EVERY_STEP)


def devtools_targets(port: int) -> list:
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=2) as r:
            return json.loads(r.read())
    except OSError:
        return []


def until(end: float, probe):
    """``probe()`` until it gives something true (a page still loading is polled: this is a
    benchmark's set-up, not a verdict), or TimeoutError at ``end``."""
    while time.monotonic() < end:
        got = probe()
        if got:
            return got
        time.sleep(0.2)
    raise TimeoutError("the viewer's page did not load its recording in time")
