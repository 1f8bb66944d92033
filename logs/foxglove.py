"""Foxglove visualisation channels derived from the bus messages, as the recorder writes them.

Uses the schemas Foxglove publishes (``foxglove-schemas-protobuf``), protobuf-encoded:
- ``/viz/scene`` foxglove.SceneUpdate, one per fused step: every UAV (sphere) and its trail
  (line strip), the estimate (sphere) with its 2-sigma uncertainty ellipse (line loop), the true
  source (red cube) when recorded, each labelled. Frame ``map``, metres. Lines and labels are
  drawn a fixed number of pixels wide; markers are at least ``MIN_MARKER_M`` (a few pixels at
  the layout's default view, a camera 18 km above the 14 km area) and grow with the ellipse,
  translucent so that an ellipse smaller than its marker shows through when zoomed in.
- ``/viz/log`` foxglove.Log: every bus event (joins, leaves, rejections, faults).
The original bus channels are untouched; these are extra channels for the 3D and Log panels.
"""

from __future__ import annotations

import json
import math

import numpy as np
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from google.protobuf.descriptor_pb2 import FileDescriptorSet

SCENE_TOPIC = "/viz/scene"
LOG_TOPIC = "/viz/log"
FRAME = "map"
# the layout's camera (swarm/view/foxglove_layout.json): orthographic, 18 km away, fovy 45°,
# shows ~15 km over a panel's ~800 px: ~19 m a pixel. 120 m is ~6 px there.
MIN_MARKER_M = 120.0
MARKER_ALPHA = 0.6
COLORS = [(0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.58, 0.4, 0.74),
          (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.5, 0.5, 0.5), (0.74, 0.74, 0.13),
          (0.09, 0.75, 0.81)]


def file_descriptor_set(message_class) -> bytes:
    """The serialized FileDescriptorSet of a protobuf class and all it imports."""
    fds = FileDescriptorSet()
    seen: set[str] = set()

    def add(fd) -> None:
        if fd.name in seen:
            return
        seen.add(fd.name)
        for dep in fd.dependencies:
            add(dep)
        fd.CopyToProto(fds.file.add())

    add(message_class.DESCRIPTOR.file)
    return fds.SerializeToString()


def marker_size(P, cap_m: float, sigmas: float = 2.0) -> float:
    """A marker's size (m): seen at the default view, larger with a wide ``sigmas`` ellipse
    of P (a third of its smaller semi-axis, at most ``cap_m``)."""
    semi_minor = sigmas * math.sqrt(max(float(np.min(np.linalg.eigvalsh(np.asarray(P, float)))),
                                        0.0))
    return float(max(MIN_MARKER_M, min(cap_m, 0.3 * semi_minor)))


def ellipse_points(center, P, sigmas: float = 2.0, count: int = 48) -> np.ndarray:
    """Points of the ``sigmas``-sigma ellipse of covariance P around ``center``: (count, 2)."""
    vals, vecs = np.linalg.eigh(np.asarray(P, float))
    vals = np.maximum(vals, 0.0)
    t = np.linspace(0.0, 2.0 * math.pi, count, endpoint=False)
    circle = np.stack([np.cos(t), np.sin(t)], axis=1)
    return np.asarray(center, float)[None, :] + sigmas * (circle * np.sqrt(vals)[None, :]) @ vecs.T


class SceneDeriver:
    """Keeps the picture (UAV poses and trails, truth) and emits Foxglove messages."""

    def __init__(self, recorder=None):
        from foxglove_schemas_protobuf.Log_pb2 import Log
        from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

        self._Log = Log
        self._SceneUpdate = SceneUpdate
        self.trails: dict[int, list[tuple[float, float]]] = {}
        self.truth: tuple[float, float] | None = None
        if recorder is not None:
            recorder.register_schema("foxglove.SceneUpdate", "protobuf",
                                     file_descriptor_set(SceneUpdate))
            recorder.register_schema("foxglove.Log", "protobuf", file_descriptor_set(Log))

    def derive(self, topic: str, payload: bytes, t_ns: int, wanted=None):
        """The derived messages of one bus message; ``wanted(topic)`` False skips building
        one (the picture is kept up to date all the same)."""
        if topic.startswith("/viz"):
            return []
        try:
            msg = json.loads(payload)
        except (ValueError, UnicodeDecodeError):
            return []
        if not isinstance(msg, dict):
            return []
        try:
            if topic.endswith("/rss"):
                self._on_rss(msg)
            elif topic.endswith("/truth"):
                src = msg.get("source")
                self.truth = (float(src[0]), float(src[1]))
            elif topic.endswith("/fusion/estimate"):
                if wanted is None or wanted(SCENE_TOPIC):
                    return [(SCENE_TOPIC, "foxglove.SceneUpdate", "protobuf",
                             self.scene(msg, t_ns))]
            elif topic.endswith("/event"):
                if wanted is None or wanted(LOG_TOPIC):
                    return [(LOG_TOPIC, "foxglove.Log", "protobuf", self.log(msg, t_ns))]
        except (KeyError, TypeError, ValueError, IndexError):
            return []  # malformed input is the gate's business; the picture just skips it
        return []

    def _on_rss(self, msg) -> None:
        j = int(msg["uav_id"])
        x, y = (float(v) for v in msg["position"])
        if math.isfinite(x) and math.isfinite(y):
            self.trails.setdefault(j, []).append((x, y))

    @staticmethod
    def _stamp(obj, t_ns: int) -> None:
        obj.timestamp.seconds = t_ns // 1_000_000_000
        obj.timestamp.nanos = t_ns % 1_000_000_000

    def scene(self, est: dict, t_ns: int) -> bytes:
        up = self._SceneUpdate()
        P = np.asarray(est["P"], float).reshape(2, 2)  # flat rows, or nested (older files)
        uav_size = marker_size(P, 150.0)  # (once, not per UAV: 1000 eigvalsh a scene at N = 1000)
        for j, trail in sorted(self.trails.items()):
            r, g, b = COLORS[(j - 1) % len(COLORS)]
            e = up.entities.add()
            e.frame_id = FRAME
            e.id = f"uav-{j}"
            self._stamp(e, t_ns)
            s = e.spheres.add()
            s.pose.position.x, s.pose.position.y = trail[-1]
            s.pose.orientation.w = 1.0
            s.size.x = s.size.y = s.size.z = uav_size
            s.color.r, s.color.g, s.color.b, s.color.a = r, g, b, MARKER_ALPHA
            ln = e.lines.add()
            ln.type = LinePrimitive.LINE_STRIP
            ln.thickness = 2.0  # pixels
            ln.scale_invariant = True
            ln.pose.orientation.w = 1.0
            ln.color.r, ln.color.g, ln.color.b, ln.color.a = r, g, b, 0.8
            for x, y in trail:
                p = ln.points.add()
                p.x, p.y = x, y
            self._label(e, trail[-1], f"UAV {j}")
        center = [float(v) for v in est["estimate"]]
        e = up.entities.add()
        e.frame_id = FRAME
        e.id = "estimate"
        self._stamp(e, t_ns)
        s = e.spheres.add()
        s.pose.position.x, s.pose.position.y = center
        s.pose.orientation.w = 1.0
        s.size.x = s.size.y = s.size.z = marker_size(P, 160.0)
        s.color.r, s.color.g, s.color.b, s.color.a = 0.1, 0.1, 0.1, MARKER_ALPHA
        self._label(e, center, "estimate")
        ln = e.lines.add()
        ln.type = LinePrimitive.LINE_LOOP
        ln.thickness = 3.0  # pixels
        ln.scale_invariant = True
        ln.pose.orientation.w = 1.0
        ln.color.r, ln.color.g, ln.color.b, ln.color.a = 0.2, 0.2, 0.2, 1.0
        for x, y in ellipse_points(center, P):
            p = ln.points.add()
            p.x, p.y = float(x), float(y)
        e.metadata.add(key="step", value=str(est.get("step")))
        if self.truth is not None:
            e = up.entities.add()
            e.frame_id = FRAME
            e.id = "source"
            self._stamp(e, t_ns)
            c = e.cubes.add()
            c.pose.position.x, c.pose.position.y = self.truth
            c.pose.orientation.w = 1.0
            c.size.x = c.size.y = c.size.z = marker_size(P, 200.0)
            c.color.r, c.color.a = 1.0, MARKER_ALPHA
            self._label(e, self.truth, "source")
        return up.SerializeToString()

    @staticmethod
    def _label(entity, xy, text: str) -> None:
        """A name beside a marker, a fixed 14 px high at any zoom, facing the camera."""
        t = entity.texts.add()
        t.pose.position.x, t.pose.position.y = xy
        t.pose.position.z = 200.0
        t.pose.orientation.w = 1.0
        t.billboard = True
        t.font_size = 14.0
        t.scale_invariant = True
        t.color.r = t.color.g = t.color.b = t.color.a = 1.0
        t.text = text

    def log(self, ev: dict, t_ns: int) -> bytes:
        lg = self._Log()
        self._stamp(lg, t_ns)
        kind = str(ev.get("kind", ""))
        lg.level = 3 if kind in ("reject", "fault", "clip", "late", "leave") else 2  # WARNING/INFO
        lg.message = f"[{kind}] {ev.get('text', '')}"
        lg.name = str(ev.get("sender", ""))
        return lg.SerializeToString()
