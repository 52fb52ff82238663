"""ROS bags in and out, through ``rosbags`` (pure Python; the optional extra ``mars_gym[ros]``):
ROS 1 bags and rosbag2 folders read, rosbag2 written, with no ROS installed (docs/replay.md).

Read (``read_bag``): the scan topic's ``sensor_msgs/LaserScan`` (``angle_min``,
``angle_increment``, ``range_min`` and ``range_max`` honoured; inf, NaN and readings outside
[range_min, range_max) are no-returns) and the odometry topic's ``nav_msgs/Odometry``, matched to
each scan by time (linear between the two odometry messages around it); a ground-truth topic of
``nav_msgs/Odometry`` likewise where one is given. Written (``write_bag``): ``/scan`` in the
robot's frame (``base_link``), ``/odom`` with the odometry the robot believed, ``/tf``
odom -> base_link, ``/ground_truth`` (the true pose, in ``odom``'s frame, which the start shares),
and ``/map``, the final fused map as ``nav_msgs/OccupancyGrid``.
"""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path

import numpy as np

from .knowledge import FREE, OCCUPIED
from .recording import Recording

__all__ = ["read_bag", "write_bag", "is_bag", "typestore", "RosbagsMissing"]


class RosbagsMissing(RuntimeError):
    """Bags need ``rosbags``, an optional extra."""


def typestore():
    """The ROS 2 message types ``rosbags`` knows, or ``RosbagsMissing`` where it is not installed."""
    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError as exc:
        raise RosbagsMissing("ROS bags need rosbags: pip install rosbags (or mars_gym[ros])") from exc
    return get_typestore(Stores.ROS2_HUMBLE)


def is_bag(path: str | os.PathLike) -> bool:
    """A ROS 1 bag (``.bag``) or a rosbag2 folder (with its ``metadata.yaml``)."""
    path = Path(path)
    return path.suffix == ".bag" or (path.is_dir() and (path / "metadata.yaml").is_file())


def _stamp(header) -> float:
    return header.stamp.sec + 1e-9 * header.stamp.nanosec


def _yaw(q) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _poses_at(times: np.ndarray, stamps: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Poses (x, y, theta) at ``times``, linear between the stamped ones (headings unwrapped)."""
    order = np.argsort(stamps, kind="stable")
    stamps, poses = stamps[order], poses[order]
    theta = np.unwrap(poses[:, 2])
    out = np.stack([np.interp(times, stamps, poses[:, 0]), np.interp(times, stamps, poses[:, 1]),
                    np.interp(times, stamps, theta)], axis=1)
    out[:, 2] = np.arctan2(np.sin(out[:, 2]), np.cos(out[:, 2]))
    return out


def read_bag(path: str | os.PathLike, scan_topic: str = "/scan", odom_topic: str = "/odom",
             truth_topic: str | None = None, max_range: float | None = None) -> Recording:
    """A ROS 1 bag's or a rosbag2 folder's scans with the odometry (and truth) at each."""
    store = typestore()
    from rosbags.highlevel import AnyReader

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no ROS bag at {path}")
    scans, times, layout = [], [], None
    odom: dict[str, list] = {odom_topic: [], **({truth_topic: []} if truth_topic else {})}
    r_max = None
    with AnyReader([path], default_typestore=store) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        for topic, kind in ((scan_topic, "LaserScan"), (odom_topic, "Odometry")) + (
                ((truth_topic, "Odometry"),) if truth_topic else ()):
            if topic not in topics:
                raise ValueError(f"{path}: no topic {topic!r} (its topics: {sorted(topics)})")
            if not topics[topic].endswith(kind):
                raise ValueError(f"{path}: topic {topic!r} holds {topics[topic]}, not {kind}")
        wanted = [c for c in reader.connections if c.topic in (scan_topic, *odom)]
        for connection, timestamp, raw in reader.messages(connections=wanted):
            try:
                msg = reader.deserialize(raw, connection.msgtype)
            except Exception as exc:  # noqa: BLE001 - a message that cannot be read is named
                raise ValueError(f"{path}: topic {connection.topic!r} at t={timestamp * 1e-9:.3f}: "
                                 f"cannot read its message ({exc})") from None
            if connection.topic == scan_topic:
                key = (round(msg.angle_min, 9), round(msg.angle_increment, 12), len(msg.ranges))
                if layout is None:
                    layout = key
                elif key != layout:
                    raise ValueError(f"{path}: topic {scan_topic!r} at t={_stamp(msg.header):.3f}: its beams "
                                     f"{key} differ from the first scan's {layout}")
                ranges = np.asarray(msg.ranges, dtype=np.float64)
                limit = max_range if max_range is not None else float(msg.range_max)
                r_max = limit if r_max is None else max(r_max, limit)
                ok = np.isfinite(ranges) & (ranges >= msg.range_min) & (ranges < limit)
                scans.append(np.where(ok, ranges, np.inf))
                times.append(_stamp(msg.header))
            else:
                p = msg.pose.pose
                odom[connection.topic].append((_stamp(msg.header), p.position.x, p.position.y, _yaw(p.orientation)))
    if not scans:
        raise ValueError(f"{path}: no scan on {scan_topic!r}")
    if not odom[odom_topic]:
        raise ValueError(f"{path}: no odometry on {odom_topic!r}")
    t = np.array(times)
    angles = layout[0] + layout[1] * np.arange(layout[2])
    poses = {}
    for topic, rows in odom.items():
        a = np.array(rows)
        poses[topic] = _poses_at(t, a[:, 0], a[:, 1:])
    return Recording(t, np.array(scans), angles, float(r_max), poses[odom_topic],
                     poses[truth_topic] if truth_topic else None, str(path))


def _quaternion(store, theta: float):
    q = store.types["geometry_msgs/msg/Quaternion"]
    return q(x=0.0, y=0.0, z=math.sin(theta / 2.0), w=math.cos(theta / 2.0))


def write_bag(recording: Recording, path: str | os.PathLike, grid: np.ndarray | None = None,
              resolution: float | None = None, origin: tuple[float, float] = (0.0, 0.0)) -> Path:
    """Write the recording as a rosbag2 folder (sqlite3), replacing none: ``/scan``, ``/odom``,
    ``/tf``, ``/ground_truth`` (where the truth is known) and, with ``grid``, ``/map`` (G's
    values, ``resolution`` m per cell, ``origin`` the lower-left corner) at the last scan's time."""
    store = typestore()
    from rosbags.rosbag2 import Writer

    path = Path(path)
    if path.exists():
        raise ValueError(f"{path} exists: a bag is written to a new folder")
    t = store.types
    rec = recording
    inc = float(rec.angles[1] - rec.angles[0]) if rec.angles.shape[0] > 1 else 0.0
    path.parent.mkdir(parents=True, exist_ok=True)
    # written in a hidden folder beside it, under its own name (the storage file takes the bag's
    # name), and moved into place when complete
    work = path.parent / f".{path.name}.{os.getpid()}.partial"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir()
    tmp = work / path.name
    try:
        with Writer(tmp, version=8) as writer:
            conns = {name: writer.add_connection(name, kind, typestore=store) for name, kind in (
                ("/scan", "sensor_msgs/msg/LaserScan"), ("/odom", "nav_msgs/msg/Odometry"),
                ("/tf", "tf2_msgs/msg/TFMessage"), ("/ground_truth", "nav_msgs/msg/Odometry"),
                ("/map", "nav_msgs/msg/OccupancyGrid"))}

            def header(seconds, frame):
                sec = int(math.floor(seconds))
                return t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](
                    sec=sec, nanosec=int(round((seconds - sec) * 1e9)) % 1_000_000_000), frame_id=frame)

            def pose(x, y, th):
                return t["geometry_msgs/msg/Pose"](position=t["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
                                                   orientation=_quaternion(store, float(th)))

            def odometry(seconds, x, y, th):
                twist = t["geometry_msgs/msg/Twist"](linear=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                                                     angular=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0))
                return t["nav_msgs/msg/Odometry"](
                    header=header(seconds, "odom"), child_frame_id="base_link",
                    pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose(x, y, th), covariance=np.zeros(36)),
                    twist=t["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)))

            def write(name, seconds, msg):
                writer.write(conns[name], int(round(seconds * 1e9)),
                             store.serialize_cdr(msg, conns[name].msgtype))

            for i in range(rec.ranges.shape[0]):
                s = float(rec.times[i])
                x, y, th = rec.odometry[i]
                write("/scan", s, t["sensor_msgs/msg/LaserScan"](
                    header=header(s, "base_link"), angle_min=float(rec.angles[0]), angle_max=float(rec.angles[-1]),
                    angle_increment=inc, time_increment=0.0, scan_time=0.0, range_min=0.0,
                    range_max=float(rec.max_range), ranges=rec.ranges[i].astype(np.float32),
                    intensities=np.zeros(0, np.float32)))
                write("/odom", s, odometry(s, x, y, th))
                tf = t["geometry_msgs/msg/TransformStamped"](
                    header=header(s, "odom"), child_frame_id="base_link",
                    transform=t["geometry_msgs/msg/Transform"](
                        translation=t["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=0.0),
                        rotation=_quaternion(store, float(th))))
                write("/tf", s, t["tf2_msgs/msg/TFMessage"](transforms=[tf]))
                if rec.truth is not None:
                    write("/ground_truth", s, odometry(s, *rec.truth[i]))
            if grid is not None:
                if not resolution or resolution <= 0:
                    raise ValueError(f"a map needs its resolution (m per cell) > 0, got {resolution!r}")
                data = np.full(grid.shape, -1, dtype=np.int8)  # ROS: -1 unknown, 0 free, 100 occupied
                data[grid == FREE] = 0
                data[grid == OCCUPIED] = 100
                s = float(rec.times[-1])
                info = t["nav_msgs/msg/MapMetaData"](
                    map_load_time=header(s, "map").stamp, resolution=float(resolution), width=int(grid.shape[1]),
                    height=int(grid.shape[0]), origin=pose(origin[0], origin[1], 0.0))
                # ROS's row 0 is the bottom (y up); G's is the top
                write("/map", s, t["nav_msgs/msg/OccupancyGrid"](header=header(s, "odom"), info=info,
                                                                 data=data[::-1].ravel().copy()))
        os.replace(tmp, path)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return path
