"""Recordings in and out (docs/replay.md): CARMEN logs read and written, and replayed through the
simulator's fusion and scan matcher."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from mars_gym.__main__ import main
from mars_gym.explorer import Explorer
from mars_gym.fusion import HALL_BEAMS, hall_scan
from mars_gym.knowledge import OCCUPIED
from mars_gym.odometry import pose_preset
from mars_gym.recording import RunRecorder, read_carmen, write_carmen
from mars_gym.replay import replay
from mars_gym.scan_matching import match_scan

_FLASER = ("FLASER 4 1.0 2.0 85.0 3.5 0.1 0.2 0.3 1.0 2.0 0.5 1000.25 host 1000.26\n"
           "FLASER 4 1.1 2.1 3.1 4.1 0.2 0.2 0.3 1.5 2.0 0.6 1000.50 host 1000.51\n")


def test_flaser_lines_give_scans_angles_odometry_and_no_returns(tmp_path):
    log = tmp_path / "a.log"
    log.write_text("PARAM robot_front_laser_max 80.0 host 0\nODOM 1 2 3 0 0 0 1000.0 host 1000.0\n" + _FLASER)
    rec = read_carmen(log)
    assert rec.ranges.shape == (2, 4) and rec.max_range == 80.0
    assert math.isinf(rec.ranges[0, 2]) and rec.ranges[0, 3] == 3.5  # 85 m is beyond the range: no return
    np.testing.assert_allclose(rec.angles, -math.pi / 2 + math.pi / 4 * np.arange(4))
    np.testing.assert_allclose(rec.odometry, [[1.0, 2.0, 0.5], [1.5, 2.0, 0.6]])  # the odom_* fields
    np.testing.assert_allclose(rec.times, [1000.25, 1000.50])
    assert rec.truth is None and rec.distance == pytest.approx(0.5)
    assert read_carmen(log, max_range=3.0).ranges[0, 3] == math.inf


def test_robotlaser1_lines_give_their_own_angles_and_range(tmp_path):
    ranges = " ".join(["2.0"] * 5)
    line = (f"ROBOTLASER1 0 -0.5 1.0 0.25 10.0 0.01 0 5 {ranges} 0 0.1 0.2 0.3 1.0 2.0 0.3 0 0 0 0 0 "
            "42.0 host 42.0\n")
    log = tmp_path / "b.log"
    log.write_text(line + line.replace("42.0", "43.0") + "TRUEPOS 1.1 2.1 0.31 1.0 2.0 0.3 43.0 host 43.0\n")
    rec = read_carmen(log)
    np.testing.assert_allclose(rec.angles, [-0.5, -0.25, 0.0, 0.25, 0.5])
    assert rec.max_range == 10.0 and rec.ranges.shape == (2, 5)
    np.testing.assert_allclose(rec.odometry[1], [1.0, 2.0, 0.3])
    assert rec.truth is None  # the first scan has no TRUEPOS: the truth is not known throughout


@pytest.mark.parametrize("text, message", [
    ("PARAM a 1 host 0\n", "no scan in it"),
    ("FLASER 4 1.0 2.0 3.0\n", r"b\.log:1: cannot read this FLASER line"),
    (_FLASER + "FLASER 3 1 2 x 0 0 0 0 0 0 1.0 host 1.0\n", r"b\.log:3: cannot read this FLASER line"),
    (_FLASER + "FLASER 5 1 2 3 4 5 0 0 0 0 0 0 1.0 host 1.0\n", "differ in their beams"),
])
def test_a_bad_log_is_named_with_its_line(tmp_path, text, message):
    log = tmp_path / "b.log"
    log.write_text(text)
    with pytest.raises(ValueError, match=message):
        read_carmen(log)


def _simulated(tmp_path, poses, pose="exact", sensor="ideal"):
    ex = Explorer("map1", "map1", sensor=sensor, pose=pose)
    recorder = RunRecorder()
    ex.pose_hook = (1, recorder)
    ex.reset(np.random.default_rng(0))
    ex.run(lambda e: int(e.markers().ids[np.argmin(e.markers().distance)]), max_poses=poses)
    path = write_carmen(recorder.recording(), tmp_path / "run.log")
    return ex, recorder.recording(), read_carmen(path)


def test_a_simulated_run_written_and_replayed_gives_its_poses_back(tmp_path):
    ex, recorded, rec = _simulated(tmp_path, 1500)
    assert rec.ranges.shape == recorded.ranges.shape == (ex.poses, 181)
    np.testing.assert_allclose(rec.ranges, recorded.ranges, atol=2e-6)
    np.testing.assert_allclose(rec.truth, rec.odometry)  # the exact pose: the odometry is the truth
    result = replay(rec, resolution=ex.cell_size, matcher="none")
    np.testing.assert_allclose(result.poses, rec.truth, atol=1e-5)  # dead reckoning on exact odometry
    # the map it fused: obstacles where the simulated robot's G has them, within a cell
    h = ex.world.shape[0]
    ys, xs = np.nonzero(result.grid == OCCUPIED)
    wx = result.origin[0] / ex.cell_size + xs  # the replay's cells in the simulator's
    wy = h - (result.origin[1] / ex.cell_size + result.grid.shape[0] - ys)
    sim = np.argwhere(ex.grid == OCCUPIED)
    assert len(xs) > 100
    near = [np.min(np.hypot(sim[:, 1] - x, sim[:, 0] - y)) <= 1.5 for x, y in zip(wx[::25], wy[::25])]
    assert np.mean(near) > 0.95
    # cell for cell: an exact range kept to the log's precision still gives its hit to the wall's
    # cell, not to the free cell before it (30 % of them did)
    cx, cy = np.rint(wx).astype(int), np.rint(wy).astype(int)
    assert np.mean(ex.grid[cy, cx] == OCCUPIED) > 0.99
    matched = replay(rec, resolution=ex.cell_size, matcher="matched")
    error_px = np.hypot(*(matched.poses[:, :2] - rec.truth[:, :2]).T) / ex.cell_size
    assert np.sqrt(np.mean(error_px ** 2)) < 0.5


def test_a_replay_gated_by_motion_matches_fewer_scans(tmp_path, monkeypatch):
    # the map1 robot turns 5.7 deg or drives 0.6 px a pose: gated at 1 px and 10 deg, a scan is
    # matched every second or third pose, and the pose still holds
    import mars_gym.replay as replay_module

    ex, _, rec = _simulated(tmp_path, 1500)
    calls = []

    def counted(*args):
        calls.append(1)
        return match_scan(*args)

    monkeypatch.setattr(replay_module, "match_scan", counted)
    errors = {}
    for gate in ((0.0, 0.0), (1.0, 10.0)):
        calls.clear()
        result = replay(rec, resolution=ex.cell_size, matcher="matched",
                        pose=pose_preset("matched", match_px=gate[0], match_deg=gate[1]))
        errors[gate] = (len(calls), np.sqrt(np.mean(np.sum((result.poses[:, :2] - rec.truth[:, :2]) ** 2, axis=1))))
    assert errors[(0.0, 0.0)][0] == rec.ranges.shape[0] - 1  # every scan after the first
    assert 0.2 * errors[(0.0, 0.0)][0] < errors[(1.0, 10.0)][0] < 0.6 * errors[(0.0, 0.0)][0]
    assert errors[(1.0, 10.0)][1] / ex.cell_size < 0.5


def test_a_recording_keeps_the_returns_beyond_the_robots_range(tmp_path):
    # the UTM-30LX reaches 30 m, the map1 robot's markers 7.5 m: the log holds what the sensor saw
    ex, _, rec = _simulated(tmp_path, 300, pose="odometry_gyro", sensor="utm30lx")
    assert rec.max_range == pytest.approx(30.0) and ex.sense_range == pytest.approx(600.0)
    robot_range = ex.config.max_range * ex.cell_size
    far = np.isfinite(rec.ranges) & (rec.ranges > robot_range)
    assert far.sum() > 1000 and np.all(rec.ranges[np.isfinite(rec.ranges)] < 30.0)


def test_a_replay_fuses_out_to_its_map_range_and_matches_beyond(tmp_path):
    # the UTM-30LX's log holds returns out to 30 m; the replay fuses them out to the map range
    # (10 m by default, the map1 robot's 7.5 m here, or all) and matches every one
    ex, _, rec = _simulated(tmp_path, 600, pose="odometry_gyro", sensor="utm30lx")
    short = replay(rec, resolution=0.05, sensor="utm30lx", pose="matched_gyro", map_range=7.5, map_share=0.0)
    whole = replay(rec, resolution=0.05, sensor="utm30lx", pose="matched_gyro", map_range=math.inf)

    def farthest_hit(result):  # how far the map's obstacle cells lie from the poses (every tenth)
        rows, cols = np.nonzero(result.grid == OCCUPIED)
        cells = np.stack([result.origin[0] + (cols + 0.5) * 0.05,
                          result.origin[1] + (result.grid.shape[0] - rows - 0.5) * 0.05], axis=1)
        return np.min(np.hypot(*(cells[:, None, :] - result.poses[None, ::10, :2]).transpose(2, 0, 1)), axis=1)

    for result, reach in ((short, 7.5), (whole, 30.0)):
        assert farthest_hit(result).max() < reach + 0.6  # a hit a cell deep, seen from a pose between the tenths
    assert (whole.grid == OCCUPIED).sum() > 1.5 * (short.grid == OCCUPIED).sum()
    # with map_share 0.5 (the default), a hall's scan (fewer than half its 181 beams return within
    # 7.5 m) is fused out to its 91st shortest return, and only such a scan
    within = (rec.ranges < 7.5).sum(axis=1)
    halls = (within < 91) & (np.isfinite(rec.ranges).sum(axis=1) >= 91)
    assert 20 < halls.sum() < rec.ranges.shape[0] - 20
    hall = replay(rec, resolution=0.05, sensor="utm30lx", pose="matched_gyro", map_range=7.5, map_share=0.5)
    reach = np.sort(np.where(np.isfinite(rec.ranges), rec.ranges, np.inf), axis=1)[halls, 90].max()
    assert 7.5 + 0.6 < farthest_hit(hall).max() < reach + 0.6
    assert (short.grid == OCCUPIED).sum() < (hall.grid == OCCUPIED).sum() < (whole.grid == OCCUPIED).sum()
    with pytest.raises(ValueError, match="map_range"):
        replay(rec, resolution=0.05, map_range=-1.0)
    with pytest.raises(ValueError, match=r"map_share must be a share of a scan's beams in \[0, 1\].*1\.5"):
        replay(rec, resolution=0.05, map_share=1.5)


def test_a_matched_run_is_refused_and_the_replay_command_writes_its_files(tmp_path, capsys):
    ex = Explorer("map1", "map1", sensor="lds01", pose="matched")
    recorder = RunRecorder()
    ex.pose_hook = (1, recorder)
    with pytest.raises(ValueError, match="pose 'matched'"):
        ex.reset(np.random.default_rng(0))
    _, _, rec = _simulated(tmp_path, 400, pose="odometry", sensor="lds01")
    assert not np.allclose(rec.truth, rec.odometry)  # the odometry the robot integrated drifts
    out = tmp_path / "replayed"
    assert main(["slam", "replay", str(tmp_path / "run.log"), "--resolution", "0.05", "--out", str(out),
                 "--matcher", "none"]) == 0
    said = capsys.readouterr().out
    assert f"{rec.ranges.shape[0]} scans of 181 beams" in said
    poses = np.loadtxt(out / "poses.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(poses[:, 1:], rec.odometry, atol=1e-5)
    meta = yaml.safe_load((out / "map.yaml").read_text())
    assert meta["image"] == "map.pgm" and meta["resolution"] == 0.05 and (out / "map.pgm").is_file()
    assert main(["slam", "replay", str(tmp_path / "none.log"), "--out", str(out)]) == 2  # named, not raised


def test_a_gyro_log_replayed_with_its_own_noise_model_beats_dead_reckoning(tmp_path, capsys):
    # a Hokuyo on map1 with the heading from a gyro, 3,000 scans: the matched replay stays within
    # a pixel of the truth where dead reckoning drifts (measured 0.06 px against 8.3 px)
    ex, _, rec = _simulated(tmp_path, 3000, pose="odometry_gyro", sensor="utm30lx")
    errors = {}
    for matcher in ("none", "matched"):
        out = tmp_path / matcher
        assert main(["slam", "replay", str(tmp_path / "run.log"), "--out", str(out), "--matcher", matcher,
                     "--sensor", "utm30lx", "--pose", "matched_gyro"]) == 0
        poses = np.loadtxt(out / "poses.csv", delimiter=",", skiprows=1)[:, 1:]
        errors[matcher] = np.sqrt(np.mean(np.sum((poses[:, :2] - rec.truth[:, :2]) ** 2, axis=1))) / ex.cell_size
    assert errors["matched"] < 0.5 < 1.0 < errors["none"]
    assert errors["matched"] < 0.1 * errors["none"]


def test_loop_closure_finds_the_places_a_log_comes_back_to_and_keeps_a_held_pose(tmp_path, capsys):
    # the same gyro log: the matcher holds the pose (0.06 px); the back end's closures, found where
    # the robot comes back, must keep it within half a pixel (measured 0.42 px: its closures are
    # noisier than the matcher's own increments, docs/replay.md)
    ex, _, rec = _simulated(tmp_path, 3000, pose="odometry_gyro", sensor="utm30lx")
    out = tmp_path / "closed"
    assert main(["slam", "replay", str(tmp_path / "run.log"), "--out", str(out), "--sensor", "utm30lx",
                 "--pose", "matched_gyro", "--loop-closure"]) == 0
    assert "loop closures" in capsys.readouterr().out
    poses = np.loadtxt(out / "poses.csv", delimiter=",", skiprows=1)[:, 1:]
    error = np.sqrt(np.mean(np.sum((poses[:, :2] - rec.truth[:, :2]) ** 2, axis=1))) / ex.cell_size
    result = replay(read_carmen(tmp_path / "run.log"), resolution=ex.cell_size, sensor="utm30lx", pose="matched_gyro",
                    loop_closure=True)
    assert result.closures > 10
    assert error < 0.5
    with pytest.raises(ValueError, match="loop_closure needs matcher 'matched'"):
        replay(rec, matcher="none", loop_closure=True)


def test_a_run_written_as_a_rosbag2_reads_back_with_rosbags(tmp_path):
    pytest.importorskip("rosbags")
    from rosbags.highlevel import AnyReader

    from mars_gym.bags import read_bag, write_bag

    ex, rec, _ = _simulated(tmp_path, 600, pose="odometry", sensor="lds01")
    bag = write_bag(rec, tmp_path / "run_bag", grid=ex.grid, resolution=ex.cell_size)
    back = read_bag(bag, truth_topic="/ground_truth")
    assert back.ranges.shape == rec.ranges.shape
    np.testing.assert_array_equal(np.isfinite(back.ranges), np.isfinite(rec.ranges))  # no-returns stay so
    finite = np.isfinite(rec.ranges)
    np.testing.assert_allclose(back.ranges[finite], rec.ranges[finite], rtol=1e-6)  # float32 in LaserScan
    np.testing.assert_allclose(back.odometry, rec.odometry, atol=1e-9)
    np.testing.assert_allclose(back.truth, rec.truth, atol=1e-9)
    np.testing.assert_allclose(back.angles, rec.angles, atol=1e-6)
    with AnyReader([bag]) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        assert topics["/tf"] == "tf2_msgs/msg/TFMessage" and topics["/map"] == "nav_msgs/msg/OccupancyGrid"
        (conn, _, raw), = reader.messages(connections=[c for c in reader.connections if c.topic == "/map"])
        grid = reader.deserialize(raw, conn.msgtype)
    ros = np.asarray(grid.data).reshape(grid.info.height, grid.info.width)[::-1]  # ROS's row 0 is the bottom
    np.testing.assert_array_equal(ros == 100, ex.grid == OCCUPIED)
    assert grid.info.resolution == pytest.approx(ex.cell_size)
    result = replay(back, resolution=ex.cell_size, matcher="none")
    np.testing.assert_allclose(result.poses, rec.odometry, atol=1e-6)
    with pytest.raises(ValueError, match="no topic '/laser'"):
        read_bag(bag, scan_topic="/laser")


def test_every_episode_of_the_env_is_written_as_a_bag(tmp_path):
    pytest.importorskip("rosbags")
    import gymnasium as gym

    from mars_gym.bags import read_bag
    from mars_gym.envs import RecordEpisodeBags

    env = RecordEpisodeBags(gym.make("MarsExplore-v0", map="map3", preset="map3", max_episode_poses=3000),
                            tmp_path / "bags")
    seen = []
    for seed in (0, 1):
        env.reset(seed=seed, options={"pose_hook": (100, lambda e: seen.append(e.poses))})
        done = False
        while not done:
            mask = env.unwrapped.action_masks()
            _, _, terminated, truncated, _ = env.step(int(np.flatnonzero(mask)[0]))
            done = terminated or truncated
    env.close()
    assert [p.name for p in env.written] == ["episode_000000", "episode_000001"]
    first = read_bag(env.written[0], truth_topic="/ground_truth")
    assert first.ranges.shape[0] >= 3000 and first.ranges.shape[1] == 181
    np.testing.assert_allclose(first.truth, first.odometry)  # the exact pose
    assert seen and all(p % 100 == 0 for p in seen)  # the caller's own hook still ran


def test_the_range_step_of_a_log_is_its_precision():
    from mars_gym.replay import range_step

    ranges = np.array([[1.25, 1.5, np.inf], [2.0, 1.25, np.nan]])
    assert range_step(ranges) == 0.01  # at most a centimetre
    assert range_step(np.round(np.linspace(1.0, 1.1, 50), 4)[None]) == pytest.approx(0.002, abs=1e-9)
    assert range_step(np.array([[np.inf, 3.0]])) == 0.0


def test_a_halls_far_wall_is_drawn_between_its_returns():
    # a wall 400 px ahead (the line x = 400) seen by 1-degree beams, and a post nearer, at 100 px
    rel = np.radians(np.arange(-30.0, 31.0))
    readings = 400.0 / np.cos(rel)
    readings[40:43] = 100.0
    returned = np.ones(rel.shape[0], dtype=bool)
    returned[10] = False  # a dropout: no segment across it
    readings[10] = 600.0
    angles, ranges, got = hall_scan(rel, readings, returned, 600.0)
    assert np.all(np.diff(angles) > 0)  # in angle order, the measured beams among them
    assert set(np.round(np.degrees(rel), 6)) <= set(np.round(np.degrees(angles), 6))
    virtual = ~np.isin(np.round(angles, 9), np.round(rel, 9))
    # the joined gaps: neighbours on the wall, not across the dropout or the post's edges
    joined = [b for b in range(60) if b not in (9, 10, 39, 42)]
    assert virtual.sum() == (HALL_BEAMS - 1) * len(joined)
    on_wall = virtual & ((angles < rel[39]) | (angles > rel[42]))
    np.testing.assert_allclose(ranges[on_wall] * np.cos(angles[on_wall]), 400.0, atol=1e-6)
    np.testing.assert_allclose(ranges[virtual & ~on_wall], 100.0, rtol=0.01)  # the post's face, a chord
    assert got[virtual].all() and not got[~virtual & (np.abs(angles - rel[10]) < 1e-12)].any()
