"""Recorded scans with their odometry: read from and written as CARMEN logs (docs/replay.md).

A ``Recording`` is what a replay needs: per scan its time, its ranges (metres; ``inf`` where
nothing came back), the odometry's pose and, where the log knows it, the true pose, all in the
log's frame (metres, radians, x forward, y to the left, counter-clockwise angles).

CARMEN logs (the classic data sets of Radish: Intel, ACES, CSAIL, FHW ...) hold one message per
line, ``NAME fields... ipc_timestamp ipc_hostname logger_timestamp``. Read here:

- ``FLASER n r_1 .. r_n x y theta odom_x odom_y odom_theta ...``: n ranges over 180 deg from
  -90 deg (1 deg apart for 180 or 181 readings: 180 / n, or 180 / (n - 1) for odd n);
- ``ROBOTLASER1 type start_angle fov resolution max_range accuracy remission_mode n r_1 .. r_n
  m rem_1 .. rem_m laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv forward_safety
  side_safety turn_axis ...``: the angles given, the robot's (odometry) pose;
- ``TRUEPOS true_x true_y true_theta odom_x odom_y odom_theta ...`` (a simulator's truth): the
  true pose of the scan before it;
- ``PARAM robot_front_laser_max VALUE``: FLASER's maximum range.

A reading at or beyond the maximum range is a no-return. Every other message is skipped. A line
that cannot be read is a ``ValueError`` naming the file and the line number.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .files import write_atomic

__all__ = ["Recording", "read_carmen", "write_carmen", "RunRecorder", "FLASER_MAX_RANGE"]

#: FLASER's maximum range where the log has no PARAM for it: a SICK LMS's 80 m (its no-return
#: readings are logged as 81.9 m)
FLASER_MAX_RANGE = 80.0


@dataclass
class Recording:
    """Scans and the poses at each, in the log's frame (see the module's docstring)."""

    times: np.ndarray  # (n,) seconds
    ranges: np.ndarray  # (n, k) metres, inf: no return
    angles: np.ndarray  # (k,) radians, relative to the robot's heading
    max_range: float  # metres
    odometry: np.ndarray  # (n, 3) x, y, theta
    truth: np.ndarray | None = None  # (n, 3) where the log knows it
    source: str = "recording"

    def __post_init__(self):
        n = self.ranges.shape[0]
        if n == 0:
            raise ValueError(f"{self.source}: no scan in it")
        if self.ranges.ndim != 2 or self.ranges.shape[1] != self.angles.shape[0]:
            raise ValueError(f"{self.source}: ranges {self.ranges.shape} do not match {self.angles.shape[0]} angles")
        for name in ("times", "odometry", "truth"):
            value = getattr(self, name)
            if value is not None and value.shape[0] != n:
                raise ValueError(f"{self.source}: {name} has {value.shape[0]} rows for {n} scans")

    @property
    def distance(self) -> float:
        """The distance the odometry drove (metres)."""
        return float(np.hypot(*np.diff(self.odometry[:, :2], axis=0).T).sum()) if len(self.odometry) > 1 else 0.0


def _flaser_angles(n: int) -> np.ndarray:
    step = math.pi / (n - 1 if n % 2 else n)
    return -math.pi / 2 + step * np.arange(n)


def read_carmen(path: str | os.PathLike, max_range: float | None = None) -> Recording:
    """A CARMEN log's scans (FLASER and ROBOTLASER1) with their odometry, and the truth where
    TRUEPOS lines give it. ``max_range`` overrides the log's (PARAM) and the default."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no CARMEN log at {path}")
    times, ranges, odometry, truth, scan_angles, scan_max = [], [], [], [], [], []
    params: dict[str, str] = {}
    with path.open() as fh:
        for number, line in enumerate(fh, start=1):
            tokens = line.split()
            if not tokens or tokens[0].startswith("#"):
                continue
            name = tokens[0]
            try:
                if name == "PARAM" and len(tokens) >= 3:
                    params[tokens[1]] = tokens[2]
                elif name == "FLASER":
                    n = int(tokens[1])
                    values = [float(v) for v in tokens[2:2 + n + 6]]
                    if n < 2 or len(values) != n + 6 or len(tokens) < 2 + n + 7:
                        raise ValueError(f"FLASER with {n} readings needs {n + 9} fields after the count")
                    ranges.append(values[:n])
                    odometry.append(values[n + 3:n + 6])
                    times.append(float(tokens[2 + n + 6]))
                    scan_angles.append(("flaser", n))
                    scan_max.append(None)
                    truth.append(None)
                elif name == "ROBOTLASER1":
                    start, _fov, resolution, rmax = (float(v) for v in tokens[2:6])
                    n = int(tokens[8])
                    values = [float(v) for v in tokens[9:9 + n]]
                    m = int(tokens[9 + n])
                    rest = tokens[10 + n + m:]
                    if n < 2 or len(values) != n or len(rest) < 12:
                        raise ValueError(f"ROBOTLASER1 with {n} readings and {m} remissions is cut short")
                    pose = [float(v) for v in rest[3:6]]
                    ranges.append(values)
                    odometry.append(pose)
                    times.append(float(rest[11]))
                    scan_angles.append((start, resolution, n))
                    scan_max.append(rmax)
                    truth.append(None)
                elif name == "TRUEPOS":
                    if not ranges:
                        continue  # a truth before any scan belongs to none
                    truth[-1] = [float(v) for v in tokens[1:4]]
            except (ValueError, IndexError) as exc:
                raise ValueError(f"{path}:{number}: cannot read this {name} line ({exc})") from None
    if not ranges:
        raise ValueError(f"{path}: no scan in it (no FLASER or ROBOTLASER1 line)")
    if len(set(scan_angles)) > 1:
        raise ValueError(f"{path}: its scans differ in their beams ({sorted(set(map(str, scan_angles)))[:3]}); "
                         "a replay needs one layout")
    layout = scan_angles[0]
    angles = _flaser_angles(layout[1]) if layout[0] == "flaser" else layout[0] + layout[1] * np.arange(layout[2])
    if max_range is None:
        max_range = scan_max[0] if scan_max[0] is not None else float(params.get("robot_front_laser_max",
                                                                                FLASER_MAX_RANGE))
    if not max_range > 0:
        raise ValueError(f"{path}: max_range must be > 0 m, got {max_range!r}")
    r = np.array(ranges, dtype=np.float64)
    r[~(r < max_range) | ~(r > 0)] = np.inf  # at or beyond the maximum (or no reading): no return
    known = [t for t in truth if t is not None]
    return Recording(np.array(times), r, np.asarray(angles, dtype=np.float64), float(max_range),
                     np.array(odometry, dtype=np.float64),
                     np.array(truth, dtype=np.float64) if len(known) == len(truth) else None, str(path))


def write_carmen(recording: Recording, path: str | os.PathLike, host: str = "mars_gym") -> Path:
    """Write the recording as a CARMEN log, atomically: a ROBOTLASER1 line per scan (its angles
    and maximum range given), a no-return as the maximum range, and a TRUEPOS line after each
    where the truth is known."""
    rec = recording
    res = float(rec.angles[1] - rec.angles[0]) if rec.angles.shape[0] > 1 else 0.0
    fov = res * (rec.angles.shape[0] - 1)
    lines = ["# CARMEN log written by mars_gym: ROBOTLASER1 (odometry pose) and TRUEPOS (the simulator's truth)",
             f"PARAM robot_front_laser_max {rec.max_range:.6f} nohost 0",
             f"PARAM robot_frontlaser_fov {math.degrees(fov):.6f} nohost 0"]
    for i in range(rec.ranges.shape[0]):
        # a return just short of the range stays short of it in the text (6 decimals)
        r = np.where(np.isfinite(rec.ranges[i]), np.minimum(rec.ranges[i], rec.max_range - 1e-6), rec.max_range)
        x, y, th = rec.odometry[i]
        t = rec.times[i]
        readings = " ".join(f"{v:.6f}" for v in r)
        lines.append(f"ROBOTLASER1 0 {rec.angles[0]:.9f} {fov:.9f} {res:.9f} {rec.max_range:.6f} 0.01 0 "
                     f"{r.shape[0]} {readings} 0 {x:.6f} {y:.6f} {th:.9f} {x:.6f} {y:.6f} {th:.9f} "
                     f"0 0 0 0 0 {t:.6f} {host} {t:.6f}")
        if rec.truth is not None:
            tx, ty, tth = rec.truth[i]
            lines.append(f"TRUEPOS {tx:.6f} {ty:.6f} {tth:.9f} {x:.6f} {y:.6f} {th:.9f} {t:.6f} {host} {t:.6f}")
    return write_atomic(path, ("\n".join(lines) + "\n").encode())


class RunRecorder:
    """A pose hook that records a simulated run as a ``Recording`` (``recording()``, which
    ``write_carmen`` and ``bags.write_bag`` write), in metres
    through the map's cell size, in a frame with y up (the map's row 0 is its top): per pose the
    scan the robot took, the pose its odometry gave and the true one. Under ``pose="matched"`` the
    robot keeps no odometry of its own apart from the matched pose, so that mode is refused."""

    def __init__(self):
        self.times, self.ranges, self.odometry, self.truth = [], [], [], []
        self._explorer = None

    def __call__(self, explorer) -> None:
        if self._explorer is None:
            if explorer.pose_config.mode == "matched":
                raise ValueError("a recording of a run holds the odometry the robot integrated; under pose "
                                 "'matched' only the matched pose is kept: record with pose 'odometry' or 'exact'")
            self._explorer = explorer
        cell = explorer.cell_size
        h = explorer.world.shape[0]
        # the paper's kernel leaves ``returned`` alone: a beam out of range reads max_range there
        got = explorer.returned & (explorer.readings < explorer.sense_range)
        r = np.where(got, explorer.readings, np.inf) * cell
        self.ranges.append(r[::-1])  # y up: the beams' order turns round, so that angles ascend
        x, y, th = explorer.pose
        self.odometry.append((x * cell, (h - y) * cell, -th))
        tx, ty, tth = explorer.true_pose
        self.truth.append((tx * cell, (h - ty) * cell, -tth))
        self.times.append(explorer.poses * explorer.config.dt)

    def recording(self) -> Recording:
        ex = self._explorer
        if ex is None:
            raise ValueError("no pose was recorded")
        return Recording(np.array(self.times), np.array(self.ranges), -ex.rel_angles[::-1].copy(),
                         float(ex.sense_range * ex.cell_size), np.array(self.odometry), np.array(self.truth),
                         f"{ex.world.name} (simulated)")
