"""Speed of the simulator: ``python -m mars_gym.simulator_speed [--json]``; with ``--decisions``, the cost
per decision of each feature of the observation (v2) instead; with ``--robots ideal lds01
lds01+matched ideal@office ...`` (a sensor preset, a pose mode after ``+``, a movers preset after
``@``), the whole loop's speed of each robot beside the ideal one's in the static world, in the
same process (docs/realism.md, docs/movers.md).

Per preset, on the built-in 900 x 1600 map of the same name, one process measures:
- ``poses_per_s``: the whole pose loop (controller, move, scan, G, A4, A2, free access, planning)
  of an MSP run, the Python selection calls included;
- ``lidar_poses_per_s``: the LiDAR kernel alone (scan fused with the update of G), replayed over
  the same poses;
- ``reference_poses_per_s``: a straightforward pure-Python per-beam simulator (scan, update of G,
  A4, A2 with its all-pairs test) replayed over the first poses of the same trajectory.
Numba compilation is done (and excluded) before any timing; compiled timings are the best of 3.
Times are the process's CPU time (``time.process_time``): on a shared virtual machine wall time
swings by 30 % from run to run, CPU time much less.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from ._jit import njit
from .config import preset, preset_names
from .explorer import Explorer
from .knowledge import FREE, OCCUPIED, UNKNOWN, new_knowledge, unknown_block_counts
from .lidar import scan
from .movers import mover_names
from .odometry import pose_names
from .selection import select
from .sensor import sensor_names

__all__ = ["measure", "measure_robots", "measure_decisions", "ReferenceSimulator", "main"]


@njit
def _replay_scans(truth, grid, d2, xs, ys, thetas, rel_angles, max_range, readings, end_x, end_y, beam_free,
                  off_x, off_y, off_d2, tally, counts, unknown_blocks, block_size):
    for i in range(xs.shape[0]):
        scan(truth, grid, d2, xs[i], ys[i], thetas[i], rel_angles, max_range, readings, end_x, end_y, beam_free,
             off_x, off_y, off_d2, tally, counts, unknown_blocks, block_size)


class ReferenceSimulator:
    """The per-pose work written plainly in Python: what the kernels replace."""

    def __init__(self, free: np.ndarray, config):
        self.free = free.tolist()
        self.h, self.w = free.shape
        self.grid = [[int(UNKNOWN)] * self.w for _ in range(self.h)]
        self.cfg = config
        self.angles = np.linspace(-math.radians(config.scan_deg) / 2, math.radians(config.scan_deg) / 2,
                                  config.n_beams).tolist()
        self.markers: list[tuple[int, int]] = []

    def _cast(self, x, y, angle):
        dx, dy = math.cos(angle), math.sin(angle)
        cx, cy = int(math.floor(x)), int(math.floor(y))
        sx, sy = (1 if dx > 0 else -1), (1 if dy > 0 else -1)
        tdx = abs(1 / dx) if abs(dx) > 1e-12 else math.inf
        tdy = abs(1 / dy) if abs(dy) > 1e-12 else math.inf
        tmx = ((cx + 1 - x) / dx if dx > 0 else (x - cx) / -dx) if abs(dx) > 1e-12 else math.inf
        tmy = ((cy + 1 - y) / dy if dy > 0 else (y - cy) / -dy) if abs(dy) > 1e-12 else math.inf
        t = 0.0
        last = (cx, cy)
        while True:
            if not (0 <= cx < self.w and 0 <= cy < self.h):
                return None
            if not self.free[cy][cx]:
                self.grid[cy][cx] = int(OCCUPIED)
                return None
            self.grid[cy][cx] = int(FREE)
            last = (cx, cy)
            if tmx < tmy:
                t, tmx, cx = tmx, tmx + tdx, cx + sx
            else:
                t, tmy, cy = tmy, tmy + tdy, cy + sy
            if t > self.cfg.max_range:
                return last

    def _unknown_around(self, x, y):
        for yy in range(y - 1, y + 2):
            for xx in range(x - 1, x + 2):
                if 0 <= xx < self.w and 0 <= yy < self.h and self.grid[yy][xx] == int(UNKNOWN):
                    return True
        return False

    def pose(self, x, y, theta):
        ends = [self._cast(x, y, theta + a) for a in self.angles]
        self.markers = [m for m in self.markers if self._unknown_around(*m)]  # A4
        gamma2 = self.cfg.gamma_px ** 2
        for end in ends:  # A2
            if end is None:
                continue
            if all((end[0] - mx) ** 2 + (end[1] - my) ** 2 >= gamma2 for mx, my in self.markers):
                if self._unknown_around(*end):
                    self.markers.append(end)


def _msp(seed: int):
    rng = np.random.default_rng(seed)
    return lambda e: select("proximity", e.markers(), rng)


def measure(preset_name: str, max_poses: int = 20000, reference_seconds: float = 3.0, seed: int = 0,
            repeats: int = 3) -> dict:
    """Poses per second of the three simulators on the built-in map ``preset_name``; best of
    ``repeats`` timings for the compiled ones."""
    cfg = preset(preset_name)
    ex = Explorer(preset_name, cfg)
    # warm-up: compile every kernel on a short run
    ex.reset(np.random.default_rng(seed))
    ex.run(_msp(seed), max_poses=ex.poses + 200)

    loop_s = math.inf
    for _ in range(repeats):  # best of n: the least disturbed run
        ex.reset(np.random.default_rng(seed))
        choose = _msp(seed)
        t0 = time.process_time()
        ex.run(choose, max_poses=max_poses)
        loop_s = min(loop_s, time.process_time() - t0)
    poses = ex.poses
    traj = ex.trajectory[1:]  # the scanned poses

    grid, d2 = new_knowledge(ex.world.shape)
    args = (ex.world.truth_u8, grid, d2)
    n = ex.rel_angles.shape[0]
    bufs = (np.zeros(n), np.zeros(n, np.int64), np.zeros(n, np.int64), np.zeros(n, np.bool_))
    tally = (ex.observable.astype(np.uint8) | (ex.reachable.astype(np.uint8) << 1))
    counts = np.zeros(3, np.int64)
    blocks = unknown_block_counts(ex.world.shape, ex.block_size)
    xs, ys, ths = (np.ascontiguousarray(traj[:, i]) for i in range(3))
    _replay_scans(*args, xs[:2], ys[:2], ths[:2], ex.rel_angles, cfg.max_range, *bufs, *ex.offsets[:3], tally, counts,
                  blocks, ex.block_size)
    lidar_s = math.inf
    for _ in range(repeats):
        grid[:] = UNKNOWN
        t0 = time.process_time()
        _replay_scans(*args, xs, ys, ths, ex.rel_angles, cfg.max_range, *bufs, *ex.offsets[:3], tally, counts, blocks,
                  ex.block_size)
        lidar_s = min(lidar_s, time.process_time() - t0)

    # the reference replays poses spread evenly over the run (its first poses are the initial
    # rotation, cheaper than the average), until its time is up
    ref = ReferenceSimulator(ex.world.free, cfg)
    order = np.linspace(0, len(traj) - 1, 200).astype(int)
    t0 = time.process_time()
    ref_poses = 0
    while ref_poses < order.size and time.process_time() - t0 < reference_seconds:
        ref.pose(*traj[order[ref_poses]])
        ref_poses += 1
    ref_s = time.process_time() - t0
    return {
        "poses": int(poses),
        "poses_per_s": poses / loop_s,
        "lidar_poses_per_s": len(traj) / lidar_s,
        "reference_poses_per_s": ref_poses / ref_s,
    }


def parse_robot(text: str) -> tuple[str, str, str]:
    """``SENSOR[+POSE][@MOVERS]`` (``lds01+matched``, ``ideal@office``) as (sensor, pose, movers),
    or a ValueError that names it."""
    robot, _, movers = text.partition("@")
    sensor, _, pose = robot.partition("+")
    pose = pose or "exact"
    movers = movers or "static"
    if sensor not in sensor_names() or pose not in pose_names() or movers not in mover_names():
        raise ValueError(f"robot {text!r}: give SENSOR[+POSE][@MOVERS], a sensor of {sensor_names()}, a pose of "
                         f"{pose_names()} and movers of {mover_names()}")
    return sensor, pose, movers


def robot_name(sensor: str, pose: str, movers: str = "static") -> str:
    """The label ``parse_robot`` reads: ``ideal+exact``, ``ideal+exact@office``."""
    return f"{sensor}+{pose}" + ("" if movers == "static" else f"@{movers}")


def measure_robots(preset_name: str, robots: list[tuple[str, str, str]], max_poses: int = 20000, seed: int = 0,
                   repeats: int = 3) -> list[dict]:
    """Poses per second of the whole loop of an MSP run for each robot (sensor, pose, movers) on
    the built-in map ``preset_name``; best of ``repeats``. The robots take turns, one run each per
    round, so that a drift in the machine's speed (tens of seconds on a shared virtual machine,
    up to 30 %) falls on all of them alike and their ratios hold."""
    explorers = []
    for sensor, pose, movers in robots:
        ex = Explorer(preset_name, preset_name, sensor=sensor, pose=pose, movers=movers)
        ex.reset(np.random.default_rng(seed))
        ex.run(_msp(seed), max_poses=ex.poses + 200)  # compile
        explorers.append(ex)
    loop_s = [math.inf] * len(robots)
    for _ in range(repeats):
        for i, ex in enumerate(explorers):
            ex.reset(np.random.default_rng(seed))
            t0 = time.process_time()
            ex.run(_msp(seed), max_poses=max_poses)
            loop_s[i] = min(loop_s[i], time.process_time() - t0)
    return [{"poses": int(ex.poses), "poses_per_s": ex.poses / seconds,
             "pose_error_rms_px": ex.metrics()["pose_error_rms_px"]} for ex, seconds in zip(explorers, loop_s)]


def measure_decisions(preset_name: str, decisions: int = 300, seed: int = 0) -> dict:
    """Per-decision cost (ms) of each feature of observation v2 (the path distance extra
    included), over the decisions of an MSP run on the built-in map of the preset's name."""
    from .observation import MarkerObservation

    ex = Explorer(preset_name, preset_name)
    ex.reset(rng=np.random.default_rng(seed))
    observer = MarkerObservation(32, ("path_distance",))
    observer.observe(ex, 10**9, timings={})  # compile the kernels
    timings: dict[str, float] = {}
    rng = np.random.default_rng(seed)
    count = 0
    while count < decisions and not ex.done:
        observer.observe(ex, 10**9, timings=timings)
        count += 1
        ex.set_target(select("proximity", ex.markers(), rng))
        ex.advance(10**9)
    per = {name: 1e3 * t / max(1, count) for name, t in timings.items()}
    per["all but path_distance"] = sum(v for k, v in per.items() if k != "path_distance")
    return {"decisions": count, "ms_per_decision": per}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="Simulator speed per preset on the built-in maps.")
    parser.add_argument("--presets", nargs="+", default=["map1", "map2", "map3"])
    parser.add_argument("--poses", type=int, default=20000, help="poses of the timed MSP run")
    parser.add_argument("--reference-seconds", type=float, default=3.0)
    parser.add_argument("--decisions", type=int, nargs="?", const=300, default=None, metavar="N",
                        help="instead: the cost per decision of each observation feature (v2), over N decisions")
    parser.add_argument("--robots", nargs="+", default=None, metavar="SENSOR[+POSE][@MOVERS]",
                        help="instead: the whole loop's poses/s of each robot (a sensor preset of "
                             f"{sensor_names()}, a pose of {pose_names()}, movers of {mover_names()}), "
                             "the ideal robot in the static world measured beside them")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    try:
        robots = [parse_robot(r) for r in args.robots] if args.robots else None
    except ValueError as exc:
        parser.error(f"--robots: {exc}")
    unknown = [name for name in args.presets if name not in preset_names()]
    if unknown:
        parser.error(f"--presets: unknown {unknown}; known: {preset_names()}")
    if args.poses < 1 or args.reference_seconds <= 0 or (args.decisions is not None and args.decisions < 1):
        parser.error("--poses and --decisions must be >= 1, --reference-seconds > 0")
    results = {}
    if robots is not None:
        for name in args.presets:
            rows = {}
            ideal = ("ideal", "exact", "static")
            timed = [ideal] + [r for r in robots if r != ideal]
            for (sensor, pose, movers), r in zip(timed, measure_robots(name, timed, args.poses)):
                r["of_ideal"] = r["poses_per_s"] / rows["ideal+exact"]["poses_per_s"] if rows else 1.0
                label = robot_name(sensor, pose, movers)
                rows[label] = r
                if not args.json:
                    print(f"{name} {label}: {r['poses_per_s']:,.0f} poses/s ({r['of_ideal']:.2f}x ideal), "
                          f"pose error {r['pose_error_rms_px']:.2f} px RMS over {r['poses']} poses", flush=True)
            results[name] = rows
        if args.json:
            json.dump(results, sys.stdout)
            print()
        return
    if args.decisions is not None:
        for name in args.presets:
            r = measure_decisions(name, args.decisions)
            results[name] = r
            if not args.json:
                parts = ", ".join(f"{k} {v:.3f}" for k, v in r["ms_per_decision"].items())
                print(f"{name} ({r['decisions']} decisions), ms per decision: {parts}", flush=True)
        if args.json:
            json.dump(results, sys.stdout)
            print()
        return
    for name in args.presets:
        r = measure(name, args.poses, args.reference_seconds)
        results[name] = {k: r[k] for k in ("poses_per_s", "lidar_poses_per_s", "reference_poses_per_s")}
        if not args.json:
            print(f"{name}: whole loop {r['poses_per_s']:,.0f} poses/s | LiDAR kernel alone "
                  f"{r['lidar_poses_per_s']:,.0f} poses/s (loop costs {r['lidar_poses_per_s'] / r['poses_per_s']:.2f}x)"
                  f" | pure-Python reference {r['reference_poses_per_s']:,.1f} poses/s "
                  f"(speed-up {r['poses_per_s'] / r['reference_poses_per_s']:,.0f}x) | {r['poses']} poses",
                  flush=True)
    if args.json:
        json.dump(results, sys.stdout)
        print()


if __name__ == "__main__":
    main()
