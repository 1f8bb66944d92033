"""``swarm view``: a run made visible while it happens, in any browser and in Foxglove.

One process, three outputs fed from the same messages:
- a dashboard page at ``http://HOST:PORT/`` (every asset in the package: no internet needed),
  live over a WebSocket at ``/ws``; a page that connects gets every frame so far, then the new
  ones;
- ``GET /state.json``: the current snapshot, for scripts;
- the Foxglove WebSocket protocol (foxglove-sdk's server, subprotocol ``foxglove.sdk.v1``):
  the recordings' ``/viz/scene`` and ``/viz/log`` channels and every bus topic with its JSON
  Schema (``swarm.view.foxglove_bridge``).

The viewer only listens: it never publishes on the run's keys. Zenoh callbacks only queue;
the asyncio loop decodes and sends. Every page has its own bounded queue: a slow, stalled or
closed browser loses its own updates (and is sent the whole picture again when it catches
up), never anyone else's, and never slows the run, which is in other processes anyway.
"""

from __future__ import annotations

import asyncio
import json
import mimetypes
import queue
import threading
import time
from pathlib import Path

from swarm.view.state import RunView

STATIC = Path(__file__).resolve().parent / "static"
PAGE_QUEUE = 1000  # updates a page may lag behind before it is resynchronised
NO_RUN_AFTER_S = 5.0  # with --run-id and nothing seen by then, the page says so


class Page:
    def __init__(self, ws):
        self.ws = ws
        self.q: asyncio.Queue = asyncio.Queue(PAGE_QUEUE)
        self.resync = False


class Viewer:
    """The page server around a RunView; ``feed`` is called from any thread."""

    def __init__(self, run_id: str | None, mode: str = "live", foxglove=None):
        self.view = RunView(run_id)
        self.mode = mode
        self.foxglove = foxglove
        self.pages: set[Page] = set()
        self.inbox: queue.Queue = queue.Queue()
        self.started = time.monotonic()
        self.loop: asyncio.AbstractEventLoop | None = None
        self.status = ("waiting for the first run on the bus" if run_id is None else
                       f"waiting for run {run_id!r}")

    # -- the bus side -----------------------------------------------------------------------
    def feed(self, topic: str, data: bytes, t_ns: int | None = None) -> None:
        self.inbox.put((topic, data, t_ns if t_ns is not None else time.time_ns()))

    def _drain(self) -> None:
        updates = []
        while True:
            try:
                topic, data, t_ns = self.inbox.get_nowait()
            except queue.Empty:
                break
            if self.view.run_id is None:
                parts = topic.split("/")
                if len(parts) >= 3 and parts[0] == "swarm":
                    self.view = RunView(parts[1])  # the first run it sees (and it says so)
                    self.view.history.run_id = parts[1]
                    self.status = f"following run {parts[1]!r}, the first one seen"
                    updates.append({"type": "status", "text": self.status})
            if self.foxglove is not None:
                self.foxglove.log(topic, data, t_ns)
            updates += self.view.take(topic, data, t_ns)
        if not self.view.frames and self.view.run_id is not None and self.mode == "live" and \
                time.monotonic() - self.started > NO_RUN_AFTER_S and "no run" not in self.status \
                and not self.view.messages:
            self.status = (f"no run {self.view.run_id!r} on this router: nothing of it seen for "
                           f"{NO_RUN_AFTER_S:g} s (still listening)")
            updates.append({"type": "status", "text": self.status})
        elif self.view.frames and self.mode == "live" and not self.status.startswith("following"):
            self.status = f"following run {self.view.run_id!r}"
            updates.append({"type": "status", "text": self.status})
        for u in updates:
            self._broadcast(u)

    def _broadcast(self, update: dict) -> None:
        text = json.dumps(update)  # once, for every page
        for page in list(self.pages):
            if page.resync:
                continue
            try:
                page.q.put_nowait(text)
            except asyncio.QueueFull:
                page.resync = True  # it will get the whole picture again, not a gap

    # -- the page side ----------------------------------------------------------------------
    def hello(self) -> list[dict]:
        return ([{"type": "mode", "mode": self.mode}, {"type": "status", "text": self.status}]
                + self.view.snapshot())

    async def _serve_page(self, ws) -> None:
        page = Page(ws)
        self.pages.add(page)
        try:
            await ws.send(json.dumps({"type": "batch", "items": self.hello()}))
            while True:
                if page.resync:
                    page.q = asyncio.Queue(PAGE_QUEUE)
                    page.resync = False
                    await ws.send(json.dumps({"type": "reset"}))
                    await ws.send(json.dumps({"type": "batch", "items": self.hello()}))
                item = await page.q.get()
                if item is None:  # the viewer stops
                    return
                items = [item]
                while not page.q.empty() and len(items) < 200:
                    nxt = page.q.get_nowait()
                    if nxt is None:
                        return
                    items.append(nxt)
                await ws.send(f'{{"type": "batch", "server_time": {time.time()!r}, '
                              f'"items": [{",".join(items)}]}}')
        except Exception:  # the page went away: nothing to do but forget it
            pass
        finally:
            self.pages.discard(page)

    def layout(self) -> str:
        """The Foxglove layout (swarm/view/foxglove_layout.json) with its raw-message panel
        on this run's estimate topic (the file itself names /viz/log, which every recording
        and server has: a layout cannot name a topic whose run it does not know)."""
        layout = json.loads((Path(__file__).with_name("foxglove_layout.json")).read_text())
        run = self.view.run_id
        if run is not None:
            from swarm.kernel.keys import Keys

            for panel, cfg in layout.get("configById", {}).items():
                if panel.startswith("RawMessages!"):
                    cfg["topicPath"] = Keys(run).estimate
        return json.dumps(layout, indent=1)

    async def _http(self, connection, request):
        from websockets.datastructures import Headers
        from websockets.http11 import Response

        path = request.path.split("?", 1)[0]
        if path == "/ws":
            return None  # the WebSocket handshake goes on
        if path == "/state.json":
            body = json.dumps(dict(self.view.state(), status=self.status,
                                   mode=self.mode)).encode()
            return Response(200, "OK", Headers({"Content-Type": "application/json",
                                                "Cache-Control": "no-store"}), body)
        if path == "/foxglove-layout.json":
            return Response(200, "OK", Headers({"Content-Type": "application/json",
                                                "Cache-Control": "no-store"}),
                            self.layout().encode())
        name = "index.html" if path in ("/", "/index.html") else path.lstrip("/")
        f = (STATIC / name).resolve()
        if not str(f).startswith(str(STATIC)) or not f.is_file():
            return connection.respond(404, f"not found: {path}\n")
        ctype = mimetypes.guess_type(f.name)[0] or "application/octet-stream"
        return Response(200, "OK", Headers({"Content-Type": ctype}), f.read_bytes())

    async def serve(self, host: str, port: int, stop, ready=None) -> None:
        from websockets.asyncio.server import serve

        self.loop = asyncio.get_running_loop()
        async with serve(self._serve_page, host, port, process_request=self._http,
                         max_queue=4, write_limit=1 << 20, compression=None):
            if ready:
                ready()
            while not stop:
                self._drain()
                await asyncio.sleep(0.02)
            for page in list(self.pages):  # let every page's handler end, then close
                while page.q.full():
                    page.q.get_nowait()
                page.q.put_nowait(None)
                await page.ws.close()


def bind_problem(host: str, port: int) -> str | None:
    """Why ``host:port`` cannot be listened on here (None: it can), in words: the port in
    use, or an address that is not this machine's."""
    import errno
    import socket

    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except socket.gaierror:
            return f"{host!r} is not a host name or address this machine knows"
        except OSError as exc:
            if exc.errno == errno.EADDRNOTAVAIL:
                return f"{host} is not an address of this machine"
            if exc.errno == errno.EADDRINUSE:
                return "the port is in use"
            return exc.strerror or str(exc)
    return None


def check_addresses(pairs) -> None:
    """Every (flag, HOST:PORT) can be listened on, and no two are the same (exit 2, one line
    naming the flag and why)."""
    from swarm.kernel.errors import UsageError

    seen = {}
    for flag, text in pairs:
        host, port = split_address(text, flag)
        if port in seen:
            raise UsageError(f"{flag} {text}: the same port as {seen[port]}; give each its own")
        seen[port] = flag
        why = bind_problem(host, port)
        if why is not None:
            raise UsageError(f"{flag} {text}: {why}")


def split_address(text: str, flag: str) -> tuple[str, int]:
    from swarm.kernel.errors import UsageError

    host, _, port = text.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise UsageError(f"{flag} {text!r}: expected HOST:PORT, e.g. 127.0.0.1:8080")
    return host, int(port)


def main(config, run_id, http: str, fox: str | None, stop, recording=None,
         say=print, tap=None) -> int:
    """Serve the page (and Foxglove) for ``run_id`` on the bus, or for a recording.
    ``tap(key, payload)``: told every bus message too (``swarm view --metrics``)."""
    import os

    os.nice(10)  # best effort: on a busy machine the run's own processes come first
    check_addresses([("--http", http)] + ([("--foxglove", fox)] if fox else []))
    host, port = split_address(http, "--http")
    bridge = fhost = fport = player = None
    ordered = [] if recording is None else sorted(recording.messages, key=lambda m: m.log_time)
    if fox:
        from swarm.view.foxglove_bridge import FoxgloveBridge
        from swarm.view.foxglove_player import RecordingPlayer

        fhost, fport = split_address(fox, "--foxglove")
        if recording is not None:  # the file's own channels, under Foxglove's controls
            player = RecordingPlayer(played_messages(ordered, run_id))
        bridge = FoxgloveBridge(fhost, fport, player)
    viewer = Viewer(run_id, mode="recording" if recording is not None else "live",
                    foxglove=bridge if recording is None else None)
    session = subs = None
    try:
        if recording is not None:
            for m in ordered:
                if m.topic.startswith("swarm/"):
                    viewer.feed(m.topic, m.data, m.log_time)
            viewer.status = f"recording {recording.path}"
            if player is not None:
                from swarm.view.foxglove_player import play

                for topic, _data, _t in player.messages:  # advertised before anyone asks
                    bridge.channel(topic)
                threading.Thread(target=play, args=(player, bridge, stop), daemon=True,
                                 name="foxglove-player").start()
        else:
            session, subs = listen(config, viewer, run_id, tap)
        ready = threading.Event()
        where = f"http://{host}:{port}/" + (f" and Foxglove ws://{fhost}:{fport}" if fox
                                            else "")
        asyncio.run(viewer.serve(host, port, stop, ready=lambda: (
            ready.set(), say(f"swarm view: {where} ({viewer.status})"))))
    finally:
        for s in subs or []:
            s.undeclare()
        if session is not None:
            session.close()
        if bridge is not None:
            bridge.close()
    return stop.exit_code


def played_messages(messages, run_id: str) -> list[tuple[str, bytes, int]]:
    """What Foxglove is played of a recording's ``messages`` (in time order): the run's bus
    messages of a known kind and the recorded ``/viz`` channels."""
    from logs.foxglove import LOG_TOPIC, SCENE_TOPIC
    from swarm.kernel.keys import Keys
    from swarm.kernel.messages import kind_of_key

    return [(m.topic, m.data, m.log_time) for m in messages
            if m.topic in (SCENE_TOPIC, LOG_TOPIC) or (
                m.topic.startswith(Keys(run_id).prefix + "/") and
                kind_of_key(m.topic) is not None)]


def listen(config, viewer: Viewer, run_id: str | None, tap=None):
    """Subscribe to the run's keys and liveliness (callbacks only queue, and ``tap``)."""
    import zenoh

    from swarm.kernel.bus import open_session
    from swarm.kernel.keys import Keys

    session = open_session(config)
    keys = Keys.of_runs(run_id)

    def on_sample(sample):
        viewer.feed(str(sample.key_expr), sample.payload.to_bytes())
        if tap is not None:
            tap(str(sample.key_expr), sample.payload.to_bytes())

    def on_alive(sample):
        alive = sample.kind != zenoh.SampleKind.DELETE
        viewer.feed(str(sample.key_expr), json.dumps({"alive": alive}).encode())

    subs = [session.declare_subscriber(keys.all, on_sample),
            session.liveliness().declare_subscriber(keys.tokens, on_alive, history=True)]
    return session, subs
