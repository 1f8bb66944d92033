"""A run as a ROS 2 bag: ``swarm export REC --format rosbag2 --out DIR``.

The bag is what ``ros2 bag record -s mcap`` writes: a folder with ``metadata.yaml`` (rosbag2
format version 8, which Humble and every later distribution read) and one MCAP file, every
message CDR-encoded, every schema its complete ``ros2msg`` definition (the type's .msg text,
then each type it uses after a line of 80 ``=`` and ``MSG: pkg/Type``), so Foxglove and
``rosbags`` decode it without a ROS installation. The messages are the run's ``History`` (the
rows of the tables), in recording order, each at its recorded log time, its header stamped with
the sender's clock (``t_wall``).

| topic | type | one per |
|---|---|---|
| /swarm/<run>/uav_<id>/rss | swarm_msgs/msg/RssSample | RSS sample |
| /swarm/<run>/uav_<id>/pose | geometry_msgs/msg/PoseStamped | RSS sample (its position, yaw = heading) |
| /swarm/<run>/uav_<id>/waypoint | geometry_msgs/msg/PoseStamped | waypoint |
| /swarm/<run>/uav_<id>/tick | swarm_msgs/msg/Tick | tick (a step closed, no waypoint) |
| /swarm/<run>/fusion/estimate | geometry_msgs/msg/PoseWithCovarianceStamped | estimate |
| /swarm/<run>/scene | visualization_msgs/msg/MarkerArray | estimate |
| /swarm/<run>/events | swarm_msgs/msg/Event | event |
| /swarm/<run>/truth | geometry_msgs/msg/PointStamped | truth message |

Frame ``map``: ENU metres, the recording's own. ``<run>`` is the run id as a ROS name token
(``ros_name``); the bag's ``custom_data`` keeps the run id itself. Controls and liveliness have
no ROS type and stay out (the tables have them; ``Bag.left`` counts what stayed out).
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from logs.foxglove import COLORS, FRAME, MARKER_ALPHA, ellipse_points, marker_size
from swarm.kernel.errors import UsageError

BAG_VERSION = 8  # offered_qos_profiles a YAML string: Humble's reader takes it, Jazzy's too
SEPARATOR = "=" * 80
LINE_M = 50.0  # a line's width: a few pixels at the layout's default view (~19 m a pixel)
TEXT_M = 250.0  # a label's height

RSS_SAMPLE = """\
# One RSS sample of a UAV, with the pose it was taken at (bus key swarm/<run>/uav/<id>/rss).
std_msgs/Header header  # stamp: the UAV's clock when it sent it; frame_id: map (ENU, m)
int32 uav_id
int32 step
int64 seq  # the UAV's sequence number, over everything it sends
float64 x  # m east
float64 y  # m north
float64 heading  # rad, counter-clockwise from east
float64 rss_db
string sender  # uav/<id>
int64 term  # the fusion leader's term whose waypoint it flew (0: a single fusion)
"""

EVENT = """\
# A join, leave, rejection, fault... of the run (bus key swarm/<run>/event).
std_msgs/Header header  # stamp: the sender's clock when it sent it
string sender  # fusion, launcher, recorder, uav/<id>, ...
string kind  # join, leave, reject, fault, heal, bye, ...
string text  # for people
string detail  # for programs: a JSON object
int32 step
int64 seq  # the sender's sequence number
"""

TICK = """\
# The fusion's word to a UAV that a step closed, when no waypoint says it (bus key
# swarm/<run>/uav/<id>/tick): not fused there, a new member, the mission's end.
std_msgs/Header header  # stamp: the fusion's clock when it sent it
int32 uav_id
int32 step  # the step closed
int64 seq  # the fusion's sequence number
string sender  # fusion
int64 term  # the fusion leader's term (0: a single fusion)
int64 fused_seq  # the seq of this UAV's sample fused at that step (0: none)
bool commanded  # a waypoint for the next step was sent too: the UAV waits for it
int32 mission_steps
int32 since  # the UAV gets a word (tick or waypoint) at every close from this step on
float64 t0_wall  # real-time mode: the wall time of step 0 (s; 0: lockstep)
"""

CUSTOM = {"swarm_msgs/msg/RssSample": RSS_SAMPLE, "swarm_msgs/msg/Event": EVENT,
          "swarm_msgs/msg/Tick": TICK}


def ros_name(run_id: str) -> str:
    """A run id as one token of a ROS name: letters, digits and single underscores, not
    starting with a digit nor ending with '_' (``t-rb.2`` -> ``t_rb_2``, ``7x`` -> ``run_7x``)."""
    token = re.sub(r"_+", "_", re.sub(r"[^A-Za-z0-9_]", "_", run_id)).rstrip("_")
    return f"run_{token}" if not token or token[0].isdigit() else token


def typestore():
    """Humble's standard types (their wire format is Jazzy's too) plus ``CUSTOM``."""
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg

    ts = get_typestore(Stores.ROS2_HUMBLE)
    for name, text in CUSTOM.items():
        ts.register(get_types_from_msg(text, name))
    return ts


def definition(ts, msgtype: str) -> str:
    """The complete ``ros2msg`` definition of ``msgtype`` as ros2 bag writes it: its text,
    then each type it uses under ``MSG: pkg/Type``, named as its fields name it (rosbag2's
    LocalMessageDefinitionSource does so, and Foxglove's parser matches a field's type to
    these names exactly: ``MSG: std_msgs/msg/Header`` for ``std_msgs/Header header`` does not
    decode); a custom type's own text, with its comments."""
    text, _ = ts.generate_msgdef(msgtype, ros_version=2)
    if msgtype in CUSTOM:
        deps = text.partition(SEPARATOR)
        text = CUSTOM[msgtype] + (deps[1] + deps[2] if deps[1] else "")
    return text


@dataclass
class Bag:
    """What was written: the bag's folder, messages per topic (in first-written order)."""

    path: Path
    topics: dict[str, int] = field(default_factory=dict)
    types: dict[str, str] = field(default_factory=dict)
    left: dict[str, int] = field(default_factory=dict)  # kind -> entries with no ROS type

    @property
    def messages(self) -> int:
        return sum(self.topics.values())


class Converter:
    """Turns a run's history entries into ROS messages; keeps the picture the scene needs
    (each UAV's last position, the truth), as ``logs.foxglove.SceneDeriver`` does."""

    def __init__(self, ts, run_id: str):
        self.ts = ts
        self.T = ts.types
        self.prefix = f"/swarm/{ros_name(run_id)}"
        self.uavs: dict[int, tuple[float, float]] = {}
        self.truth: tuple[float, float] | None = None

    def convert(self, e) -> list[tuple[str, str, object]]:
        """(topic, ROS type, message) for one history entry; [] for a kind without one."""
        m = e.msg
        if e.kind == "rss":
            self.uavs[m.uav_id] = (float(m.position[0]), float(m.position[1]))
            uav = f"{self.prefix}/uav_{m.uav_id}"
            return [(f"{uav}/rss", "swarm_msgs/msg/RssSample", self.rss(m)),
                    (f"{uav}/pose", "geometry_msgs/msg/PoseStamped",
                     self.pose(m.t_wall, m.position, m.heading))]
        if e.kind == "waypoint":
            return [(f"{self.prefix}/uav_{m.uav_id}/waypoint", "geometry_msgs/msg/PoseStamped",
                     self.pose(m.t_wall, m.waypoint, m.heading))]
        if e.kind == "tick":
            return [(f"{self.prefix}/uav_{m.uav_id}/tick", "swarm_msgs/msg/Tick", self.tick(m))]
        if e.kind == "estimate":
            return [(f"{self.prefix}/fusion/estimate",
                     "geometry_msgs/msg/PoseWithCovarianceStamped", self.estimate(m)),
                    (f"{self.prefix}/scene", "visualization_msgs/msg/MarkerArray",
                     self.scene(m))]
        if e.kind == "event":
            return [(f"{self.prefix}/events", "swarm_msgs/msg/Event", self.event(m))]
        if e.kind == "truth":
            self.truth = (float(m.source[0]), float(m.source[1]))
            point = self.T["geometry_msgs/msg/PointStamped"]
            return [(f"{self.prefix}/truth", "geometry_msgs/msg/PointStamped",
                     point(header=self.header(m.t_wall), point=self.point(m.source)))]
        return []

    # -- the parts ------------------------------------------------------------------------
    def header(self, t_wall: float):
        """A header stamped ``t_wall`` (s): the nanoseconds the tables' ``t_wall`` holds."""
        sec, nanosec = divmod(int(t_wall * 1e9), 1_000_000_000)
        return self.T["std_msgs/msg/Header"](
            stamp=self.T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
            frame_id=FRAME)

    def point(self, xy, z: float = 0.0):
        return self.T["geometry_msgs/msg/Point"](x=float(xy[0]), y=float(xy[1]), z=z)

    def pose_at(self, xy, yaw: float = 0.0, z: float = 0.0):
        """A pose at ``xy`` turned ``yaw`` rad about the vertical."""
        q = self.T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2),
                                                   w=math.cos(yaw / 2))
        return self.T["geometry_msgs/msg/Pose"](position=self.point(xy, z), orientation=q)

    def pose(self, t_wall: float, xy, heading: float):
        return self.T["geometry_msgs/msg/PoseStamped"](header=self.header(t_wall),
                                                       pose=self.pose_at(xy, heading))

    def rss(self, m):
        return self.T["swarm_msgs/msg/RssSample"](
            header=self.header(m.t_wall), uav_id=m.uav_id, step=m.step, seq=m.seq,
            x=float(m.position[0]), y=float(m.position[1]), heading=float(m.heading),
            rss_db=float(m.rss_db), sender=m.sender, term=m.term)

    def tick(self, m):
        return self.T["swarm_msgs/msg/Tick"](
            header=self.header(m.t_wall), uav_id=m.uav_id, step=m.step, seq=m.seq,
            sender=m.sender, term=m.term, fused_seq=m.fused_seq, commanded=m.commanded,
            mission_steps=m.mission_steps, since=m.since, t0_wall=float(m.t0_wall))

    def event(self, m):
        return self.T["swarm_msgs/msg/Event"](
            header=self.header(m.t_wall), sender=m.sender, kind=m.kind, text=m.text,
            detail=json.dumps(m.detail, sort_keys=True), step=m.step, seq=m.seq)

    def estimate(self, m):
        """x, y and the 2x2 P exactly as recorded; P at [0, 1, 6, 7] of the 6x6 row-major
        covariance (x, y, z, roll, pitch, yaw), the rest 0."""
        cov = np.zeros(36)
        cov[[0, 1, 6, 7]] = m.P_flat
        with_cov = self.T["geometry_msgs/msg/PoseWithCovariance"](
            pose=self.pose_at(m.estimate), covariance=cov)
        return self.T["geometry_msgs/msg/PoseWithCovarianceStamped"](
            header=self.header(m.t_wall), pose=with_cov)

    def scene(self, m):
        """Markers of one estimate (each replaces the last: DELETEALL first): every UAV at
        its last sampled position, the estimate with its 2-sigma ellipse, the true source."""
        header = self.header(m.t_wall)
        P = m.P
        mk = MarkerMaker(self.ts, header)
        markers = [mk.delete_all()]
        uav_m = marker_size(P, 150.0)
        for j, xy in sorted(self.uavs.items()):
            rgba = (*COLORS[(j - 1) % len(COLORS)], MARKER_ALPHA)
            markers += [mk.shape("uav", j, "SPHERE", self.pose_at(xy), uav_m, rgba),
                        mk.label("uav_label", j, self.pose_at(xy, z=200.0), f"UAV {j}")]
        center = self.pose_at(m.estimate)
        ring = [self.point(p) for p in ellipse_points(m.estimate, P)]
        markers += [mk.shape("estimate", 0, "SPHERE", center, marker_size(P, 160.0),
                             (0.1, 0.1, 0.1, MARKER_ALPHA)),
                    mk.line("estimate", 1, ring + ring[:1], (0.2, 0.2, 0.2, 1.0)),
                    mk.label("estimate", 2, self.pose_at(m.estimate, z=200.0),
                             f"estimate (step {m.step})")]
        if self.truth is not None:
            markers += [mk.shape("source", 0, "CUBE", self.pose_at(self.truth),
                                 marker_size(P, 200.0), (1.0, 0.0, 0.0, MARKER_ALPHA)),
                        mk.label("source", 1, self.pose_at(self.truth, z=200.0), "source")]
        return self.T["visualization_msgs/msg/MarkerArray"](markers=markers)


class MarkerMaker:
    """visualization_msgs/Marker of one scene (one header), every field set."""

    def __init__(self, ts, header):
        self.T = ts.types
        self.M = ts.types["visualization_msgs/msg/Marker"]
        self.header = header

    def _marker(self, ns: str, ident: int, kind: str, action: int, pose, scale, rgba,
                points=(), text: str = ""):
        T = self.T
        return self.M(
            header=self.header, ns=ns, id=ident, type=getattr(self.M, kind), action=action,
            pose=pose, scale=T["geometry_msgs/msg/Vector3"](x=scale[0], y=scale[1], z=scale[2]),
            color=T["std_msgs/msg/ColorRGBA"](r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3]),
            lifetime=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),
            frame_locked=False, points=list(points), colors=[], texture_resource="",
            texture=T["sensor_msgs/msg/CompressedImage"](
                header=self.header, format="", data=np.zeros(0, np.uint8)),
            uv_coordinates=[], text=text, mesh_resource="",
            mesh_file=T["visualization_msgs/msg/MeshFile"](filename="",
                                                          data=np.zeros(0, np.uint8)),
            mesh_use_embedded_materials=False)

    def _origin(self):
        T = self.T
        return T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))

    def delete_all(self):
        return self._marker("", 0, "ARROW", self.M.DELETEALL, self._origin(),
                            (1.0, 1.0, 1.0), (0.0, 0.0, 0.0, 0.0))

    def shape(self, ns: str, ident: int, kind: str, pose, size: float, rgba):
        return self._marker(ns, ident, kind, self.M.ADD, pose, (size, size, size), rgba)

    def line(self, ns: str, ident: int, points, rgba):
        return self._marker(ns, ident, "LINE_STRIP", self.M.ADD, self._origin(),
                            (LINE_M, 0.0, 0.0), rgba, points=points)

    def label(self, ns: str, ident: int, pose, text: str):
        return self._marker(ns, ident, "TEXT_VIEW_FACING", self.M.ADD, pose,
                            (0.0, 0.0, TEXT_M), (1.0, 1.0, 1.0, 1.0), text=text)


# -- writing ---------------------------------------------------------------------------------
BAG_FILES = re.compile(r"(metadata\.yaml|[^/]+\.mcap)$")


def check_target(out: Path, overwrite: bool) -> None:
    """--out DIR: new, or an empty folder; an existing bag only with ``overwrite``; a folder
    with anything but a bag's files never (a replaced bag's folder is removed whole)."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out} exists and is not a folder: refusing to write a bag there")
    held = sorted(p.name for p in out.iterdir()) if out.is_dir() else []
    if not held:
        return
    if not overwrite:
        raise UsageError(f"{out} exists and is not empty: refusing to overwrite it "
                         "(--overwrite replaces a bag there)")
    strangers = [n for n in held if not BAG_FILES.match(n) or (out / n).is_dir()]
    if strangers:
        raise UsageError(f"{out} holds {strangers[0]!r}, not a bag's file: refusing to "
                         "replace the folder (choose another --out)")


def write_bag(history, out: Path, overwrite: bool = False, custom: dict | None = None) -> Bag:
    """The run of ``history`` as a bag in folder ``out``: written in a temporary folder
    beside it and moved into place whole, so ``out`` is a finished bag or untouched."""
    out = Path(out)
    check_target(out, overwrite)
    staging = out.parent / f".{out.name}.{os.getpid()}.tmp"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    try:
        bag = write_into(history, staging / out.name, custom or {})
        put_in_place(staging / out.name, out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    bag.path = out
    return bag


def write_into(history, path: Path, custom: dict) -> Bag:
    """Write the bag at ``path`` (a folder that must not exist yet)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = typestore()
    conv = Converter(ts, history.run_id)
    bag = Bag(path)
    connections = {}
    with Writer(path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP) as writer:
        writer.set_custom_data("swarm.run_id", history.run_id)
        writer.set_custom_data("swarm.topic_prefix", conv.prefix)
        for key, value in custom.items():
            writer.set_custom_data(key, str(value))
        for e in history.entries:  # already in recording (log time) order
            converted = conv.convert(e)
            if not converted:
                bag.left[e.kind] = bag.left.get(e.kind, 0) + 1
            for topic, msgtype, msg in converted:
                if topic not in connections:
                    connections[topic] = writer.add_connection(
                        topic, msgtype, msgdef=definition(ts, msgtype),
                        rihs01=ts.hash_rihs01(msgtype))
                    bag.types[topic] = msgtype
                    bag.topics[topic] = 0
                writer.write(connections[topic], e.log_time, ts.serialize_cdr(msg, msgtype))
                bag.topics[topic] += 1
    return bag


def put_in_place(new: Path, out: Path) -> None:
    """Move the finished bag ``new`` to ``out``; a bag already there (checked by
    ``check_target``) goes only once the new one is in place."""
    old = None
    if out.is_dir():
        old = out.parent / f".{out.name}.{os.getpid()}.old"
        shutil.rmtree(old, ignore_errors=True)
        out.rename(old)
    try:
        new.rename(out)
    except OSError:
        if old is not None:
            old.rename(out)  # the bag that was there stays
        raise
    if old is not None:
        shutil.rmtree(old)
