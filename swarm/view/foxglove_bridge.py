"""The viewer's Foxglove side: foxglove-sdk's WebSocket server (subprotocol
``foxglove.sdk.v1``) with the channels a recording has.

- ``/viz/scene`` (foxglove.SceneUpdate) and ``/viz/log`` (foxglove.Log), protobuf with the
  schemas of foxglove-sdk's own message types, made by the recorder's own
  ``logs.foxglove.SceneDeriver`` from the same bus messages, so that Foxglove (or Lichtblick)
  shows live what it shows for a recording;
- every bus key as a JSON channel with its message kind's JSON Schema (draft-07, an object
  at the root: what Foxglove reads).
Each client has a bounded backlog in the SDK's server: a slow one loses its oldest messages.
"""

from __future__ import annotations

from logs.foxglove import CHANNELS, SceneDeriver
from swarm.kernel.messages import json_schema, kind_of_key, schema_name

BACKLOG = 1024  # messages buffered per Foxglove client


class FoxgloveBridge:
    def __init__(self, host: str, port: int, player=None):
        """``player`` (``swarm.view.foxglove_player.RecordingPlayer``): a recording, played
        under Foxglove's playback control, instead of a live run."""
        import foxglove
        from foxglove.websocket import Capability

        self._fg = foxglove
        self.context = foxglove.Context()
        playback = {}
        if player is not None:
            from swarm.view.foxglove_player import listener_for

            playback = dict(capabilities=[Capability.PlaybackControl, Capability.Time],
                            playback_time_range=player.time_range(),
                            server_listener=listener_for(player))
        self.server = foxglove.start_server(name="swarm view", host=host, port=port,
                                            context=self.context,
                                            message_backlog_size=BACKLOG, **playback)
        self.deriver = SceneDeriver()
        self.channels = {topic: self._derived(topic, cls) for topic, cls in CHANNELS.items()}

    def _derived(self, topic: str, message_type):
        """The channel of a derived topic: its message type's own schema (protobuf, the
        FileDescriptorSet foxglove-sdk gives), the deriver's encoded messages logged to it."""
        schema = message_type.get_schema()
        return self._fg.Channel(topic, message_encoding=schema.encoding, schema=schema,
                                context=self.context)

    def channel(self, topic: str):
        ch = self.channels.get(topic)
        if ch is None:
            kind = kind_of_key(topic)
            schema = None if kind is None else self._fg.Schema(
                name=schema_name(kind), encoding="jsonschema", data=json_schema(kind))
            ch = self.channels[topic] = self._fg.Channel(topic, message_encoding="json",
                                                         schema=schema, context=self.context)
        return ch

    def log(self, topic: str, data: bytes, t_ns: int) -> None:
        if kind_of_key(topic) is not None:
            self.channel(topic).log(data, log_time=t_ns)
        # a scene is built only for a client subscribed to it (the viewer runs beside the
        # swarm on the same cores)
        for d_topic, _schema, _enc, d_data in self.deriver.derive(
                topic, data, t_ns, wanted=lambda t: self.channels[t].has_sinks()):
            self.channels[d_topic].log(d_data, log_time=t_ns)

    @property
    def port(self) -> int:
        return self.server.port

    def close(self) -> None:
        self.server.stop()
