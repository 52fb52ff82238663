"""An imperfect robot (docs/realism.md): the noisy LiDAR, the odometry, the fused map, and the paper's
robot kept pose for pose."""

import math

import gymnasium as gym
import numpy as np
import pytest

import agents
import mars_gym  # noqa: F401  (registers the env)
from mars_gym import World, mapgen
from mars_gym.envs import MarsExploreEnv
from mars_gym.explorer import Explorer
from mars_gym.fusion import (
    HALL_BEAMS,
    LOG_ODDS_HIT,
    LOG_ODDS_MAX,
    LOG_ODDS_SCALE,
    fuse,
    hall_beams,
    hall_reach,
    new_log_odds,
    repair_clearance,
)
from mars_gym.knowledge import FREE, OCCUPIED, UNKNOWN, new_knowledge
from mars_gym.odometry import odometry_step, pose_preset
from mars_gym.raster import clearance, disk_offsets, paint_min
from mars_gym.sensor import NORMALS_PER_BEAM, UNIFORMS_PER_BEAM, sense, sensor_preset

_NO_MOVER = np.zeros(0)  # a static world: no mover for sense() to see


def _corridor(length=60, wall_x=40):
    """A free strip 9 px high with a wall across it at ``wall_x``."""
    free = np.zeros((9, length), dtype=bool)
    free[1:8, 1:wall_x] = True
    return free


def _scans(free, x, y, n_scans, range_sd_px, range_share, dropout, spurious, angle_sd=0.0, seed=0):
    """``n_scans`` one-beam scans straight along the strip; (readings, returned)."""
    truth = free.astype(np.uint8)
    edt = clearance(free)
    rng = np.random.default_rng(seed)
    normals = rng.standard_normal(NORMALS_PER_BEAM * n_scans)
    uniforms = rng.random(UNIFORMS_PER_BEAM * n_scans)
    readings = np.zeros(n_scans)
    returned = np.zeros(n_scans, dtype=bool)
    one = np.zeros(1)
    r, got = np.zeros(1), np.zeros(1, dtype=bool)
    for i in range(n_scans):
        sense(truth, edt, x, y, 0.0, one, 60.0, range_sd_px, range_share, angle_sd, dropout, spurious, normals,
              uniforms, i, r, got, False, _NO_MOVER, _NO_MOVER, 0.0)
        readings[i], returned[i] = r[0], got[0]
    return readings, returned


def test_range_noise_has_the_settings_mean_and_sd():
    free = _corridor()
    x = 5.5  # the wall's first cell is x = 40: the true range is 34.5 px
    readings, returned = _scans(free, x, 4.5, 20_000, range_sd_px=0.4, range_share=0.02, dropout=0.0, spurious=0.0)
    assert returned.all()
    error = readings - 34.5
    expected_sd = 0.4 + 0.02 * 34.5
    assert abs(error.mean()) < 4 * expected_sd / math.sqrt(error.size)
    assert error.std() == pytest.approx(expected_sd, rel=0.03)


def test_dropouts_and_spurious_returns_come_at_their_rates():
    free = _corridor()
    readings, returned = _scans(free, 5.5, 4.5, 40_000, 0.0, 0.0, dropout=0.1, spurious=0.05)
    short = returned & (readings < 34.5 - 1e-9)
    # a spurious return comes first (chance 0.05); a dropout takes 0.1 of the rest
    assert short.mean() == pytest.approx(0.05, abs=0.005)
    assert (~returned).mean() == pytest.approx(0.95 * 0.1, abs=0.006)
    assert np.all(readings[short] >= 0.0)
    exact = returned & ~short
    assert np.allclose(readings[exact], 34.5)


def test_the_ideal_sensor_reads_the_exact_range_and_a_range_past_the_limit_returns_nothing():
    free = _corridor()
    readings, returned = _scans(free, 5.5, 4.5, 10, 0.0, 0.0, 0.0, 0.0)
    assert returned.all() and np.allclose(readings, 34.5)
    truth, edt = free.astype(np.uint8), clearance(free)
    r, got = np.zeros(1), np.zeros(1, dtype=bool)
    sense(truth, edt, 5.5, 4.5, 0.0, np.zeros(1), 20.0, 0.0, 0.0, 0.0, 0.0, 0.0, np.zeros(2), np.ones(3), 0, r, got,
          False, _NO_MOVER, _NO_MOVER, 0.0)
    assert not got[0] and r[0] == 20.0


def test_odometry_drift_grows_with_the_distance_driven():
    """Dead reckoning of a straight drive, over many runs: the belief's spread grows with the
    distance (a random walk in position, fed by a random walk in heading)."""
    rng = np.random.default_rng(3)
    runs, poses, step = 400, 2000, 0.3
    spread = {}
    ends = np.zeros((runs, 2, 2))
    for r in range(runs):
        normals = rng.standard_normal(4 * poses)
        x = y = th = 0.0
        for k in range(poses):
            x, y, th = odometry_step(x, y, th, step, 0.0, 0.0, 0.05, 0.02 * 0.05, 0.05, 0.0, 0.01, normals, 4 * k)
            if k + 1 == poses // 4:
                ends[r, 0] = (x - step * (k + 1), y)
        ends[r, 1] = (x - step * poses, y)
    for i, name in enumerate(("quarter", "whole")):
        spread[name] = float(np.sqrt((ends[:, i] ** 2).sum(axis=1).mean()))
    # no bias across the way (along it, a heading error can only shorten the drive: cos < 1)
    assert abs(ends[:, 1, 1].mean()) < 3 * ends[:, 1, 1].std() / math.sqrt(runs)
    assert ends[:, 1, 0].mean() <= 0.0
    assert spread["whole"] > 2.0 * spread["quarter"]  # at least the square root of 4, heading error on top


def test_a_blocked_or_still_robot_reports_no_translation():
    x, y, th = odometry_step(1.0, 2.0, 0.3, 0.0, 0.0, 0.0, 0.05, 0.001, 0.05, 0.0, 0.01, np.ones(4), 0)
    assert (x, y, th) == (1.0, 2.0, 0.3)


def _one_beam_world(width=30):
    grid, d2 = new_knowledge((5, width))
    log_odds = new_log_odds((5, width))
    tally = np.ones((5, width), dtype=np.uint8) * 3
    counts = np.zeros(3, dtype=np.int64)
    blocks = np.full((1, 1), 5 * width, dtype=np.int32)
    ox, oy, od2 = disk_offsets(3.0)
    order = np.argsort(od2, kind="stable")
    return grid, d2, log_odds, tally, counts, blocks, (ox[order], oy[order], od2[order])


def _fuse(world, readings, returned, angles, guard=True, drops=True, max_range=20.0, pose_sd=0.0, range_sd=0.0,
          angle_sd=0.0, starts=()):
    grid, d2, log_odds, tally, counts, blocks, (ox, oy, od2) = world
    n = len(angles)
    end_x, end_y, beam_free = np.zeros(n, np.int64), np.zeros(n, np.int64), np.zeros(n, bool)
    fuse(grid, log_odds, d2, 0.5, 2.5, 0.0, np.asarray(angles, float), np.asarray(readings, float),
         np.asarray(returned, bool), np.asarray(starts, float), max_range, guard, drops, False, range_sd, 0.0,
         pose_sd, angle_sd, end_x, end_y, beam_free, ox, oy, od2, tally, counts, blocks, 100)
    return beam_free, end_x


def test_a_head_on_return_misses_every_cell_before_its_hit_however_uncertain():
    world = _one_beam_world()
    _fuse(world, [9.5], [True], [0.0], pose_sd=0.3, range_sd=0.3, angle_sd=0.01)  # ends on cell 10's face
    grid = world[0]
    # the hit is half a cell deep (two sds, capped): wall cell 10; an error across a head-on beam
    # does not move its end along it, so no cell before the hit is spared
    assert grid[2, 10] == OCCUPIED and np.all(grid[2, :10] == FREE)


def test_a_return_beyond_the_robots_range_is_fused_as_out_of_range():
    # a sensor that reaches further than the robot's mS (a UTM-30LX's 30 m on the map2 robot's
    # 3.5 m): the return at 25 px counts for the scan matcher only; the map is freed out to the
    # robot's range, hit nowhere, and the beam proposes its marker as the paper's out-of-range beam
    world = _one_beam_world()
    beam_free, end_x = _fuse(world, [25.0], [True], [0.0], max_range=20.0)
    grid = world[0]
    assert beam_free[0] and end_x[0] == 20
    assert np.all(grid[2, :21] == FREE) and np.all(grid[2, 21:] == UNKNOWN)
    # a no-return beam beside it is still guarded: it clears no further than its neighbours reach
    world = _one_beam_world()
    beam_free, _ = _fuse(world, [12.0, 20.0, 12.0], [True, False, True], [-0.01, 0.0, 0.01])
    assert not beam_free[1]
    # and one between two returns beyond the range is trusted: its neighbours reach past mS
    world = _one_beam_world()
    beam_free, _ = _fuse(world, [25.0, 20.0, 25.0], [True, False, True], [-0.01, 0.0, 0.01])
    assert beam_free.all()


def test_the_matcher_reads_the_sensors_whole_range():
    # the map2 robot's 3.5 m against the UTM-30LX's 30 m: the same sensor noise and gyro, the
    # matcher given returns beyond the robot's range (1.37 px against 0.04 px RMS over 6,000 poses)
    settings = dict(sensor="utm30lx", pose="matched_gyro")
    short = _msp_on_generated("cave", 101, 6000, sensor_settings={"max_range_m": 0.0}, **settings)
    whole = _msp_on_generated("cave", 101, 6000, **settings)
    assert whole["pose_error_rms_px"] < 0.3 and short["pose_error_rms_px"] > 1.0


def test_a_beam_walked_from_its_start_leaves_the_cells_before_it_alone():
    # the halls' map walks a beam over its last cells only: a return at 12.2 px walked from 6 px
    # frees cells 6-11 and hits 12, as the whole walk does there; a dropout whose neighbours return
    # before its start fuses nothing
    world = _one_beam_world()
    _fuse(world, [12.2], [True], [0.0], starts=[6.0])
    whole = _one_beam_world()
    _fuse(whole, [12.2], [True], [0.0])
    assert np.all(world[0][2, :6] == UNKNOWN) and np.array_equal(world[0][2, 6:], whole[0][2, 6:])
    assert world[0][2, 12] == OCCUPIED and np.all(world[0][2, 6:12] == FREE)
    world = _one_beam_world()
    beam_free, end_x = _fuse(world, [4.0, 20.0, 4.0], [True, False, True], [-0.01, 0.0, 0.01], starts=[8.0] * 3)
    assert not beam_free[1] and end_x[1] == -1 and world[2][2].max() > 0  # only the returns' hits


def test_a_halls_scan_is_fused_out_to_the_return_that_makes_up_the_share():
    # 10 beams, a map range of 100 px: a scan with fewer than 5 returns within it is a hall, fused
    # just past its 5th shortest return (at most the sensor's 600 px); any other keeps 100 px
    returned = np.ones(10, dtype=bool)
    hall = np.array([50.0, 60, 70, 150, 160, 170, 180, 190, 200, 700])
    assert hall_reach(hall, returned, 100.0, 600.0, 5) == pytest.approx(161.0)
    assert hall_reach(hall, returned, 100.0, 150.0, 5) == pytest.approx(150.0)
    room = np.array([50.0, 60, 70, 80, 90, 170, 180, 190, 200, 700])
    assert hall_reach(room, returned, 100.0, 600.0, 5) == 100.0
    assert hall_reach(hall, returned, 100.0, 600.0, 0) == 100.0  # the rule off
    few = returned.copy()
    few[4:] = False  # 4 returns only: too few to tell a hall
    assert hall_reach(hall, few, 100.0, 600.0, 5) == 100.0


def test_the_matcher_maps_a_halls_far_walls_that_g_leaves_unknown():
    # a square hall 520 px wide, the map1 robot (mS 150 px) in its middle with a UTM-30LX (600 px):
    # after the first look round G has no wall (all lie 258 px away or more), the halls' map has
    # the middle of all four (out to the median return), and with hall_share 0 there is none (G
    # stands in)
    gray = np.zeros((520, 520), dtype=np.uint8)
    gray[2:-2, 2:-2] = 255
    world = World.from_image(gray, name="hall")
    start = (260.5, 260.5, 0.0)
    ex = Explorer(world, "map1", sensor="utm30lx", pose="matched_gyro")
    ex.reset(np.random.default_rng(0), start=start)
    halls = ex._halls.grid
    assert halls is not ex.grid and not (ex.grid == OCCUPIED).any()
    walls = (halls == OCCUPIED) & ~world.free
    assert (halls == OCCUPIED).sum() > 1000 and walls.sum() >= 0.95 * (halls == OCCUPIED).sum()
    for side in (walls[:, :10].any(axis=1), walls[:, -10:].any(axis=1), walls[:10].any(axis=0),
                 walls[-10:].any(axis=0)):
        assert side[200:320].all()
    off = Explorer(world, "map1", sensor="utm30lx", pose=pose_preset("matched_gyro", hall_share=0.0))
    off.reset(np.random.default_rng(0), start=start)
    assert off._halls.grid is off.grid


def test_a_lone_return_stays_out_of_the_halls_map():
    # five beams 1 deg apart: the third returns from 30 px in front of the wall the others see at
    # 300 px, a spurious return; the speckle filter leaves it out, and keeps the wall's returns and
    # the beams drawn between them
    rel = np.radians(np.arange(5.0))
    readings = np.array([300.0, 301.0, 30.0, 302.0, 303.0])
    returned = np.ones(5, dtype=bool)
    out = [np.zeros(5 * HALL_BEAMS) for _ in range(2)] + [np.zeros(5 * HALL_BEAMS, dtype=bool),
                                                          np.zeros(5 * HALL_BEAMS)]
    m_all = hall_beams(rel, readings, returned, 600.0, 0.0, 6.0, False, *out)
    assert 30.0 in out[1][:m_all]
    m = hall_beams(rel, readings, returned, 600.0, 0.0, 6.0, True, *out)
    assert m == m_all - 1 and 30.0 not in out[1][:m]
    assert {300.0, 301.0, 302.0, 303.0} <= set(out[1][:m])


def test_the_speckle_filter_keeps_spurious_returns_out_of_a_halls_map():
    # the square hall above under a LiDAR with 2 % spurious returns: each that lands beyond mS was
    # a wall of the halls' map for good, since no later beam walks the cells before a tail
    gray = np.zeros((520, 520), dtype=np.uint8)
    gray[2:-2, 2:-2] = 255
    world = World.from_image(gray, name="hall")
    cells = {}
    for speckle in (False, True):
        ex = Explorer(world, "map1", sensor=sensor_preset("utm30lx", spurious=0.02),
                      pose=pose_preset("matched_gyro", hall_speckle=speckle))
        ex.reset(np.random.default_rng(0), start=(260.5, 260.5, 0.0))
        walls = ex._halls.grid == OCCUPIED
        cells[speckle] = (int((walls & world.free).sum()), int((walls & ~world.free).sum()))
    assert cells[False][0] > 100 and cells[True][0] < 0.2 * cells[False][0]  # measured 235 and 30
    assert cells[True][1] == cells[False][1]  # the walls as they were


def test_noisy_ranges_leave_the_wall_where_it_is():
    # a wall at x = 10 seen head-on 300 times with a range sd of 0.4 px: the wall cell is
    # occupied and the cell before it free (a band of unmissed cells before each end, as the
    # fusion had, left cell 9 more often hit than missed: walls grew towards the robot)
    world = _one_beam_world()
    rng = np.random.default_rng(3)
    for reading in 9.5 + 0.4 * rng.standard_normal(300):
        _fuse(world, [reading], [True], [0.0], range_sd=0.4)
    assert world[0][2, 10] == OCCUPIED and np.all(world[0][2, :10] == FREE)


def _msp_on_generated(family, seed, poses, **env_options):
    """The metrics of MSP with the completion check on a generated 300 x 400 map (one no reported
    table uses), map2 robot, start seed 0, for ``poses`` poses at most."""
    world = World.from_image(mapgen.generate(family, 300, 400, seed=seed, style="map2"), name=f"{family}{seed}")
    agent = agents.make("msp")
    env = MarsExploreEnv(map=world, preset="map2", completion_check=True, max_episode_poses=poses,
                         **env_options, **agent.env_options)
    agents.run_episode(agent, env, seed=0)
    return env.unwrapped.metrics()


def test_a_jittered_beam_along_a_wall_does_not_carve_it():
    # the matched pose with exact odometry and a LiDAR whose only error is 0.25 deg of beam jitter:
    # without the graze band from the jitter (cot(incidence) x range x jitter) the beams along the
    # walls carved them and the pose slid 59 px within 3,000 poses
    exact_odometry = dict(turn_per_turn=0.0, turn_per_metre=0.0, forward_per_metre=0.0, sideways_per_metre=0.0)
    m = _msp_on_generated("cave", 100, 2000, sensor="ideal", sensor_settings={"angle_sd_deg": 0.25},
                          pose="matched", pose_settings=exact_odometry)
    assert m["poses"] == 2000 and m["pose_error_rms_px"] < 0.3


def test_a_short_reading_gives_its_hit_to_the_wall_not_to_the_cell_before_it():
    # an exact range ends on the face of its wall's cell, so a reading short by any noise at all
    # ends in the free cell before it; its hit goes half a cell deeper (two sds of the range)
    ex = Explorer("map2", "map2", sensor=sensor_preset("lms200", max_range_m=0.0))  # 0.1 px range sd
    ex.reset(np.random.default_rng(0))
    ex.run(lambda e: int(e.markers().ids[np.argmin(e.markers().distance)]), max_poses=2000)
    occupied = ex.grid == OCCUPIED
    assert occupied.sum() > 300
    assert (occupied & ex.world.free).sum() < 0.05 * occupied.sum()  # was 42 %: walls two cells thick


def test_a_wall_hit_ten_times_and_missed_once_by_a_dropout_stays_occupied():
    world = _one_beam_world()
    grid, log_odds = world[0], world[2]
    for _ in range(10):
        _fuse(world, [9.5], [True], [0.0])  # the return lies in cell x = 10
    assert grid[2, 10] == OCCUPIED and log_odds[2, 10] / LOG_ODDS_SCALE == pytest.approx(LOG_ODDS_MAX, abs=1 / 64)
    assert np.all(grid[2, :10] == FREE) and grid[2, 11] == UNKNOWN
    beam_free, _ = _fuse(world, [20.0], [False], [0.0], guard=False)  # a dropout, trusted as out of range
    assert grid[2, 10] == OCCUPIED  # one miss against ten hits
    assert beam_free[0]  # unguarded, it even proposes a marker behind the wall: the trap
    world = _one_beam_world()
    for _ in range(10):
        _fuse(world, [9.5], [True], [0.0])
    beam_free, _ = _fuse(world, [20.0], [False], [0.0], guard=True)
    assert world[0][2, 10] == OCCUPIED and world[0][2, 11] == UNKNOWN  # the guard clears nothing past the wall
    assert not beam_free[0]  # and places no marker


def test_a_dropout_beside_returns_clears_no_further_than_they_reach():
    world = _one_beam_world()
    angles = [-0.01, 0.0, 0.01]
    beam_free, end_x = _fuse(world, [9.5, 20.0, 9.5], [True, False, True], angles, guard=True, drops=True)
    assert not beam_free[1] and end_x[1] <= 10
    assert world[0][2, 12] == UNKNOWN


def test_a_cell_seen_free_often_enough_becomes_free_and_unknown_before():
    world = _one_beam_world()
    grid = world[0]
    assert grid[2, 5] == UNKNOWN
    _fuse(world, [4.5], [True], [0.0])  # a (spurious) return in cell 5
    assert grid[2, 5] == OCCUPIED
    turned = None
    for i in range(1, 8):
        _fuse(world, [15.5], [True], [0.0])  # beams that pass it
        if grid[2, 5] == FREE:
            turned = i
            break
    # one hit (+0.85) needs four misses (-0.41 each) to fall to one miss from unknown (-0.41)
    assert turned == 4
    assert world[1][2, 5] > 0  # its clearance was repaired: no obstacle at distance 0 any more


def test_repair_clearance_equals_painting_from_scratch():
    rng = np.random.default_rng(7)
    shape = (40, 50)
    ox, oy, od2 = disk_offsets(6.0)
    order = np.argsort(od2, kind="stable")
    ox, oy, od2 = ox[order], oy[order], od2[order]
    grid = np.where(rng.random(shape) < 0.08, OCCUPIED, FREE).astype(np.uint8)

    def painted(g):
        _, d2 = new_knowledge(shape)
        for cy, cx in np.argwhere(g == OCCUPIED):
            paint_min(d2, cx, cy, ox, oy, od2)
        return d2

    d2 = painted(grid)
    for cy, cx in np.argwhere(grid == OCCUPIED)[::3]:
        grid[cy, cx] = FREE
        repair_clearance(grid, d2, cx, cy, ox, oy, od2)
    assert np.array_equal(d2, painted(grid))


def test_the_fused_map_of_an_ideal_sensor_is_the_papers_map():
    """With the ideal sensor and error-free odometry the fused loop (sense, odometry, fuse) runs the
    paper's episode: the same poses and the same G as the exact kernel. (The odometry's turn-drive-
    turn decomposition rounds in the last bits, 1e-13 px after a thousand poses, so that a tie in a
    later decision may break the other way: the comparison stops at 1,000 poses.)"""
    still = pose_preset("odometry", turn_per_turn=0.0, turn_per_metre=0.0, forward_per_metre=0.0,
                        sideways_per_metre=0.0)
    runs = []
    for pose in ("exact", still):
        ex = Explorer("map2", "map2", pose=pose)
        ex.reset(np.random.default_rng(0))
        assert ex.realism == (pose != "exact")

        def nearest(e):
            v = e.markers()
            return int(v.ids[np.argmin(v.distance)])

        ex.run(nearest, max_poses=1000)
        runs.append((ex.trajectory, ex.grid.copy(), ex.metrics()))
    (traj_a, grid_a, m_a), (traj_b, grid_b, m_b) = runs
    assert np.allclose(traj_a, traj_b, atol=1e-9)
    assert np.array_equal(grid_a, grid_b)
    assert m_b["occupied_precision"] == 1.0 and m_b["false_free"] == 0.0 and m_b["pose_error_rms_px"] < 1e-9


def test_a_noisy_robot_reports_its_maps_quality_and_keeps_its_counters():
    env = gym.make("MarsExplore-v0", map="map2", sensor="lds01", pose="odometry")
    _, info = env.reset(seed=1)
    for key in ("occupied_precision", "occupied_recall", "false_free", "pose_error_rms_px", "collisions",
                "false_markers", "lost"):
        assert key in info
    ex = env.unwrapped.explorer
    assert ex.realism and ex.cell_size == 0.05
    for _ in range(5):
        _, _, terminated, truncated, info = env.step(0)
        if terminated or truncated:
            break
    m = ex.metrics()
    # the counters the fused loop keeps agree with G
    assert int(ex.counts[0]) == int(np.count_nonzero(ex.grid != UNKNOWN))
    assert int(ex.counts[1]) == int(np.count_nonzero((ex.grid == FREE) & ex.observable))
    assert 0.0 <= m["false_free"] <= 1.0 and 0.0 <= m["occupied_precision"] <= 1.0
    assert m["pose_error_rms_px"] > 0.0  # dead reckoning drifts
    assert np.allclose(ex.true_trajectory[0], ex.trajectory[0])  # both start at the true start


def test_the_same_seed_gives_the_same_noisy_episode():
    def episode():
        env = gym.make("MarsExplore-v0", map="map2", sensor="rplidar_a1", pose="odometry")
        env.reset(seed=4)
        for _ in range(3):
            env.step(0)
        return env.unwrapped.explorer.true_trajectory, env.unwrapped.explorer.trajectory

    a, b = episode(), episode()
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


@pytest.mark.parametrize("kwargs, message", [
    ({"sensor": "lidar9000"}, "unknown sensor preset"),
    ({"sensor_settings": {"range_sd": -0.1}}, "range_sd must be >= 0"),
    ({"sensor_settings": {"dropout": 1.0}}, "dropout must lie in [0, 1)"),
    ({"sensor_settings": {"max_range_m": -3.0}}, "max_range_m must be >= 0 (metres"),
    ({"sensor_settings": {"beams": 3}}, "unknown sensor parameter"),
    ({"pose": "gps"}, "unknown pose setting"),
    ({"pose_settings": {"match_every": 0}}, "match_every must be an integer >= 1"),
    ({"pose_settings": {"hall_share": 1.5}}, "hall_share must be a share of a scan's beams in [0, 1]"),
    ({"pose_settings": {"match_px": 0.5, "match_deg": 0.0}}, "match_px and match_deg gate the matcher together"),
    ({"pose_settings": {"match_px": -0.5}}, "match_px must be a number >= 0"),
    ({"cell_size": 0.0}, "cell_size must be a number of metres per pixel > 0"),
    ({"cell_size": -1}, "cell_size"),
])
def test_bad_realism_settings_are_named_before_any_work(kwargs, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("(", r"\(").replace(")", r"\)")):
        gym.make("MarsExplore-v0", **kwargs)


def test_presets_cite_their_hardware_and_ideal_is_exact():
    assert sensor_preset("ideal").ideal
    for name in ("lds01", "rplidar_a1", "utm30lx", "lms200"):
        assert not sensor_preset(name).ideal
    assert sensor_preset("lds01", dropout=0.05).key() == "lds01(dropout=0.05)"
    assert sensor_preset("lds01").key() == "lds01"
    # the datasheet ranges: 3.5 m, 12 m, 30 m, 80 m; the ideal sensor reaches the robot's mS
    assert [sensor_preset(n).max_range_m for n in ("ideal", "lds01", "rplidar_a1", "utm30lx", "lms200")] == [
        0.0, 3.5, 12.0, 30.0, 80.0]
    assert pose_preset("matched").mode == "matched"
    assert LOG_ODDS_HIT == pytest.approx(math.log(0.7 / 0.3))


def test_the_covariance_propagation_matches_the_odometrys_spread():
    from mars_gym.odometry import propagate_covariance

    cfg = pose_preset("odometry")
    trans, turned, steps, runs = 1.0, 0.05, 60, 3000
    args = (cfg.turn_per_turn, cfg.turn_per_metre * 0.05, cfg.forward_per_metre, 0.0, cfg.sideways_per_metre)
    rng = np.random.default_rng(3)
    ends = np.zeros((runs, 3))
    for i in range(runs):
        x = y = th = 0.0
        normals = rng.standard_normal(4 * steps)
        for k in range(steps):
            x, y, th = odometry_step(x, y, th, trans, 0.0, turned, *args, normals, 4 * k)
        ends[i] = x, y, th
    cov = np.zeros((3, 3))
    th = 0.0
    for _ in range(steps):
        propagate_covariance(cov, th, trans, turned, *args)
        th += turned
    measured = np.cov(ends.T)
    # the EKF's linearised covariance against 3,000 dead-reckoned runs: within sampling error
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), np.sqrt(np.diag(measured)), rtol=0.1)


def test_the_scan_matcher_corrects_an_offset_prediction_against_an_exact_map():
    from mars_gym.scan_matching import match_scan

    ex = Explorer("map1", "map1", sensor="ideal", pose="exact")
    ex.reset(np.random.default_rng(0))  # the initial rotation: a full view of the start room
    x, y, th = ex.pose
    n = ex.rel_angles.shape[0]
    weights, inlier = np.zeros(n), np.zeros(n, dtype=bool)
    returned = ex.readings < ex.config.max_range
    for dx, dy, dth in [(0.4, -0.3, 0.0), (-0.2, 0.2, 0.01), (0.0, 0.0, -0.015)]:
        cov = np.diag([1.0, 1.0, 0.03 ** 2])  # a loose prior: the scan must do the work
        mx, my, mth, matched = match_scan(ex.grid, ex.grid, x + dx, y + dy, th + dth, ex.rel_angles, ex.readings,
                                          returned, weights, inlier, cov, 1.0, math.radians(1), 0.5,
                                          math.radians(0.25), 3, 0.3, 0.0, 0.0, 0.1, math.radians(0.1))
        assert matched and inlier.sum() > 20
        assert math.hypot(mx - x, my - y) < 0.05 and abs(mth - th) < 2e-3
        assert cov[0, 0] < 0.25 and cov[1, 1] < 0.25  # tighter than the loose prior (1 px^2) it replaced


def test_matching_with_exact_odometry_increments_keeps_the_pose():
    ex = Explorer("map2", "map2", sensor="ideal", pose=pose_preset(
        "matched", turn_per_turn=0.0, turn_per_metre=0.0, forward_per_metre=0.0, sideways_per_metre=0.0))
    ex.reset(np.random.default_rng(0))
    ex.run(lambda e: int(e.markers().ids[np.argmin(e.markers().distance)]), max_poses=3000)
    assert ex.metrics()["pose_error_rms_px"] < 0.2


def test_with_a_gyros_heading_matching_holds_the_pose_that_dead_reckoning_loses():
    # a Hokuyo on a generated warehouse, 6,000 poses of MSP: the matched pose stays within a pixel
    # where dead reckoning with the same odometry drifts (measured 0.08 px against 5.6 px)
    errors = {pose: _msp_on_generated("warehouse", 101, 6000, sensor="utm30lx", pose=pose)["pose_error_rms_px"]
              for pose in ("odometry_gyro", "matched_gyro")}
    assert pose_preset("matched_gyro").turn_per_turn == pytest.approx(0.1 * pose_preset("matched").turn_per_turn)
    assert errors["matched_gyro"] < 1.0 < errors["odometry_gyro"]
    assert errors["matched_gyro"] < 0.2 * errors["odometry_gyro"]


def test_the_matcher_runs_once_the_belief_has_moved_or_turned_far_enough():
    # the map3 robot drives 0.1 px or turns 2.9 deg a pose: gated at 0.5 px and 2 deg, a pose that
    # drives straight on is matched one time in five or six, a turn in place at about every pose
    world = World.from_image(mapgen.generate("office", 200, 300, seed=100, style="map3"), name="office100")
    for gate in ((0.0, 0.0), (0.5, 2.0)):
        ex = Explorer(world, "map3", sensor="utm30lx", pose=pose_preset("matched_gyro", match_px=gate[0],
                                                                         match_deg=gate[1]))
        tried = []
        ex.pose_hook = (1, lambda e, tried=tried: tried.append(e._st.match_tried))  # after poses 1, 2, ...
        ex.reset(np.random.default_rng(0))
        ex.run(lambda e: int(e.markers().ids[np.argmin(e.markers().distance)]), max_poses=6000)
        matched = np.diff(np.array([0] + tried)) > 0
        step = np.diff(ex.true_trajectory, axis=0)[:len(matched)]
        turn = np.abs(np.angle(np.exp(1j * step[:, 2])))
        straight = (turn < np.radians(0.5)) & (np.hypot(step[:, 0], step[:, 1]) > 0.09)
        in_place = turn > np.radians(2.5)
        assert straight.sum() > 100 and in_place.sum() > 1000
        if gate == (0.0, 0.0):
            assert matched.all()
        else:
            assert matched[in_place].mean() > 0.9  # (not where the turn reverses: the net turn counts)
            assert 0.1 < matched[straight].mean() < 0.25  # 5 or 6 poses of 0.1 px (rounding), and the fits move it
    assert ex.metrics()["pose_error_rms_px"] < 0.2


def test_the_trajectory_log_and_the_final_map_show_the_truth_beside_the_belief(tmp_path):
    import cv2

    from mars_gym.render import FALSE_FREE, MISSED, write_final_map
    from mars_gym.trajectory import TrajectoryRecorder

    ex = Explorer("map1", "map1", sensor="lds01", pose="odometry")
    recorder = TrajectoryRecorder()
    ex.pose_hook = (1, recorder)
    ex.reset(np.random.default_rng(2))
    ex.run(lambda e: int(e.markers().ids[np.argmin(e.markers().distance)]), max_poses=4000)
    log = recorder.frame()
    assert {"x", "y", "theta", "true_x", "true_y", "true_theta"} <= set(log)
    k = log["pose"].to_numpy()
    np.testing.assert_allclose(log[["true_x", "true_y", "true_theta"]].to_numpy(), ex.true_trajectory[k])
    drift = np.hypot(log["x"] - log["true_x"], log["y"] - log["true_y"])
    assert drift.iloc[0] == 0.0 and drift.iloc[-1] > 0.0  # dead reckoning leaves the truth
    false_free, missed = ex.map_errors()
    assert false_free.any() and missed.any()
    image = cv2.cvtColor(cv2.imread(str(write_final_map(ex, tmp_path / "final.png"))), cv2.COLOR_BGR2RGB)
    for mask, colour in ((false_free, FALSE_FREE), (missed & ~false_free, MISSED)):  # false free drawn on top
        assert (image[mask] == colour).all(axis=1).all()  # each mistake in its own colour
    plain = cv2.imread(str(write_final_map(ex, tmp_path / "plain.png", errors=False)))
    assert not (cv2.cvtColor(plain, cv2.COLOR_BGR2RGB) == FALSE_FREE).all(axis=2).any()


def test_summary_keeps_an_imperfect_robots_runs_apart_with_their_accuracy():
    from mars_gym.evaluation.report import COLUMNS, summary_markdown

    def row(seed, sensor, pose, poses, precision):
        r = dict.fromkeys(COLUMNS, "0")
        r.update(map="map1", map_digest="abc", map_set="maps", agent="msp", seed=str(seed), sensor=sensor, pose=pose,
                 movers="static",
                 poses=str(poses), completeness="99.5", occupied_precision=str(precision), occupied_recall="0.99",
                 false_free="0.0005", pose_error_rms_px="0.7", collisions="1", false_markers="3", error="")
        return r

    rows = [row(s, "ideal", "exact", 1000 + s, 1.0) for s in range(3)]
    rows += [row(s, "lds01", "matched", 1100 + s, 0.97) for s in range(3)]
    text = summary_markdown(rows, ["msp"], reference="msp")
    ideal = next(line for line in text.splitlines() if line.startswith("| map1 | msp | 3 |"))
    noisy = next(line for line in text.splitlines() if line.startswith("| map1 | msp@lds01+matched | 3 |"))
    assert "| 1.000 | 0.990 | 0.050 | 0.70 | 1.0 | 3 |" in ideal
    assert "| 0.970 | 0.990 | 0.050 | 0.70 | 1.0 | 3 |" in noisy
    # the imperfect robot's poses paired with the paper's robot's, seed for seed
    paired = next(line for line in text.splitlines() if line.startswith("| maps | msp@lds01+matched |"))
    assert "| 1 | 3 | 1.100 |" in paired


def test_a_lost_robot_ends_its_episode_even_with_the_completion_check():
    # a belief that leaves the map (a matcher that lost the pose): the completion check must not go on
    ex = Explorer("map1", "map1", sensor="rplidar_a1", pose="odometry", completion_check=True)
    ex.reset(np.random.default_rng(0))
    k = ex.poses
    ex.px[k] -= ex.world.shape[1]  # the belief jumps a map's width off to the left
    ex.run(lambda e: int(e.markers().ids[np.argmin(e.markers().distance)]), max_poses=300_000)
    assert ex.lost and ex.done and ex.metrics()["lost"]
    assert ex.poses == k + 1  # it ended at the first pose after its belief left the map
    assert ex.trajectory[-1, 0] < 0 and (ex.trajectory[:k, 0] >= 0).all()


def test_the_speed_benchmark_times_the_robots_in_turns(monkeypatch):
    """``simulator_speed.measure_robots``: one row per robot in order, each robot's timed runs
    interleaved with the others' (a drift of the machine's speed falls on all alike)."""
    from mars_gym import simulator_speed

    order = []
    run = Explorer.run

    def logged(self, choose, max_poses=1_000_000):
        order.append((self.sensor.name, self.pose_config.name, max_poses))
        return run(self, choose, max_poses=max_poses)

    monkeypatch.setattr(Explorer, "run", logged)
    robots = [("ideal", "exact", "static"), ("lds01", "odometry", "static")]
    rows = simulator_speed.measure_robots("map3", robots, max_poses=300, repeats=2)
    timed = [(s, p) for s, p, n in order if n == 300]
    assert timed == [("ideal", "exact"), ("lds01", "odometry")] * 2
    assert [r["poses"] for r in rows] == [300, 300]
    assert all(r["poses_per_s"] > 0 for r in rows)
    assert rows[0]["pose_error_rms_px"] == 0.0 < rows[1]["pose_error_rms_px"]


def test_a_head_on_return_whose_incidence_rounds_above_one_still_misses_its_cells():
    # two neighbours at the same range make a wall square to the middle beam: its incidence's sine is
    # 1, which rounding can put a hair above (then sqrt(1 - sin^2) is NaN, and the beam missed no cell)
    delta, r = 0.5, 10.0

    def raw_sine(phi):
        a = (r * math.cos(phi - delta), r * math.sin(phi - delta))
        b = (r * math.cos(phi + delta), r * math.sin(phi + delta))
        wx, wy = b[0] - a[0], b[1] - a[1]
        return abs(wx * math.sin(phi) - wy * math.cos(phi)) / math.hypot(wx, wy)

    phi = next(p for p in np.linspace(0.1, 1.4, 400) if raw_sine(p) > 1.0)
    size = 41
    grid, d2 = new_knowledge((size, size))
    log_odds = new_log_odds((size, size))
    ox, oy, od2 = disk_offsets(3.0)
    order = np.argsort(od2, kind="stable")
    end_x, end_y, beam_free = np.zeros(3, np.int64), np.zeros(3, np.int64), np.zeros(3, bool)
    x = y = 20.5
    fuse(grid, log_odds, d2, x, y, 0.0, np.array([phi - delta, phi, phi + delta]), np.full(3, r),
         np.ones(3, bool), np.zeros(0), 20.0, True, True, False, 0.0, 0.0, 0.3, 0.0, end_x, end_y, beam_free,
         ox[order], oy[order], od2[order], np.full((size, size), 3, np.uint8), np.zeros(3, np.int64),
         np.full((1, 1), size * size, np.int32), 64)
    along = [grid[int(y + t * math.sin(phi)), int(x + t * math.cos(phi))] for t in np.arange(0.5, r - 1.0, 0.25)]
    assert all(v == FREE for v in along)
    assert grid[int(y + (r + 0.25) * math.sin(phi)), int(x + (r + 0.25) * math.cos(phi))] == OCCUPIED
