"""Watch and record one run.

    python -m mars_gym run --map NAME|PATH [--preset P] [--agent NAME] [--seed S] [--out DIR]
                           [--carmen FILE.log] [--bag FOLDER]
                           [--sensor PRESET] [--pose POSE] [--cell-size M]
                           [--movers static|office|crowd]
                           [--show] [--video FILE] [--every N] [--log FILE] [--ros-map PREFIX]

Runs one episode, prints its metrics as a short table and writes the final map as PNG. ``--show``
opens a live window (pygame); ``--video`` records an MP4 or GIF from frames taken every n-th pose;
``--log`` writes the paper's trajectory record (one row per pose, Parquet or CSV); ``--ros-map``
writes the built map G as a ROS map_server pair (PGM + YAML); ``--carmen`` writes the run as a CARMEN
log (every scan with the odometry the robot integrated and the true pose, in metres), ``--bag`` as
a rosbag2 folder (the same, and the final map).

    python -m mars_gym slam replay LOG --resolution 0.05 --out DIR [--matcher matched|none]
                                   [--sensor PRESET] [--pose matched|matched_gyro] [--max-range M]
                                   [--map-range M] [--map-share S] [--loop-closure]

Replays a CARMEN log (FLASER, ROBOTLASER1), a ROS 1 bag or a rosbag2 folder (``--scan-topic``,
``--odom-topic``) through the simulator's fusion and scan matcher and
writes DIR/poses.csv and DIR/map.pgm + map.yaml (docs/replay.md).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import __version__
from .config import default_preset_name, parse_overrides
from .files import check_writable
from .movers import mover_names
from .odometry import pose_names, pose_preset
from .replay import MAP_SHARE, MATCHERS
from .ros import DEFAULT_RESOLUTION
from .sensor import DEFAULT_CELL_SIZE, sensor_names
from .trajectory import LOG_SUFFIXES
from .world import MapError, load_map


def run(args: argparse.Namespace) -> dict:
    import agents

    from .envs.mars_explore import MarsExploreEnv
    from .evaluation.sweep import parse_agent
    from .recording import RunRecorder, write_carmen
    from .render import HumanViewer, VideoRecorder, render_frame
    from .ros import write_ros_map
    from .trajectory import TrajectoryRecorder

    if args.every < 1:
        raise ValueError(f"--every must be >= 1, got {args.every}")
    if args.seed < 0:
        raise ValueError(f"--seed must be an integer >= 0, got {args.seed}")
    if args.log and Path(args.log).suffix not in LOG_SUFFIXES:
        raise ValueError(f"--log {args.log!r}: the trajectory record is written as {' or '.join(LOG_SUFFIXES)}; "
                         "name the file so")
    # every output is checked before the episode runs: a map3 run takes minutes
    check_writable(args.out, "--out", folder=True)
    for option, value in (("--video", args.video), ("--log", args.log)):
        if value:
            check_writable(value, option)
    if args.ros_map:
        check_writable(Path(args.ros_map).with_suffix(".yaml"), "--ros-map")
    for option, value in (("--carmen", args.carmen), ("--bag", args.bag)):
        if value:
            check_writable(value, option)
            if pose_preset(args.pose).mode == "matched":
                raise ValueError(f"{option} writes the odometry the robot integrated; under --pose matched only the "
                                 "matched pose is kept: record with --pose odometry or exact")
    if args.bag:
        from .bags import typestore

        typestore()  # rosbags is there, before the run
        if Path(args.bag).exists():
            raise ValueError(f"--bag {args.bag!r} exists: a bag is written to a new folder")
    world = load_map(args.map)
    name = args.preset or default_preset_name(world.builtin_name)
    spec = parse_agent(args.agent, option="--agent", seed_option="--seed")
    agent = agents.make(spec.name, seed=args.seed, **spec.params)
    video = VideoRecorder(args.video) if args.video else None  # bad names fail before the run
    viewer = HumanViewer(f"mars_gym: {world.name} / {args.agent}") if args.show else None
    options = dict(agent.env_options)
    env = MarsExploreEnv(map=world, preset=name, robot=parse_overrides(args.set), sensor=args.sensor,
                         pose=args.pose, movers=args.movers, cell_size=args.cell_size, **options)
    recorder = TrajectoryRecorder() if args.log else None
    carmen = RunRecorder() if args.carmen or args.bag else None

    def frame_hook(explorer):
        if explorer.poses % args.every == 0:
            frame = render_frame(explorer)
            if video:
                video.add(frame)
            if viewer:
                viewer.show(frame)

    def every_pose(explorer):
        for record in (recorder, carmen):
            if record is not None:
                record(explorer)
        if video or viewer:
            frame_hook(explorer)

    hook = None
    if recorder is not None or carmen is not None:
        hook = (1, every_pose)
    elif video or viewer:
        hook = (args.every, frame_hook)
    metrics = agents.run_episode(agent, env, seed=args.seed, reset_options={"pose_hook": hook} if hook else None)
    ex = env.unwrapped.explorer
    ex.pose_hook = None
    out = Path(args.out)
    image = env.unwrapped.save_map(out / f"{world.name}_{args.agent}_seed{args.seed}.png")
    print(f"map {world.name} ({world.width}x{world.height}), preset {name}, agent {args.agent}, seed {args.seed}")
    quality = ex.metrics()
    print(f"sensor {args.sensor}, pose {args.pose}, movers {args.movers}")
    for key in ("poses", "completeness", "completeness_reachable", "accuracy", "occupied_precision",
                "occupied_recall", "false_free", "pose_error_rms_px", "collisions", "false_markers", "ghost_cells",
                "ghost_share", "mover_collisions", "abandoned_by_movers", "path_px",
                "markers_created", "markers_abandoned", "decisions", "pt_s", "nt_s", "terminated", "truncated"):
        value = metrics[key] if key in metrics else quality[key]
        text = f"{value:.2f}" if isinstance(value, float) else str(value)
        print(f"  {key:<24}{text:>14}")
    print(f"final map: {image}")
    if video:
        video.add(render_frame(ex))
        print(f"video: {video.close()}")
    if viewer:
        viewer.close()
    if recorder is not None:
        print(f"trajectory log: {recorder.write(args.log)} ({len(recorder.rows)} poses)")
    if args.carmen:
        print(f"CARMEN log: {write_carmen(carmen.recording(), args.carmen)} ({len(carmen.times)} scans)")
    if args.bag:
        from .bags import write_bag

        # the recording's frame has y up from the map's bottom edge: G's lower-left corner is (0, 0)
        bag = write_bag(carmen.recording(), args.bag, grid=ex.grid, resolution=ex.cell_size)
        print(f"ROS bag (rosbag2): {bag} ({len(carmen.times)} scans; /scan /odom /tf /ground_truth /map)")
    if args.ros_map:
        # the input map's origin and resolution carry over, so that G lies where the input did
        pgm, yml = write_ros_map(ex.grid, args.ros_map, resolution=world.resolution or DEFAULT_RESOLUTION,
                                 origin=tuple(world.meta.get("origin", (0.0, 0.0, 0.0))))
        print(f"ROS map: {pgm} + {yml}")
    env.close()
    return metrics


def slam_replay(args: argparse.Namespace) -> None:
    """``slam replay``: read, replay, write, and say what it did."""
    from .bags import is_bag, read_bag
    from .recording import read_carmen
    from .replay import replay

    check_writable(args.out, "--out", folder=True)
    if is_bag(args.log):
        recording = read_bag(args.log, args.scan_topic, args.odom_topic, max_range=args.max_range)
    else:
        recording = read_carmen(args.log, max_range=args.max_range)
    result = replay(recording, resolution=args.resolution, matcher=args.matcher, sensor=args.sensor,
                    pose=args.pose, progress=True, map_range=args.map_range, map_share=args.map_share,
                    loop_closure=args.loop_closure)
    csv, pgm, yml = result.write(args.out, recording.times)
    print(f"{recording.source}: {result.scans} scans of {recording.angles.shape[0]} beams, "
          f"{result.distance:.1f} m driven, replayed in {result.seconds:.2f} s ({args.matcher}"
          + (f", {result.closures} loop closures)" if args.loop_closure else ")"))
    print(f"poses: {csv}\nmap: {pgm} + {yml}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mars_gym", description="Watch and record one MARS run.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("run", help="run one episode, print its metrics, write its final map",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--map", default="map1", help="built-in name (map1, map2, map3) or PNG / ROS YAML path")
    p.add_argument("--preset", default=None, help="robot preset (default: a built-in map's own, else map2)")
    p.add_argument("--agent", default="msp", metavar="NAME[:KEY=VALUE,...]",
                   help="an agent of agents.make, with parameters as in eval.py: msp, mst:rho=5, ...")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sensor", choices=sensor_names(), default="ideal",
                   help="the LiDAR: a hardware preset (docs/realism.md); ideal is the paper's")
    p.add_argument("--pose", choices=pose_names(), default="exact",
                   help="how the robot knows its pose: exact (the paper's), odometry or matched (the *_gyro "
                        "ones: heading from a gyro)")
    p.add_argument("--movers", choices=mover_names(), default="static",
                   help="people walking through the map: static (the paper's frozen world), office, crowd")
    p.add_argument("--cell-size", type=float, default=None, metavar="M",
                   help=f"metres per pixel for the sensor's figures (default: the map's, else {DEFAULT_CELL_SIZE})")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="preset overrides, e.g. max_range=70")
    p.add_argument("--out", default="results/run", help="folder for the final map")
    p.add_argument("--show", action="store_true", help="live window (needs pygame and a display)")
    p.add_argument("--video", default=None, metavar="FILE", help="record an .mp4 or .gif")
    p.add_argument("--every", type=int, default=200, help="a video / live frame every N poses")
    p.add_argument("--log", default=None, metavar="FILE", help="trajectory record, .parquet or .csv")
    p.add_argument("--ros-map", default=None, metavar="PREFIX",
                   help=f"write G as PREFIX.pgm + PREFIX.yaml (a PNG map's cell: {DEFAULT_RESOLUTION} m)")
    p.add_argument("--carmen", default=None, metavar="FILE",
                   help="write the run as a CARMEN log (ROBOTLASER1 and TRUEPOS lines, metres)")
    p.add_argument("--bag", default=None, metavar="FOLDER",
                   help="write the run as a rosbag2 folder (/scan /odom /tf /ground_truth /map; needs rosbags)")
    p.set_defaults(handler=run)
    slam = sub.add_parser("slam", help="mapping from recordings").add_subparsers(dest="slam_command", required=True)
    r = slam.add_parser("replay", help="replay a CARMEN log through the fusion and the scan matcher",
                        description="Replay a CARMEN log (FLASER, ROBOTLASER1) through the simulator's fusion and "
                                    "scan matcher; write DIR/poses.csv and DIR/map.pgm + map.yaml.")
    r.add_argument("log", help="a CARMEN log, a ROS 1 bag (.bag) or a rosbag2 folder")
    r.add_argument("--scan-topic", default="/scan", help="a bag's sensor_msgs/LaserScan topic")
    r.add_argument("--odom-topic", default="/odom", help="a bag's nav_msgs/Odometry topic")
    r.add_argument("--resolution", type=float, default=DEFAULT_RESOLUTION, help="metres per cell of the map")
    r.add_argument("--out", required=True, help="folder for poses.csv and map.pgm + map.yaml")
    r.add_argument("--matcher", choices=MATCHERS, default="matched",
                   help="matched: scan matching (the simulator's); none: dead reckoning")
    r.add_argument("--sensor", choices=sensor_names(), default="ideal",
                   help="the range noise the fusion allows for (a sensor preset; docs/realism.md)")
    r.add_argument("--pose", choices=[n for n in pose_names() if pose_preset(n).mode == "matched"],
                   default="matched", help="the odometry's noise model and the matcher's settings: matched "
                   "(wheel odometry) or matched_gyro (the heading from a gyro)")
    r.add_argument("--max-range", type=float, default=None, metavar="M",
                   help="readings at or beyond this are no-returns (default: the log's)")
    r.add_argument("--map-range", type=float, default=None, metavar="M",
                   help="returns are fused into the map out to this, and matched out to the maximum range "
                   "(as gmapping's maxUrange; default: 10 m, docs/replay.md)")
    r.add_argument("--map-share", type=float, default=MAP_SHARE, metavar="S",
                   help="a scan with fewer than this share of its beams returning within the map range (a hall) "
                   "is fused out to the return that makes up the share, its walls drawn between neighbouring "
                   f"returns; 0: never (default: {MAP_SHARE:g}, docs/replay.md)")
    r.add_argument("--loop-closure", action="store_true",
                   help="correct the matched poses by a pose graph where the log comes back to a place, and "
                   "fuse the map again at them (mars_gym.pose_graph; docs/replay.md)")
    r.set_defaults(handler=slam_replay)
    args = parser.parse_args(argv)
    try:
        args.handler(args)
    except (MapError, ValueError, RuntimeError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
