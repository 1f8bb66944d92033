"""A recording played to Foxglove (``swarm view FILE.mcap``): foxglove-sdk's PlaybackControl
capability, so that Foxglove's own play, pause, speed and seek drive it (as in upstream's
``ws-playback-control-mcap`` example), over the recording's own channels (every bus key with
its JSON Schema, ``/viz/scene`` and ``/viz/log``). A client that subscribes and sends nothing
else gets the recording from its start, at its own pace.
"""

from __future__ import annotations

import bisect
import threading
import time

MIN_SPEED, MAX_SPEED = 0.01, 100.0


class RecordingPlayer:
    """The playback position over ``messages`` ((topic, data, log_time), in time order);
    every method is called under ``lock`` (the server's thread and the player's)."""

    def __init__(self, messages: list[tuple[str, bytes, int]]):
        from foxglove.websocket import PlaybackStatus

        self.Status = PlaybackStatus
        self.messages = messages
        self.times = [m[2] for m in messages]
        self.lock = threading.Lock()
        self.i = 0
        self.status = PlaybackStatus.Paused
        self.speed = 1.0
        self.anchor: tuple[float, int] | None = None  # (monotonic s, log time ns) of play
        self.asked = False  # no client has driven it yet: a first subscription plays it

    def time_range(self) -> tuple[int, int]:
        return (self.times[0], self.times[-1]) if self.times else (0, 0)

    def current_time(self) -> int:
        if self.i < len(self.times):
            return self.times[self.i]
        return self.time_range()[1]

    def seek(self, t_ns: int) -> None:
        self.i = bisect.bisect_left(self.times, t_ns)
        self.anchor = None
        if self.status == self.Status.Ended:
            self.status = self.Status.Paused

    def set_speed(self, speed: float) -> None:
        self.speed = min(max(float(speed or 1.0), MIN_SPEED), MAX_SPEED)
        self.anchor = None  # the pace changes from the next message on

    def play(self) -> None:
        if self.status != self.Status.Ended:
            self.status, self.anchor = self.Status.Playing, None

    def pause(self) -> None:
        if self.status != self.Status.Ended:
            self.status = self.Status.Paused

    def due(self) -> tuple[str, bytes, int] | float | None:
        """The next message if its time has come, else the seconds until it does (None:
        not playing, or at the end, which it then says)."""
        if self.status != self.Status.Playing:
            return None
        if self.i >= len(self.messages):
            self.status = self.Status.Ended
            return None
        topic, data, t = self.messages[self.i]
        now = time.monotonic()
        if self.anchor is None:
            self.anchor = (now, t)
        wait = self.anchor[0] + (t - self.anchor[1]) / 1e9 / self.speed - now
        if wait > 0:
            return wait
        self.i += 1
        return topic, data, t

    def state(self, did_seek: bool = False, request_id=None):
        from foxglove.websocket import PlaybackState

        return PlaybackState(current_time=self.current_time(), playback_speed=self.speed,
                             status=self.status, did_seek=did_seek, request_id=request_id)


def listener_for(player: RecordingPlayer):
    """The server's listener: Foxglove's playback requests, and a first subscription."""
    from foxglove.websocket import PlaybackCommand, ServerListener

    class Listener(ServerListener):
        def on_playback_control_request(self, request):
            with player.lock:
                player.asked = True
                seek = request.seek_time is not None
                if seek:
                    player.seek(request.seek_time)
                player.set_speed(request.playback_speed)
                if request.playback_command == PlaybackCommand.Play:
                    player.play()
                elif request.playback_command == PlaybackCommand.Pause:
                    player.pause()
                return player.state(did_seek=seek, request_id=request.request_id)

        def on_subscribe(self, client, channel):
            with player.lock:
                if not player.asked and player.status == player.Status.Paused:
                    player.play()  # a plain client: the recording from its start

    return Listener()


def play(player: RecordingPlayer, bridge, stop) -> None:
    """Until ``stop``: each message at its time (scaled by the speed) to its channel, the
    playback time to the clients, and the end said once."""
    ended = False
    while not stop:
        with player.lock:
            item = player.due()
            status = player.status
        if isinstance(item, tuple):
            topic, data, t = item
            bridge.channel(topic).log(data, log_time=t)
            bridge.server.broadcast_time(t)
            continue
        if status == player.Status.Ended and not ended:
            with player.lock:
                bridge.server.broadcast_playback_state(player.state())
        ended = status == player.Status.Ended
        time.sleep(min(item, 0.05) if isinstance(item, float) else 0.02)
