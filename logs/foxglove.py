"""Foxglove visualisation channels derived from the bus messages, as the recorder writes them.

Uses Foxglove's own message types (foxglove-sdk's ``foxglove.messages``), protobuf-encoded,
each channel's schema the FileDescriptorSet the SDK gives (``get_schema``):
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

import msgspec
import numpy as np
from foxglove.messages import (Color, CubePrimitive, KeyValuePair, LinePrimitive,
                               LinePrimitiveLineType, Log, LogLevel, Point3, Pose, Quaternion,
                               SceneEntity, SceneUpdate, SpherePrimitive, TextPrimitive,
                               Timestamp, Vector3)

SCENE_TOPIC = "/viz/scene"
LOG_TOPIC = "/viz/log"
CHANNELS = {SCENE_TOPIC: SceneUpdate, LOG_TOPIC: Log}  # each derived topic's message type
FRAME = "map"
# the layout's camera (swarm/view/foxglove_layout.json): orthographic, 18 km away, fovy 45°,
# shows ~15 km over a panel's ~800 px: ~19 m a pixel. 120 m is ~6 px there.
MIN_MARKER_M = 120.0
MARKER_ALPHA = 0.6
COLORS = [(0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.58, 0.4, 0.74),
          (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.5, 0.5, 0.5), (0.74, 0.74, 0.13),
          (0.09, 0.75, 0.81)]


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


def register(recorder) -> None:
    """Register the derived channels' schemas (protobuf, a FileDescriptorSet each) with a
    ``logs.mcap_writer.McapRecorder``."""
    for cls in CHANNELS.values():
        schema = cls.get_schema()
        recorder.register_schema(schema.name, schema.encoding, schema.data)


def stamp(t_ns: int) -> Timestamp:
    """A log time (ns) as a Foxglove timestamp."""
    return Timestamp(t_ns // 1_000_000_000, t_ns % 1_000_000_000)


def pose(xy=None, z: float = 0.0) -> Pose:
    """An unrotated pose, at ``xy`` (and height ``z``) when given, else at the origin."""
    at = None
    if xy is not None:
        x, y = xy
        at = Vector3(x=float(x), y=float(y), z=z)
    return Pose(position=at, orientation=Quaternion(w=1.0))


def cube(size: float) -> Vector3:
    """The size of a marker as wide as it is long and high."""
    return Vector3(x=size, y=size, z=size)


def line(kind, points, thickness: float, color: Color) -> LinePrimitive:
    """A line through ``points`` ((x, y) pairs, or Point3), ``thickness`` pixels wide at any
    zoom."""
    return LinePrimitive(type=kind, pose=pose(), thickness=thickness, scale_invariant=True,
                         points=[p if isinstance(p, Point3) else Point3(x=float(p[0]),
                                                                          y=float(p[1]))
                                 for p in points], color=color)


def label(xy, text: str) -> TextPrimitive:
    """A name beside a marker, a fixed 14 px high at any zoom, facing the camera."""
    return TextPrimitive(pose=pose(xy, z=200.0), billboard=True, font_size=14.0,
                         scale_invariant=True, color=Color(r=1.0, g=1.0, b=1.0, a=1.0),
                         text=text)


def entity(eid: str, t_ns: int, **primitives) -> SceneEntity:
    """An entity of the ``map`` frame, stamped ``t_ns``, made of ``primitives``."""
    return SceneEntity(timestamp=stamp(t_ns), frame_id=FRAME, id=eid, **primitives)


DRAWN = ("/rss", "/truth", "/fusion/estimate", "/event")  # the keys the picture is made of


class _Where(msgspec.Struct):
    """What the picture takes of a sample (decoded alone: a sample is most of the bus)."""

    uav_id: int
    position: tuple[float, float]


_rss_decoder = msgspec.json.Decoder(_Where)


class UavLook:
    """How a scene draws a UAV: a sphere where it is, its trail, its name; the parts every
    UAV shares (the marker's size, the time, the colours, the trail's pose) made once a
    scene, not once a UAV (a thousand UAVs a scene: 16 ms, most of it making objects)."""

    SPHERES = [Color(r=r, g=g, b=b, a=MARKER_ALPHA) for r, g, b in COLORS]
    TRAILS = [Color(r=r, g=g, b=b, a=0.8) for r, g, b in COLORS]

    def __init__(self, size: float, t_ns: int):
        self.size, self.t_ns, self.still = cube(size), stamp(t_ns), pose()

    def entity(self, j: int, at, points: list) -> SceneEntity:
        """UAV ``j`` at ``at``, its trail through ``points`` (Point3)."""
        c = (j - 1) % len(COLORS)
        sphere = SpherePrimitive(pose=pose(at), size=self.size, color=self.SPHERES[c])
        trail = LinePrimitive(type=LinePrimitiveLineType.LineStrip, pose=self.still,
                              thickness=2.0, scale_invariant=True, points=points,
                              color=self.TRAILS[c])
        return SceneEntity(timestamp=self.t_ns, frame_id=FRAME, id=f"uav-{j}",
                           spheres=[sphere], lines=[trail], texts=[label(at, f"UAV {j}")])


class SceneDeriver:
    """Keeps the picture (UAV poses and trails, truth) and emits Foxglove messages."""

    def __init__(self, recorder=None):
        self.trails: dict[int, list[tuple[float, float]]] = {}
        self.points: dict[int, list[Point3]] = {}  # the same trails, made once for the scenes
        self.truth: tuple[float, float] | None = None
        if recorder is not None:
            register(recorder)

    def derive(self, topic: str, payload: bytes, t_ns: int, wanted=None):
        """The derived messages of one bus message; ``wanted(topic)`` False skips building
        one (the picture is kept up to date all the same)."""
        if topic.startswith("/viz") or not topic.endswith(DRAWN):
            return []  # (the waypoints and ticks, a thousand a step at N = 1000: not decoded)
        if topic.endswith("/rss"):
            self._on_rss(payload)
            return []
        try:
            msg = json.loads(payload)
        except (ValueError, UnicodeDecodeError):
            return []
        if not isinstance(msg, dict):
            return []
        try:
            if topic.endswith("/truth"):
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

    def _on_rss(self, payload: bytes) -> None:
        try:
            m = _rss_decoder.decode(payload)
        except (msgspec.ValidationError, msgspec.DecodeError):
            return  # malformed input is the gate's business; the picture just skips it
        x, y = m.position
        if math.isfinite(x) and math.isfinite(y):
            self.trails.setdefault(m.uav_id, []).append((x, y))
            self.points.setdefault(m.uav_id, []).append(Point3(x=float(x), y=float(y)))

    def scene(self, est: dict, t_ns: int) -> bytes:
        """The encoded SceneUpdate of an estimate: the UAVs, the estimate, the source."""
        P = np.asarray(est["P"], float).reshape(2, 2)  # flat rows, or nested (older files)
        uav_size = marker_size(P, 150.0)  # (once, not per UAV: 1000 eigvalsh a scene at N = 1000)
        look = UavLook(uav_size, t_ns)  # (what every UAV's entity shares, made once)
        entities = [look.entity(j, trail[-1], self.points[j])
                    for j, trail in sorted(self.trails.items())]
        entities.append(self._estimate(est, P, t_ns))
        if self.truth is not None:
            entities.append(self._source(P, t_ns))
        return SceneUpdate(entities=entities).encode()


    @staticmethod
    def _estimate(est: dict, P, t_ns: int) -> SceneEntity:
        """The estimate: a sphere, its 2-sigma ellipse, its name, its step."""
        center = [float(v) for v in est["estimate"]]
        sphere = SpherePrimitive(pose=pose(center), size=cube(marker_size(P, 160.0)),
                                 color=Color(r=0.1, g=0.1, b=0.1, a=MARKER_ALPHA))
        ellipse = line(LinePrimitiveLineType.LineLoop, ellipse_points(center, P), 3.0,
                       Color(r=0.2, g=0.2, b=0.2, a=1.0))
        return entity("estimate", t_ns, spheres=[sphere], lines=[ellipse],
                      texts=[label(center, "estimate")],
                      metadata=[KeyValuePair(key="step", value=str(est.get("step")))])

    def _source(self, P, t_ns: int) -> SceneEntity:
        """The true source: a red cube, its name."""
        box = CubePrimitive(pose=pose(self.truth), size=cube(marker_size(P, 200.0)),
                            color=Color(r=1.0, a=MARKER_ALPHA))
        return entity("source", t_ns, cubes=[box], texts=[label(self.truth, "source")])

    @staticmethod
    def log(ev: dict, t_ns: int) -> bytes:
        """The encoded Log of a bus event: a warning for what went wrong, else info."""
        kind = str(ev.get("kind", ""))
        level = LogLevel.Warning if kind in ("reject", "fault", "clip", "late", "leave") \
            else LogLevel.Info
        return Log(timestamp=stamp(t_ns), level=level, message=f"[{kind}] {ev.get('text', '')}",
                   name=str(ev.get("sender", ""))).encode()
