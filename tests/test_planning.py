"""A5 and A* on tiny hand-made grids (design §8)."""

import numpy as np

from mars_gym.knowledge import FREE, OCCUPIED, UNKNOWN, new_knowledge
from mars_gym.planning import astar, geodesic_distance, passable_mask, pathfind_a5
from mars_gym.raster import disk_offsets, paint_min
from mars_gym.selection import segment_clear


def _known(free: np.ndarray):
    grid, d2 = new_knowledge(free.shape)
    grid[free] = FREE
    grid[~free] = OCCUPIED
    off = disk_offsets(6.0)
    for y, x in np.argwhere(~free):
        paint_min(d2, x, y, *off)
    return grid, d2


def test_a5_walks_back_along_the_pose_list():
    # An L-shaped corridor: the robot drove from (5, 5) down to (5, 35) then right to (35, 35).
    free = np.zeros((42, 42), bool)
    free[2:9, 2:40] = True
    free[2:40, 2:9] = True
    free[32:40, 2:40] = True
    grid, d2 = _known(free)
    px = np.concatenate([np.full(31, 5.5), np.arange(6.5, 36.5)])
    py = np.concatenate([np.arange(5.5, 36.5), np.full(30, 35.5)])
    k = len(px) - 1
    # target born at pose 0 (seen from (5.5, 5.5)); the robot is at (35.5, 35.5)
    wx, wy, ok = pathfind_a5(px, py, k, 0, 10, grid, d2, 2.0 ** 2)
    assert ok
    # from (35.5, 35.5) no early pose is visible (the corner blocks it); the first clear one on the
    # grid 0, 10, 20, 30 is pose 30 at (5.5, 35.5); from there pose 0 is clear.
    assert list(zip(wx, wy)) == [(5.5, 35.5), (5.5, 5.5)]


def test_a5_reports_failure_instead_of_looping():
    free = np.ones((20, 40), bool)
    free[:, 20] = False  # a wall between the robot and every candidate
    grid, d2 = _known(free)
    px = np.array([5.5, 30.5])
    py = np.array([10.5, 10.5])
    wx, wy, ok = pathfind_a5(px, py, 1, 0, 1, grid, d2, 1.0)
    assert not ok and wx.size == 0


def test_astar_goes_round_a_wall_and_keeps_clearance():
    free = np.ones((40, 60), bool)
    free[0, :] = free[-1, :] = free[:, 0] = free[:, -1] = False
    free[:30, 30:32] = False  # wall from the top, gap at the bottom
    grid, d2 = _known(free)
    wx, wy, ok = astar(grid, d2, 10.5, 10.5, 50.5, 10.5, 3.0, 9.0, 4.0, 25.0, 2.0)
    assert ok and len(wx) >= 2
    assert np.hypot(wx[-1] - 50.5, wy[-1] - 10.5) <= 3.0
    assert max(wy) > 30  # it went below the wall
    pts = [(10.5, 10.5)] + list(zip(wx, wy))
    for (ax, ay), (bx, by) in zip(pts[:-1], pts[1:]):
        assert segment_clear(grid, d2, ax, ay, bx, by, True, 2.0, 4.0, 9.0)


def test_astar_does_not_plan_through_unknown():
    free = np.ones((20, 40), bool)
    grid, d2 = _known(free)
    grid[:, 20] = UNKNOWN
    _, _, ok = astar(grid, d2, 5.5, 10.5, 35.5, 10.5, 2.0, 1.0, 1.0, 4.0, 2.0)
    assert not ok


def test_geodesic_distance_is_the_chamfer_length_around_walls():
    passable = np.ones((20, 30), bool)
    d = geodesic_distance(passable, 2, 3)
    assert d[3, 2] == 0.0
    assert d[3, 12] == 10.0  # ten orthogonal steps
    assert d[13, 12] == 15.0  # ten diagonal steps of 1.5
    passable[:15, 15] = False  # a wall from the top, open below row 15
    d = geodesic_distance(passable, 10, 5)
    assert d[5, 20] == d[15, 15] + geodesic_distance(passable, 15, 15)[5, 20]  # through the gap
    assert d[5, 20] > 10.0
    passable[:, 15] = False  # closed: the right side is unreachable
    d = geodesic_distance(passable, 10, 5)
    assert np.isinf(d[:, 16:]).all() and np.isfinite(d[:, :15]).all()
    assert np.isinf(geodesic_distance(passable, 15, 5)).all()  # a start that is not passable


def test_bounded_geodesic_distance_is_exact_within_its_bound_and_inf_beyond():
    rng = np.random.default_rng(4)
    passable = rng.random((60, 80)) > 0.25
    passable[30, 40] = True
    full = geodesic_distance(passable, 40, 30)
    part = geodesic_distance(passable, 40, 30, 12.0)
    near = full <= 12.0
    assert near.sum() > 50
    assert np.array_equal(part[near], full[near])
    assert np.isinf(part[~near]).all()


def test_a_robot_touching_a_wall_still_gets_a_distance_field():
    # map2 seed 1 once ended the frontier agent at 50 % coverage: the robot stood with clearance
    # exactly its radius, its cell failed the passability rule and every distance was inf
    free = np.ones((40, 60), bool)
    free[:10, :] = False
    grid, d2 = _known(free)
    radius = 4.0
    x, y = 30.5, 13.5  # clearance 4 (= radius) at its cell: 4 rows below the wall's last one
    assert d2[13, 30] == radius * radius
    passable = passable_mask(grid, d2, x, y, radius)
    assert passable[13, 30] and not passable[13, 29] and passable[14, 30]
    dist = geodesic_distance(passable, 30, 13)
    assert dist[30, 30] == 17.0
    wx, wy, ok = astar(grid, d2, x, y, 30.5, 30.5, 1.0, (radius + 1) ** 2, radius**2, 0.0, 0.0)
    assert ok  # A* agrees: it expands its start whatever the clearance
