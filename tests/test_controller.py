"""The controller (Algorithm A1, design §7): obstacle detection, evasion, turning before driving."""

import math

import numpy as np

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
    assert evade_direction(readings, ANGLES) == -1
    readings = np.full(181, 50.0)
    readings[ANGLES < 0] = 5.0
    assert evade_direction(readings, ANGLES) == 1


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
