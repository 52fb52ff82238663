"""The controller (Algorithm A1, design §7): obstacle detection, evasion, turning before driving."""

import math

import numpy as np
import pytest

from mars_gym import Explorer
from mars_gym.controller import evade_direction, front_blocked
from mars_gym.lidar import beam_angles

from .conftest import rooms_map

ANGLES = beam_angles(181, 180.0)
CONE = math.radians(25.0)


def test_an_obstacle_counts_only_within_the_cone_the_range_and_the_robot_s_path():
    readings = np.full(181, 100.0)
    assert not front_blocked(readings, ANGLES, CONE, 8.0, 2.0)
    readings[90] = 5.0  # dead ahead, nearer than mOd
    assert front_blocked(readings, ANGLES, CONE, 8.0, 2.0)
    readings[90] = 9.0  # ahead but beyond mOd
    assert not front_blocked(readings, ANGLES, CONE, 8.0, 2.0)
    readings[90] = 100.0
    readings[90 + 40] = 3.0  # 40 deg to the side: outside the +-25 deg cone
    assert not front_blocked(readings, ANGLES, CONE, 8.0, 2.0)
    readings[90 + 40] = 100.0
    readings[90 + 24] = 7.9  # in the cone, but 3.2 px to the side: clear of the robot (radius 2, +1 px)
    assert not front_blocked(readings, ANGLES, CONE, 8.0, 2.0)
    readings[90 + 24] = 6.0  # 2.4 px to the side: in its way
    assert front_blocked(readings, ANGLES, CONE, 8.0, 2.0)


def test_evasion_turns_towards_the_freer_side():
    readings = np.full(181, 50.0)
    readings[ANGLES > 0] = 5.0  # walls on the positive side
    assert evade_direction(readings, ANGLES, 1e9) == -1
    readings = np.full(181, 50.0)
    readings[ANGLES < 0] = 5.0
    assert evade_direction(readings, ANGLES, 1e9) == 1


def test_a_target_behind_the_robot_is_faced_in_place_before_the_robot_drives():
    ex = Explorer(rooms_map(), "map3")
    ex.reset(start=(40.5, 60.5, 0.0))
    view = ex.markers()
    behind = [i for i in range(len(view)) if abs(view.bearing[i]) > 2.5 and view.free_access[i]]
    assert behind, "the room has a free-access marker behind the robot"
    i = behind[0]
    ex.set_target(int(view.ids[i]))
    x0, y0, _ = ex.pose
    turn_poses = int(math.ceil((abs(view.bearing[i]) - math.radians(30.0)) / ex.config.turn_rate))
    ex.advance(turn_poses - 1)
    x1, y1, theta1 = ex.pose
    assert (x1, y1) == (x0, y0)  # turned in place: no translation yet
    bearing = math.atan2(view.y[i] - y0, view.x[i] - x0)
    ex.advance(turn_poses + 40)
    x2, y2, _ = ex.pose
    assert math.hypot(x2 - x0, y2 - y0) > 1.0  # then it drives ...
    assert math.cos(math.atan2(y2 - y0, x2 - x0) - bearing) > 0.9  # ... towards the target


# --- the controller's steps, one at a time, on records made as the explorer makes them ------------

def _loop(preset_name="map3", planner=1, follow_replan=False):
    from mars_gym import state
    from mars_gym.config import preset

    # the kernels take the records; the tests read and set them by name
    cfg = preset(preset_name).loop_config(planner_index=planner, end_on_empty=True, target_pose_cap=0, prune=False,
                                          follow_replan=follow_replan)[0]
    st = state.new_loop_state()[0]
    st["rotating"] = 0
    return st, cfg


def _known_rooms():
    """G equal to the rooms map's truth, with its clearance, as the routes of design §12 plan on."""
    from mars_gym.knowledge import D2_FAR, FREE, OCCUPIED
    from mars_gym.world import load_map

    world = load_map(rooms_map())
    grid = np.where(world.free, FREE, OCCUPIED).astype(np.uint8)
    d2 = np.minimum(np.rint(world.edt.astype(np.float64) ** 2), float(D2_FAR)).astype(np.int32)
    return grid, d2


def test_steer_drives_straight_at_a_goal_ahead_and_turns_in_place_for_one_behind():
    from mars_gym.controller import steer

    st, cfg = _loop()
    grid, _ = _known_rooms()
    clear = np.full(181, 100.0)
    assert steer(st, cfg, grid, grid, 40.5, 60.5, 0.0, 60.5, 60.5, clear, ANGLES) == (cfg["speed"], cfg["speed"])
    v_left, v_right = steer(st, cfg, grid, grid, 40.5, 60.5, 0.0, 20.5, 60.5, clear, ANGLES)
    assert v_left == -v_right and abs(v_left) == cfg["speed"]
    v_left, v_right = steer(st, cfg, grid, grid, 40.5, 60.5, 0.0, 60.5, 62.5, clear, ANGLES)  # a little to the left
    assert 0 <= v_left < v_right <= cfg["speed"]
    assert st["evade_phase"] == 0 and st["evades"] == 0


def test_steer_starts_an_evasion_towards_the_freer_side_when_the_way_ahead_is_blocked():
    from mars_gym.controller import steer

    st, cfg = _loop()
    grid, _ = _known_rooms()
    readings = np.full(181, 100.0)
    readings[90] = cfg["obstacle_dist"] - 1.0  # dead ahead
    readings[ANGLES > 0] = 10.0  # the positive side is the narrower one
    v_left, v_right = steer(st, cfg, grid, grid, 40.5, 60.5, 0.0, 60.5, 60.5, readings, ANGLES)
    assert (st["evade_phase"], st["evade_dir"], st["evades"]) == (1, -1, 1)
    assert (v_left, v_right) == (cfg["speed"], -cfg["speed"])


def test_a_robot_retracing_its_poses_is_not_turned_back_by_the_obstacle_cone():
    """A wedged robot stands closer than mOd to walls: on its way back along its own poses only a
    step onto a known obstacle stops it, not a reading within mOd."""
    from mars_gym.controller import steer

    st, cfg = _loop()
    grid, _ = _known_rooms()
    readings = np.full(181, 100.0)
    readings[90] = cfg["obstacle_dist"] - 1.0  # dead ahead
    st["retracing"] = 1
    assert steer(st, cfg, grid, grid, 40.5, 60.5, 0.0, 60.5, 60.5, readings, ANGLES) == (cfg["speed"], cfg["speed"])
    assert st["evade_phase"] == 0
    st["retracing"] = 0
    steer(st, cfg, grid, grid, 40.5, 60.5, 0.0, 60.5, 60.5, readings, ANGLES)
    assert st["evade_phase"] == 1


def test_evade_turns_until_clear_then_drives_on_for_its_poses_then_hands_back():
    from mars_gym.controller import evade

    st, cfg = _loop()
    grid, _ = _known_rooms()
    assert evade(st, cfg, grid, grid, 40.5, 60.5, 0.0, np.full(181, 100.0), ANGLES)[0] is False  # none in progress
    st["evade_phase"] = 1
    st["evade_dir"] = 1
    blocked = np.full(181, 100.0)
    blocked[90] = 1.0
    assert evade(st, cfg, grid, grid, 40.5, 60.5, 0.0, blocked, ANGLES) == (True, -cfg["speed"], cfg["speed"])
    clear = np.full(181, 100.0)
    driven = 0
    while evade(st, cfg, grid, grid, 40.5, 60.5, 0.0, clear, ANGLES)[0]:
        driven += 1
    assert driven == cfg["evade_poses"] and st["evade_phase"] == 0


def test_track_progress_replans_with_astar_after_the_stall_limit_and_abandons_after_max_plans():
    from mars_gym.controller import Path, track_progress

    st, cfg = _loop()
    path = Path(np.array([50.0, 60.0]), np.array([60.0, 60.0]))
    st["best_dist"] = np.inf
    path, abandon = track_progress(st, cfg, 40.5, 60.5, 80.5, 60.5, path)
    assert not abandon and st["stall"] == 0 and st["best_dist"] == 40.0
    replans = 0
    for _ in range(10 * cfg["stall_limit"] * (cfg["max_plans"] + 1)):
        path, abandon = track_progress(st, cfg, 40.5, 60.5, 80.5, 60.5, path)  # no closer, pose after pose
        if abandon:
            break
        if path.x.shape[0] == 0 and st["force_astar"] == 1 and st["stall"] == 0:
            replans += 1
            st["force_astar"] = 0
            st["best_dist"] = 40.0
    assert abandon and replans == cfg["max_plans"] and st["plans"] == cfg["max_plans"] + 1


def test_plan_takes_the_target_with_free_access_and_a_waypoint_through_the_door_without():
    from mars_gym import state
    from mars_gym.controller import no_path, plan

    st, cfg = _loop(planner=1)
    grid, d2 = _known_rooms()
    px = np.array([40.5])
    py = np.array([60.5])
    st["target_id"], st["tx"], st["ty"] = state.GOAL_ID, 60.5, 60.5
    gx, gy, end, path = plan(st, cfg, grid, d2, 40.5, 60.5, px, py, no_path())
    assert (gx, gy, end, path.x.shape[0], st["astar_plans"]) == (60.5, 60.5, state.END_NONE, 0, 0)
    st["tx"], st["ty"] = 120.5, 30.5  # in the other room: the wall is in the way
    gx, gy, end, path = plan(st, cfg, grid, d2, 40.5, 60.5, px, py, no_path())
    assert end == state.END_NONE and st["astar_plans"] == 1 and st["routes"] == 1 and path.x.shape[0] > 1
    assert (gx, gy) == (path.x[st["path_pos"]], path.y[st["path_pos"]]) and math.hypot(gx - 40.5, gy - 60.5) > 0
    assert path.x[-1] > 80  # the path ends beyond the wall, through the door


@pytest.mark.parametrize("follow_replan", [False, True])
def test_a_stalled_target_with_free_access_through_a_wall_follows_its_replan_only_with_follow_replan(follow_replan):
    # free access looks no further than the reach radius short of the target: from 5.5 px before
    # the wall (x = 80-82) it holds for a target 6.5 px beyond it, as the segment it checks ends in
    # this room. On map3 a PPO run stood at such a spot for 7 targets in a row (design §7): drive,
    # stall, replan with A*, drop the plan for free access, drive into the wall again, abandon
    from mars_gym import state
    from mars_gym.controller import no_path, plan
    from mars_gym.selection import free_access

    st, cfg = _loop(planner=1, follow_replan=follow_replan)
    grid, d2 = _known_rooms()
    x, y, tx, ty = 74.5, 30.5, 89.5, 30.5  # the wall stands at x = 80-82; its door at y = 52-67
    assert free_access(grid, d2, x, y, tx, ty, cfg["reach"], cfg["obstacle_dist"], cfg["radius"])
    st["target_id"], st["tx"], st["ty"], st["target_reach"] = state.GOAL_ID, tx, ty, cfg["reach"]
    px, py = np.array([x]), np.array([y])
    gx, gy, end, path = plan(st, cfg, grid, d2, x, y, px, py, no_path())
    assert (gx, gy, end, path.x.shape[0]) == (tx, ty, state.END_NONE, 0)  # not stalled: straight at it
    st["plans"] = 1  # as track_progress leaves a target that stalled once
    st["force_astar"] = 1
    gx, gy, end, path = plan(st, cfg, grid, d2, x, y, px, py, no_path())
    assert end == state.END_NONE
    if follow_replan:
        assert st["astar_plans"] == 1 and path.x.shape[0] > 1 and (gx, gy) != (tx, ty)
        assert path.y.max() > 52  # round by the door, not through the wall
    else:
        assert (gx, gy, path.x.shape[0], st["astar_plans"]) == (tx, ty, 0, 0)  # the paper's free access
