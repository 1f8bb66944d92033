"""The viewer's cost: lockstep step time with a viewer and two open pages against none, and
the latency from the bus to a page."""

from __future__ import annotations

import json
import time

import numpy as np

from swarm.bench.core import REFERENCE_MACHINE, Target, benchmark, result, run_json, \
    step_time_from_recording


class Pages:
    """Two pages following a viewer over its WebSocket, in a thread: the latency from each
    frame's publication (the fusion's t_wall) to its arrival at the page."""

    def __init__(self, port: int, count: int = 2):
        import threading

        self.port, self.count = port, count
        self.latencies: list[float] = []
        self.stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        import asyncio

        asyncio.run(self._all())

    async def _all(self):
        import asyncio

        await asyncio.gather(*(self._page() for _ in range(self.count)))

    async def _page(self):
        import asyncio

        import websockets

        end = time.monotonic() + 60
        while not self.stop and time.monotonic() < end:
            try:
                async with websockets.connect(f"ws://127.0.0.1:{self.port}/ws") as ws:
                    first = True
                    while not self.stop:
                        try:
                            msg = json.loads(await asyncio.wait_for(ws.recv(), 0.5))
                        except asyncio.TimeoutError:
                            continue
                        now = time.time()
                        for item in msg.get("items", []):
                            if item.get("type") == "frame" and not first:
                                self.latencies.append(now - item["t_wall"])
                        first = False  # the first batch is history, not news
                return
            except websockets.ConnectionClosed:
                return  # the viewer stopped with the run
            except OSError:
                await asyncio.sleep(0.05)

    def close(self):
        self.stop = True
        self.thread.join(10)


@benchmark("viewer")
def bench_viewer(quick: bool):
    """Lockstep step time with a viewer and two open pages vs without (runs alternated), and
    bus -> page latency (p95)."""
    import tempfile

    from swarm.kernel.bus import free_port

    steps = 40 if quick else 150
    reps = 1 if quick else 3
    times = {"without": [], "with": []}
    pages_latency = []
    with tempfile.TemporaryDirectory() as out:
        for rep in range(reps):
            for mode in ("without", "with"):
                run_id = f"bench-view-{mode}-{rep}"
                extra, pages = [], None
                if mode == "with":
                    http, fox = free_port(), free_port()
                    extra = ["--view", "--view-http", f"127.0.0.1:{http}", "--view-foxglove",
                             f"127.0.0.1:{fox}"]
                    pages = Pages(http)
                try:
                    s = run_json("--uavs", "3", "--steps", str(steps), "--out", out,
                                  "--run-id", run_id, *extra)
                finally:
                    if pages is not None:
                        pages.close()
                        pages_latency += pages.latencies
                times[mode].append(step_time_from_recording(s["mcap"]))
    t_without, t_with = float(np.median(times["without"])), float(np.median(times["with"]))
    p95 = float(np.percentile(pages_latency, 95)) * 1e3 if pages_latency else float("nan")
    return [result("viewer_step_time_ratio_N3", t_with / t_without, "x",
                   baseline=t_without * 1e3, ratio=t_with / t_without,
                   target=Target("<=", 1.1, "x (viewer + 2 pages vs none)"),
                   with_ms=t_with * 1e3, without_ms=t_without * 1e3),
            result("viewer_latency_p95", p95, "ms",
                   target=Target("<=", 100, " ms (bus -> page)", on="value", holds_on=REFERENCE_MACHINE),
                   frames=len(pages_latency),
                   median_ms=float(np.median(pages_latency)) * 1e3 if pages_latency else None)]
