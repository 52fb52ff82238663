"""A recording replayed through the simulator's own mapping: ``python -m mars_gym slam replay LOG``.

Each scan of a ``recording.Recording`` moves the belief by the odometry's increment since the last
scan, is matched to the map fused so far (``scan_matching.match_scan``, with the odometry's
covariance propagated as in the pose loop; ``matcher="none"``: dead reckoning), and is fused into
the log-odds belief at the belief (``fusion.fuse``): the same kernels and settings as the
simulator's ``pose="matched"`` robot. With ``loop_closure`` a pose graph (``pose_graph``) then
corrects the matched poses where the log comes back to a place, and the map is fused again at
them. The map's cells are ``resolution`` metres; the canvas spans the odometry's path and the
maximum range around it. docs/replay.md.
"""

from __future__ import annotations

import math
import numbers
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .files import write_atomic
from .fusion import HALL_BEAMS, FusedMap, hall_reach, hall_scan
from .odometry import PoseConfig, moved_or_turned, pose_preset, propagate_covariance
from .pose_graph import LoopClosureConfig, close_loops, matcher_fit
from .recording import Recording
from .ros import write_ros_map
from .scan_matching import match_scan
from .sensor import SensorConfig, sensor_preset

__all__ = ["replay", "ReplayResult", "MATCHERS", "MAX_CANVAS_CELLS", "MAP_RANGE", "MAP_SHARE", "range_step"]

MATCHERS = ("matched", "none")
#: a canvas larger than this many cells is refused (a log in the wrong unit, or a wild odometry)
MAX_CANVAS_CELLS = 100_000_000


@dataclass
class ReplayResult:
    """The replayed poses (metres and radians in the log's frame, one row per scan), the fused
    map (G's values, row 0 at the top), where its lower-left corner lies and its cell size, and
    how long the replay took."""

    poses: np.ndarray
    grid: np.ndarray
    origin: tuple[float, float]
    resolution: float
    seconds: float
    scans: int
    distance: float
    #: the loop closures the back end kept (``pose_graph``; 0 without it)
    closures: int = 0

    def write(self, out: str | os.PathLike, times: np.ndarray) -> tuple[Path, Path, Path]:
        """``out/poses.csv`` (t, x, y, theta), ``out/map.pgm`` and ``out/map.yaml`` (map_server)."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        rows = ["t,x,y,theta"] + [f"{t:.6f},{x:.6f},{y:.6f},{th:.9f}" for t, (x, y, th) in zip(times, self.poses)]
        csv = write_atomic(out / "poses.csv", ("\n".join(rows) + "\n").encode())
        pgm, yml = write_ros_map(self.grid, out / "map", resolution=self.resolution,
                                 origin=(self.origin[0], self.origin[1], 0.0))
        return csv, pgm, yml


#: how far a replay fuses its returns by default (m): on generated maps, replayed logs of three
#: robots held the pose best with 10 m against the robot's own range or every return (docs/replay.md)
MAP_RANGE = 10.0


#: a scan with fewer than this share of its beams returning within the map range (a hall) is fused
#: out to the return that makes up the share, its walls drawn between neighbouring returns
#: (``fusion.hall_scan``); chosen on generated maps (docs/replay.md); 0: never
MAP_SHARE = 0.5


def _as_fused(rel_angles, readings, returned, reach, map_px, max_px):
    """The scan as it is fused: a hall's (``reach`` beyond ``map_px``) with its walls drawn
    (``fusion.hall_scan``), any other as it is."""
    if reach > map_px:
        return hall_scan(rel_angles, readings, returned, max_px)
    return rel_angles, readings, returned


def range_step(ranges: np.ndarray, sample: int = 200_000) -> float:
    """The precision a log keeps its ranges to (m): the least gap between two distinct finite
    ranges (of up to ``sample`` of them), at most 1 cm; 0 for one range or none."""
    flat = ranges[np.isfinite(ranges)].ravel()[:sample]
    values = np.unique(flat)
    if values.size < 2:
        return 0.0
    return float(min(np.diff(values).min(), 0.01))


def _check_resolution(resolution) -> float:
    if isinstance(resolution, bool) or not isinstance(resolution, (int, float)) or not (
            math.isfinite(resolution) and resolution > 0):
        raise ValueError(f"resolution must be a number of metres per cell > 0, got {resolution!r}")
    return float(resolution)


def replay(recording: Recording, resolution: float = 0.05, matcher: str = "matched",
           sensor: str | SensorConfig = "ideal", pose: str | PoseConfig = "matched",
           progress: bool = False, map_range: float | None = None, loop_closure: bool = False,
           loop_config: LoopClosureConfig | None = None, map_share: float = MAP_SHARE) -> ReplayResult:
    """Replay ``recording`` (see the module's docstring). ``sensor`` gives the range noise the
    fusion allows for (a preset of ``sensor.SENSOR_PRESETS``); ``pose`` the odometry's noise
    model and the matcher's settings (``odometry.PoseConfig``). ``map_range`` (m) is how far a
    return is fused into the map, as gmapping's ``maxUrange``: the matcher reads every return, and
    one beyond ``map_range`` frees its beam out to it (a far return fused at a heading off by
    0.1 deg lands a pixel off at 30 m). None: ``MAP_RANGE``, chosen on generated maps
    (docs/replay.md); at most the log's maximum range. A scan of a hall, with fewer than
    ``map_share`` of its beams returning within the map range, is fused out to its return that
    makes up the share, its walls drawn between neighbouring returns (``fusion.hall_scan``; 0: never), so
    that the next scans have walls to match to. ``loop_closure`` adds the back end
    (``pose_graph``, settings ``loop_config``): the matched poses corrected by a pose graph where
    the log comes back to a place it mapped before, and the map fused again at them; off by
    default (docs/replay.md: on generated logs it halves a drift of 20 px, and adds up to 0.3 px
    where the matcher held the pose)."""
    res = _check_resolution(resolution)
    if map_range is not None and (isinstance(map_range, bool) or not isinstance(map_range, numbers.Real)
                                  or not map_range > 0):
        raise ValueError(f"map_range must be a number of metres > 0 (inf: every return) or None, got {map_range!r}")
    if isinstance(map_share, bool) or not isinstance(map_share, numbers.Real) or not 0.0 <= map_share <= 1.0:
        raise ValueError(f"map_share must be a share of a scan's beams in [0, 1] (0: never), got {map_share!r}")
    if matcher not in MATCHERS:
        raise ValueError(f"matcher must be one of {list(MATCHERS)}, got {matcher!r}")
    if not isinstance(loop_closure, (bool, np.bool_)):
        raise ValueError(f"loop_closure must be True or False, got {loop_closure!r}")
    if loop_closure and matcher != "matched":
        raise ValueError(f"loop_closure needs matcher 'matched' (it corrects the matched poses), got {matcher!r}")
    sensor = sensor_preset(sensor) if isinstance(sensor, str) else sensor
    pose = pose_preset(pose) if isinstance(pose, str) else pose
    rec = recording
    t0 = time.perf_counter()
    odo = rec.odometry
    margin = rec.max_range + 2 * res
    # the canvas's corners on multiples of the cell size: a log in a map's frame keeps its cells
    x_min = math.floor((odo[:, 0].min() - margin) / res) * res
    y_min = math.floor((odo[:, 1].min() - margin) / res) * res
    x_max = math.ceil((odo[:, 0].max() + margin) / res) * res
    y_max = math.ceil((odo[:, 1].max() + margin) / res) * res
    w = int(math.ceil((x_max - x_min) / res)) + 1
    h = int(math.ceil((y_max - y_min) / res)) + 1
    if w * h > MAX_CANVAS_CELLS:
        raise ValueError(f"{rec.source}: a map of {w} x {h} cells at {res} m would be needed (the odometry spans "
                         f"{x_max - x_min:.0f} x {y_max - y_min:.0f} m with the {rec.max_range:g} m range around "
                         f"it); give a coarser --resolution or --max-range")

    def to_cells(x, y, th):  # the log's frame (y up) to the map's (row 0 at the top)
        return (x - x_min) / res, (y_max - y) / res, -th

    rel = -rec.angles  # y down: angles turn round
    k = rel.shape[0]
    weights, inlier = np.zeros(k), np.zeros(k, dtype=np.bool_)
    cov = np.zeros((3, 3))
    max_px = rec.max_range / res
    map_px = min(max_px, (MAP_RANGE if map_range is None else map_range) / res)
    # a log keeps its ranges to some precision (a CARMEN log written by us to 1e-6 m): an exact
    # range rounded down would give its hit to the free cell before the wall, so the fusion's
    # range sd is at least half the log's step
    range_sd = max(sensor.range_sd, 0.5 * range_step(rec.ranges)) / res
    share = sensor.range_share
    jitter = math.radians(sensor.angle_sd_deg)
    turn_px = pose.turn_per_metre * res
    fwd_turn = pose.forward_per_turn / res
    wrap = bool(abs(abs(rec.angles[-1] - rec.angles[0]) + abs(rec.angles[1] - rec.angles[0]) - 2 * math.pi) < 1e-6)
    window_rad, step_rad = math.radians(pose.window_deg), math.radians(pose.step_deg)
    prior_rad = math.radians(pose.prior_deg)

    def make_map(shape):  # a map fused with the sensor's settings: the replay's, and the pose graph's submaps
        return FusedMap(shape, k * HALL_BEAMS, wrap, map_px, sensor.guard_no_returns, sensor.dropout > 0.0, range_sd,
                        share)

    fusion = make_map((h, w))
    # each scan's map range: ``map_px``, or out to a hall scan's return that makes up the share
    reach = np.zeros(rec.ranges.shape[0])
    share_beams = math.ceil(map_share * k)
    cells = np.zeros((rec.ranges.shape[0], 3))  # the matched poses in the map's cells
    sds = np.zeros((rec.ranges.shape[0], 2))  # the matched pose's sds: position (px) and heading (rad)
    blur = np.zeros((rec.ranges.shape[0], 2))  # ... and the beams' jitter with it: what the fusion allows for
    x, y, th = to_cells(*odo[0])
    last_match = None  # the belief after the last match (``PoseConfig.match_px``)
    match_rad = math.radians(pose.match_deg)
    n = rec.ranges.shape[0]
    steps = range(n)
    if progress and n >= 1000:
        from tqdm import tqdm

        steps = tqdm(steps, desc="replay", unit="scan")
    for i in steps:
        ranges = rec.ranges[i] / res
        returned = np.isfinite(ranges)
        readings = np.where(returned, ranges, max_px)
        if i > 0:
            # the odometry's increment since the last scan, in the robot's frame, applied to the belief
            px, py, pth = to_cells(*odo[i - 1])
            qx, qy, qth = to_cells(*odo[i])
            dx, dy = qx - px, qy - py
            trans = math.hypot(dx, dy)
            rot1 = math.atan2(dy, dx) - pth if trans > 1e-9 else 0.0
            rot2 = math.atan2(math.sin(qth - pth - rot1), math.cos(qth - pth - rot1))
            rot1 = math.atan2(math.sin(rot1), math.cos(rot1))
            if matcher == "matched":
                propagate_covariance(cov, th, 0.0, rot1, pose.turn_per_turn, turn_px, pose.forward_per_metre,
                                     fwd_turn, pose.sideways_per_metre)
                propagate_covariance(cov, th + rot1, trans, rot2, pose.turn_per_turn, turn_px,
                                     pose.forward_per_metre, fwd_turn, pose.sideways_per_metre)
            x += trans * math.cos(th + rot1)
            y += trans * math.sin(th + rot1)
            th = math.atan2(math.sin(th + rot1 + rot2), math.cos(th + rot1 + rot2))
            if matcher == "matched" and i % pose.match_every == 0 and (
                    last_match is None or pose.match_px <= 0.0
                    or moved_or_turned(x, y, th, *last_match, pose.match_px, match_rad)):
                x, y, th, _ = match_scan(fusion.grid, fusion.grid, x, y, th, rel, readings, returned, weights, inlier,
                                         cov, pose.window_px, window_rad, pose.step_px, step_rad, 3,
                                         pose.match_sigma_px, range_sd, share, pose.prior_px, prior_rad)
                last_match = (x, y, th)
        if not (0.0 <= x < w and 0.0 <= y < h):
            raise ValueError(f"{rec.source}: scan {i}: the belief left the map's canvas (the matcher lost the pose)")
        sds[i] = (math.sqrt(max(cov[0, 0] + cov[1, 1], 0.0)), math.sqrt(max(cov[2, 2], 0.0)))
        blur[i] = (sds[i, 0], math.sqrt(sds[i, 1] ** 2 + jitter * jitter))
        reach[i] = hall_reach(readings, returned, map_px, max_px, share_beams)
        fusion.fuse(x, y, th, *_as_fused(rel, readings, returned, reach[i], map_px, max_px), *blur[i], reach[i])
        cells[i] = (x, y, th)
    closures = 0
    if loop_closure:  # (checked above: only with the matcher)
        # the back end (``pose_graph``): the matched poses corrected where the robot came back, and
        # the map fused again at them
        got = np.isfinite(rec.ranges)
        readings_px = np.where(got, rec.ranges / res, max_px)
        refine = matcher_fit(rel, pose, range_sd, share)
        cells, kept = close_loops(cells, readings_px, got, rel, blur, sds, map_px, make_map, refine,
                                  loop_config or LoopClosureConfig())
        closures = kept.shape[0]
        fusion = make_map((h, w))
        for i in range(n):
            fusion.fuse(*cells[i], *_as_fused(rel, readings_px[i], got[i], reach[i], map_px, max_px), *blur[i],
                        reach[i])
    out = np.stack([x_min + cells[:, 0] * res, y_max - cells[:, 1] * res, -cells[:, 2]], axis=-1)
    return ReplayResult(out, fusion.grid, (float(x_min), float(y_max - h * res)), res, time.perf_counter() - t0, n,
                        rec.distance, closures)
