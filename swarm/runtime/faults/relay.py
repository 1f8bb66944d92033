"""A delaying TCP relay: the ``delay`` fault on a kernel without the netem qdisc.

A run with delay faults routes each process's link to the router through a relay of its
own: the process connects to the relay (on its link's address), the relay to the router.
Until a delay is set it forwards each chunk at once; with one, each chunk read at t is
written at t + delay (+ uniform jitter, never reordering), in both directions. A connection
the relay takes is its own: a process never knows.
"""

from __future__ import annotations

import asyncio
import random
import socket
import threading
import time


class Relays:
    """Relays for several links, on one asyncio loop in a thread of the launcher."""

    def __init__(self, seed: int = 0):
        self.loop = asyncio.new_event_loop()
        self.delays: dict[str, tuple[float, float]] = {}  # link -> (ms, jitter_ms)
        self.rng = random.Random(seed)
        self.servers: dict[str, asyncio.base_events.Server] = {}
        self.thread = threading.Thread(target=self.loop.run_forever, name="relays",
                                       daemon=True)
        self.thread.start()

    def add(self, link: str, listen_host: str, target: tuple[str, int]) -> int:
        """A relay for ``link`` on ``listen_host`` (a free port) to ``target``; its port."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((listen_host, 0))
        port = sock.getsockname()[1]

        async def start():
            return await asyncio.start_server(
                lambda r, w: self._pipe(link, r, w, target), sock=sock)

        self.servers[link] = asyncio.run_coroutine_threadsafe(start(), self.loop).result(10)
        return port

    def set_delay(self, link: str, ms: float, jitter_ms: float = 0.0) -> None:
        self.delays[link] = (float(ms), float(jitter_ms))

    def clear(self, link: str) -> None:
        self.delays.pop(link, None)

    def hold_s(self, link: str) -> float:
        ms, jitter = self.delays.get(link, (0.0, 0.0))
        return max(0.0, ms + (self.rng.uniform(-jitter, jitter) if jitter else 0.0)) / 1e3

    async def _pipe(self, link, client_r, client_w, target) -> None:
        try:
            up_r, up_w = await asyncio.open_connection(*target)
        except OSError:
            client_w.close()
            return
        await asyncio.gather(self._copy(link, client_r, up_w), self._copy(link, up_r, client_w),
                             return_exceptions=True)

    async def _copy(self, link, reader, writer) -> None:
        """Chunks in order, each written no earlier than its read time plus the delay."""
        queue: asyncio.Queue = asyncio.Queue()

        async def send():
            last = 0.0
            while True:
                due, data = await queue.get()
                if data is None:
                    break
                due = max(due, last)  # jitter never reorders a stream
                wait = due - time.monotonic()
                if wait > 0:
                    await asyncio.sleep(wait)
                last = due
                writer.write(data)
                await writer.drain()

        sender = asyncio.ensure_future(send())
        try:
            while True:
                data = await reader.read(65536)
                queue.put_nowait((time.monotonic() + self.hold_s(link), data or None))
                if not data:
                    break
            await sender
        finally:
            sender.cancel()
            writer.close()

    def close(self) -> None:
        async def stop():
            for s in self.servers.values():
                s.close()
            for task in asyncio.all_tasks():
                if task is not asyncio.current_task():
                    task.cancel()

        if self.loop.is_running():
            asyncio.run_coroutine_threadsafe(stop(), self.loop).result(10)
            self.loop.call_soon_threadsafe(self.loop.stop)
            self.thread.join(10)
        self.servers.clear()
