"""A5 and A* on tiny hand-made grids (design §8)."""

import numpy as np
import pytest

from mars_gym.knowledge import FREE, OCCUPIED, UNKNOWN, new_knowledge
from mars_gym.observation import _window_min
from mars_gym.planning import PathSearch, astar, geodesic_distance, passable_mask, pathfind_a5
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


def _clutter(seed, shape=(90, 120)):
    """Scattered obstacles and a wall with a door on a known map: many equal chamfer paths."""
    rng = np.random.default_rng(seed)
    free = rng.random(shape) > 0.03
    free[10:80, 75] = False  # a wall with a door: paths round it
    free[60:64, 75] = True
    free[40:50, 50:70] = True
    return _known(free)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_path_search_asked_in_parts_gives_the_bounded_fields_window_minimum(seed):
    grid, d2 = _clutter(seed)
    x, y, radius, bound, reach = 60.5, 45.5, 0.0, 40.0, 2
    full = geodesic_distance(passable_mask(grid, d2, x, y, radius), int(x), int(y), bound)
    rng = np.random.default_rng(seed)
    xs, ys = rng.uniform(0, 120, 60), rng.uniform(0, 90, 60)
    order = np.argsort(np.hypot(xs - x, ys - y))
    search = PathSearch(grid, d2, x, y, radius, bound)
    for part in [*np.array_split(order, 6), order[::-1]]:  # the nearest first: each ask resumes the last
        got = search.distances(xs[part], ys[part], reach)
        assert np.array_equal(got, _window_min(full, xs[part], ys[part], reach, bound))
    assert np.sum(_window_min(full, xs, ys, reach, bound) < bound) > 10
    assert search.done < search.d_max or np.all(full[np.isfinite(full)] <= bound)


def test_path_search_stops_at_the_points_and_reads_the_g_it_started_on():
    free = np.ones((40, 200), bool)
    grid, d2 = _known(free)
    search = PathSearch(grid, d2, 10.5, 20.5, 1.0, 150.0)
    assert search.distances(np.array([20.5]), np.array([20.5]), 1)[0] == 9.0 + 1
    assert search.done < 20  # stopped near the point, not at the bound
    grid[:, 100] = OCCUPIED  # a wall seen after the search began: the search goes on over its snapshot
    assert search.distances(np.array([150.5]), np.array([20.5]), 1)[0] == 139.0 + 1
    assert search.distances(np.array([195.5]), np.array([20.5]), 1)[0] == 150.0  # beyond the bound
    fresh = PathSearch(grid, d2, 10.5, 20.5, 1.0, 150.0)
    assert fresh.distances(np.array([150.5]), np.array([20.5]), 1)[0] == 150.0  # behind the wall
