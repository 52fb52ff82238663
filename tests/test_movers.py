"""People walking through the map (docs/movers.md): where they walk, what the LiDAR and the fused
map make of them, and that the static world stays the paper's."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import mars_gym  # noqa: F401  (registers the env)
from mars_gym.explorer import Explorer
from mars_gym.fusion import fuse_exact_scan, new_log_odds
from mars_gym.knowledge import FREE, OCCUPIED, new_knowledge
from mars_gym.movers import MOVER_PRESETS, disc_range, mover_preset
from mars_gym.raster import disk_offsets


def _msp(e):
    return int(e.markers().ids[np.argmin(e.markers().distance)])


def _record_movers(explorer, poses, every=1):
    """Run MSP for ``poses`` poses; the movers' and the robot's true positions after every pose."""
    movers, robot = [], []

    def hook(e):
        movers.append(e.mover_positions)
        robot.append(e.true_pose[:2])

    explorer.pose_hook = (every, hook)
    while explorer.poses < poses and not explorer.done:
        if explorer.target_id == -1:
            explorer.set_target(_msp(explorer))
        explorer.advance(poses - explorer.poses)
    return np.stack(movers), np.array(robot)


def test_movers_keep_to_free_space_and_their_speed_bounds():
    ex = Explorer("map2", "map2", movers=mover_preset("office", count=6, pause_min=0, pause_max=40))
    ex.reset(np.random.default_rng(0))
    movers, _ = _record_movers(ex, 4000)
    crowd, speed = ex.crowd, ex.config.speed_px
    cfg = ex.movers_config
    assert movers.shape[1] == 6
    assert np.all((crowd.speed >= cfg.speed_min * speed) & (crowd.speed <= cfg.speed_max * speed))
    cx, cy = movers[..., 0].astype(int), movers[..., 1].astype(int)
    assert ex.world.free[cy, cx].all()
    assert (ex.world.edt[cy, cx] > crowd.radius - 1.0).all()  # the disc fits where its centre stands
    step = np.hypot(*np.diff(movers, axis=0).transpose(2, 0, 1))
    assert (step <= crowd.speed[None, :] + 1e-9).all()  # never faster than its own speed
    assert (step.sum(axis=0) > 0.25 * 4000 * crowd.speed).all()  # and they do walk, pauses and all


def test_the_same_seed_gives_the_same_movers_and_another_seed_others():
    runs = []
    for seed in (3, 3, 4):
        ex = Explorer("map2", "map2", movers="office")
        ex.reset(np.random.default_rng(seed))
        runs.append((*_record_movers(ex, 1500, every=10), ex.trajectory))
    for a, b in zip(runs[0], runs[1]):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(runs[0][0][0], runs[2][0][0])


def test_the_lidar_sees_a_mover_exactly():
    # a ray from the origin along +x meets a disc of radius 2 at (10, 1) at x = 10 - sqrt(3)
    xs, ys = np.array([10.0]), np.array([1.0])
    assert disc_range(xs, ys, 2.0, 0.0, 0.0, 0.0, 50.0) == pytest.approx(10.0 - math.sqrt(3.0))
    assert disc_range(xs, ys, 2.0, 0.0, 0.0, math.pi, 50.0) == 50.0  # behind the sensor
    assert disc_range(xs, ys, 2.0, 0.0, 0.0, 0.0, 5.0) == 5.0  # beyond the range


def _room():
    free = np.zeros((21, 41), dtype=bool)
    free[1:20, 1:40] = True
    truth = free.astype(np.uint8)
    grid, d2 = new_knowledge(free.shape)
    ox, oy, od2 = disk_offsets(3.0)
    order = np.argsort(od2, kind="stable")
    return truth, grid, d2, new_log_odds(free.shape), (ox[order], oy[order], od2[order])


def test_a_mover_seen_and_gone_leaves_no_ghost_once_the_robot_has_looked_again():
    truth, grid, d2, log_odds, offsets = _room()
    angles = np.linspace(-0.3, 0.3, 31)
    n = angles.shape[0]
    readings, returned = np.zeros(n), np.zeros(n, dtype=bool)
    end_x, end_y, beam_free = np.zeros(n, np.int64), np.zeros(n, np.int64), np.zeros(n, dtype=bool)
    tally = np.full(truth.shape, 3, dtype=np.uint8)
    counts, blocks = np.zeros(3, np.int64), np.zeros((1, 1), np.int64)

    def look(movers_x, movers_y):
        return fuse_exact_scan(truth, grid, log_odds, d2, 5.5, 10.5, 0.0, angles, 60.0, movers_x, movers_y, 2.0,
                               readings, returned, end_x, end_y, beam_free, *offsets, tally, counts, blocks, 100)

    look(np.array([20.5]), np.array([10.5]))  # a person stands in the way ...
    assert readings[n // 2] == pytest.approx(20.5 - 2.0 - 5.5)
    ghost = (grid == OCCUPIED) & (truth == 1)
    assert ghost[10, 18] and ghost.sum() >= 3
    assert d2[10, 17] == 1  # ... and the planner keeps clear of it
    empty = np.zeros(0)
    looks = 0
    while ((grid == OCCUPIED) & (truth == 1)).any():  # ... walks off; the robot looks again
        look(empty, empty)
        looks += 1
        assert looks <= 10
    assert looks <= 4  # one hit (0.85) outweighed by a few misses (-0.41 each)
    assert grid[10, 18] == FREE and grid[10, 40] == OCCUPIED  # the far wall, seen through the gap
    assert d2[10, 17] > 1  # the clearance raster forgets the ghost


def test_the_robot_never_passes_through_a_mover():
    ex = Explorer("map2", "map2", movers=mover_preset("crowd", count=40))
    ex.reset(np.random.default_rng(1))
    movers, robot = _record_movers(ex, 6000)
    gap = np.hypot(movers[..., 0] - robot[:, None, 0], movers[..., 1] - robot[:, None, 1])
    assert gap.min() >= ex.config.radius + ex.crowd.radius - 1e-9
    metrics = ex.metrics()
    assert metrics["mover_collisions"] <= metrics["collisions"]


def test_a_mover_against_a_wall_slides_along_it_out_of_the_robots_way():
    from mars_gym.movers import YIELD_MARGIN, move_crowd, new_crowd
    from mars_gym.raster import clearance
    from mars_gym.robot import collides

    truth = np.ones((20, 40), dtype=np.uint8)
    truth[:, :1] = truth[:, -1:] = truth[:1] = truth[-1:] = 0
    edt = clearance(truth)
    crowd = new_crowd(mover_preset("office", count=1), truth.astype(bool), edt, 30.0, 10.0, 2.0, 1.0,
                      np.random.default_rng(0))
    # paused, its disc against the bottom wall (whose cells' centres lie at y = 19.5)
    crowd.x[0], crowd.y[0], crowd.pause[0] = 20.0, 19.5 - crowd.radius - 0.01, 10**6
    robot_x, robot_y = 20.0, crowd.y[0] - 2.0 - crowd.radius - 0.5  # straight above it, nearer than it keeps
    gap = []
    for _ in range(6):
        move_crowd(crowd.x, crowd.y, crowd.radius, crowd.speed, crowd.pause, crowd.waited, crowd.route, crowd.pauses,
                   crowd.leg, crowd.waypoint_x, crowd.waypoint_y, crowd.next_hop, truth, edt, robot_x, robot_y, 2.0,
                   1.0)
        gap.append(math.hypot(crowd.x[0] - robot_x, crowd.y[0] - robot_y) - 2.0 - crowd.radius)
        robot_y += 0.5  # the robot comes on at half a pixel per pose
    # straight away is the wall: the mover slides along it and the robot, coming on, never reaches it
    assert min(gap) > 0.0 and gap[-1] > gap[0] and max(gap) <= 2.0 + 1.0 + YIELD_MARGIN
    assert abs(crowd.x[0] - 20.0) > 4.0 * abs(crowd.y[0] - (19.5 - crowd.radius - 0.01))
    assert not collides(truth, edt, crowd.x[0], crowd.y[0], crowd.radius)


def test_the_robot_refuses_a_step_that_puts_a_return_inside_its_disc_among_movers_only():
    from mars_gym.controller import _return_within

    # a person beside the robot, 80 deg off its heading, 0.02 px clear of its disc: the cells of G
    # miss it, its return does not
    angles = np.radians(np.arange(-90.0, 91.0))
    readings = np.full(angles.shape, 70.0)
    readings[170] = 4.02
    assert _return_within(readings, angles, 70.0, 1.0, 4.0)  # a step ahead would overlap it
    assert not _return_within(readings, angles, 70.0, 0.0, 4.0)  # turning in place does not
    readings[170] = 70.0  # no return: nothing there
    assert not _return_within(readings, angles, 70.0, 1.0, 4.0)
    for movers, flag in (("static", 0), ("office", 1)):
        ex = Explorer("map1", "map1", movers=movers)
        ex.reset(np.random.default_rng(0))
        assert ex._loop_config[0]["forward_on_returns"] == flag  # the paper's robot keeps its own tests


def test_a_movers_path_leaves_it_room_to_step_aside_from_the_walls():
    from mars_gym.movers import WALL_MARGIN

    ex = Explorer("map2", "map2", movers="crowd")
    ex.reset(np.random.default_rng(3))
    crowd, edt = ex.crowd, ex.world.edt
    on_path = (crowd.next_hop >= 0).any(axis=0)
    assert on_path.sum() > 1000
    assert edt[on_path].min() > crowd.radius + WALL_MARGIN
    assert edt[crowd.waypoint_y, crowd.waypoint_x].min() > crowd.radius + WALL_MARGIN


def test_static_keeps_every_pinned_pose_and_draws_nothing_more():
    runs = []
    for movers in (None, "static"):
        ex = Explorer("map1", "map1") if movers is None else Explorer("map1", "map1", movers=movers)
        rng = np.random.default_rng(5)
        ex.reset(rng)
        ex.run(_msp, max_poses=5000)
        runs.append((ex.trajectory, rng.random()))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1]
    assert not ex.realism and ex.metrics()["ghost_cells"] == 0


def test_an_office_run_counts_what_the_movers_did():
    env = gym.make("MarsExplore-v0", map="map2", preset="map2", movers="office", completion_check=True)
    _, info = env.reset(seed=2)
    ex = env.unwrapped.explorer
    assert ex.mover_positions.shape == (MOVER_PRESETS["office"].count, 2)
    terminated = truncated = False
    while not (terminated or truncated):
        mask = env.unwrapped.action_masks()
        _, _, terminated, truncated, info = env.step(int(np.flatnonzero(mask)[0]))
    assert terminated and info["completeness"] >= 99.0
    assert {"ghost_cells", "mover_collisions", "abandoned_by_movers"} <= set(info)
    metrics = env.unwrapped.metrics()
    assert 0 <= metrics["ghost_cells"] <= metrics["ghost_cells_peak"]
    assert metrics["ghost_share"] < 0.001  # ghosts at the end: under 0.1 % of the free space
    assert 0 <= metrics["stale_ghost_cells"] <= metrics["ghost_cells"] and "stale_ghost_cells" in info
    # a ghost where a mover stands now is the mover, seen; one where none stands is left behind
    from mars_gym.explorer import STANDING_MARGIN

    crowd = ex.crowd
    free_y, free_x = np.nonzero(ex.world.free & (ex.grid != OCCUPIED))
    far = np.hypot(free_x[:, None] + 0.5 - crowd.x, free_y[:, None] + 0.5 - crowd.y).min(axis=1)
    lone = np.argmax(far)
    under = (int(crowd.y[0]), int(crowd.x[0]))
    ex.grid[free_y[lone], free_x[lone]] = OCCUPIED
    ex.grid[under] = OCCUPIED
    stale = ex.stale_ghosts()
    assert far[lone] > crowd.radius + STANDING_MARGIN
    assert stale[free_y[lone], free_x[lone]] and not stale[under] and ex.ghosts()[under]
    env.close()


@pytest.mark.parametrize("settings, message", [
    ({"count": -1}, "count must be an integer >= 0"),
    ({"radius": -0.5}, "radius must be > 0"),
    ({"speed_min": 1.0, "speed_max": 0.5}, "speed_min <= speed_max"),
    ({"pause_min": 10, "pause_max": 5}, "pause_min <= pause_max"),
    ({"walk": 1}, "unknown movers parameter"),
])
def test_bad_movers_settings_are_named(settings, message):
    with pytest.raises(ValueError, match=message):
        mover_preset("office", **settings)


def test_more_movers_than_the_free_space_holds_and_an_unknown_preset_are_named():
    with pytest.raises(ValueError, match="unknown movers preset 'mall'"):
        gym.make("MarsExplore-v0", movers="mall")
    ex = Explorer("map3", "map3", movers=mover_preset("crowd", count=100_000))
    with pytest.raises(ValueError, match="do not fit map"):
        ex.reset(np.random.default_rng(0))


def test_a_target_abandoned_beside_a_ghost_counts_and_the_retry_rule_gives_its_marker_back():
    from mars_gym import state

    # a pose cap of 5 abandons the first target at once, by the loop's own rule
    ex = Explorer("map2", "map2", movers=mover_preset("office", retry_blocked=True), target_pose_cap=5)
    ex.reset(np.random.default_rng(0))
    ex.set_target(_msp(ex))
    sx, sy = (int(v) for v in ex.target_xy)
    ys, xs = np.nonzero(ex.world.free[sy - 3:sy + 4, sx - 3:sx + 4])
    gy, gx = sy - 3 + ys[0], sx - 3 + xs[0]  # a mover's ghost beside the spot, seen often (saturated)
    ex.grid[gy, gx], ex.log_odds[gy, gx] = OCCUPIED, 112
    ex.advance(100)
    assert ex.target_end == state.END_ABANDONED and ex.abandoned_by_movers == 1
    assert ex.movers_retried == 0
    # the robot sees through where the mover stood: the spot is unblocked and its marker comes back
    ex.grid[gy, gx], ex.log_odds[gy, gx] = FREE, -64
    n = ex.n_markers
    assert ex._after_movers(state.EV_DONE, -1) == state.EV_DECISION  # a retry is something left to do
    assert ex.movers_retried == 1 and ex.n_markers == n + 1
    m = ex.marker_list
    assert (m.x[n], m.y[n]) == (sx, sy) and ex.blocked[sy, sx] == 0
    # a target abandoned with no ghost near is the paper's case, not the movers'
    ex.set_target(int(m.id[0]))
    ex.advance(100)
    assert ex.target_end == state.END_ABANDONED and ex.abandoned_by_movers == 1
