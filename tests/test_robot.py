"""The differential drive and its collision test (design §3)."""

import math

import numpy as np
import pytest

from mars_gym.robot import collides, obstacle_within, step
from mars_gym.world import World


def _room() -> World:
    g = np.zeros((40, 60), np.uint8)
    g[5:35, 5:55] = 255
    return World.from_image(g)


def test_equal_wheel_speeds_drive_straight_along_the_heading():
    w = _room()
    x, y, theta, blocked = step(w.truth_u8, w.edt, 20.0, 20.0, math.pi / 2, 0.5, 0.5, 8.0, 2.0)
    assert not blocked and theta == pytest.approx(math.pi / 2)
    assert (x, y) == pytest.approx((20.0, 20.5))


def test_opposite_wheel_speeds_turn_in_place_by_their_difference_over_the_wheel_base():
    w = _room()
    x, y, theta, blocked = step(w.truth_u8, w.edt, 20.0, 20.0, 3.0, -0.5, 0.5, 4.0, 2.0)
    assert (x, y) == (20.0, 20.0) and not blocked
    assert theta == pytest.approx(math.atan2(math.sin(3.25), math.cos(3.25)))  # wrapped to [-pi, pi]


def test_a_step_into_a_wall_keeps_the_turn_and_drops_the_translation():
    w = _room()  # the wall cells right of the room are x = 55: their centres at 55.5
    x, y, theta, blocked = step(w.truth_u8, w.edt, 52.4, 20.0, 0.0, 1.0, 1.2, 8.0, 2.2)  # to 53.5: 2.0 px off
    assert blocked and (x, y) == (52.4, 20.0) and theta == pytest.approx(0.025)
    x, y, _, blocked = step(w.truth_u8, w.edt, 51.0, 20.0, 0.0, 1.0, 1.2, 8.0, 2.2)  # to 52.1: 3.4 px off
    assert not blocked and x == pytest.approx(52.1)


def test_collision_is_an_obstacle_centre_within_the_radius_or_the_outside():
    w = _room()  # the wall cells left of the room are x = 4: their centres at 4.5
    assert not collides(w.truth_u8, w.edt, 7.0, 20.0, 2.0)  # 2.5 px from the nearest centre
    assert collides(w.truth_u8, w.edt, 7.0, 20.0, 2.6)
    assert collides(w.truth_u8, w.edt, -1.0, 20.0, 1.0)  # outside the map
    g = np.full((5, 5), 255, np.uint8)
    assert not obstacle_within(g, 2.5, 2.5, 1.0)
    assert obstacle_within(g, 0.6, 2.5, 1.2)  # the cells outside (x < 0) count as obstacle
