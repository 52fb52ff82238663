"""A2 and A4 on tiny hand-made grids (design §5)."""

import numpy as np

from mars_gym.knowledge import FREE, UNKNOWN
from mars_gym.markers import add_from_scan, remove_known
from mars_gym.raster import disk_offsets


def _state(cap=16):
    return (np.zeros(cap, np.int32), np.zeros(cap, np.int32), np.zeros(cap, np.int64), np.zeros(cap, np.int64))


def _gamma(g):
    x, y, d2 = disk_offsets(g)
    keep = d2 < g * g
    return x[keep], y[keep]


def test_a2_adds_where_unknown_and_keeps_gamma_apart():
    grid = np.full((20, 20), UNKNOWN, np.uint8)
    grid[:, :10] = FREE
    near = np.zeros(grid.shape, np.int16)
    blocked = np.zeros(grid.shape, np.uint8)
    mx, my, mb, mi = _state()
    gx, gy = _gamma(4.0)
    # proposals: (9, 5) borders unknown; (9, 7) is within gamma of it; (3, 3) is deep in known space;
    # (9, 15) is far enough; the last beam hit something and proposes nothing.
    ex = np.array([9, 9, 3, 9, 12], np.int64)
    ey = np.array([5, 7, 3, 15, 12], np.int64)
    free = np.array([True, True, True, True, False])
    n, next_id = add_from_scan(grid, ex, ey, free, 7, mx, my, mb, mi, 0, 0, near, blocked, gx, gy)
    assert n == 2 and next_id == 2
    assert [(mx[i], my[i]) for i in range(n)] == [(9, 5), (9, 15)]
    assert list(mb[:n]) == [7, 7] and list(mi[:n]) == [0, 1]
    # a marker exactly gamma away is allowed (A2: distance < gamma blocks)
    n, next_id = add_from_scan(grid, np.array([9], np.int64), np.array([9], np.int64), np.array([True]), 8,
                               mx, my, mb, mi, n, next_id, near, blocked, gx, gy)
    assert n == 3 and (mx[2], my[2]) == (9, 9)


def test_a2_skips_blocked_spots():
    grid = np.full((10, 10), UNKNOWN, np.uint8)
    near = np.zeros(grid.shape, np.int16)
    blocked = np.zeros(grid.shape, np.uint8)
    blocked[5, 5] = 1
    mx, my, mb, mi = _state()
    gx, gy = _gamma(2.0)
    n, _ = add_from_scan(grid, np.array([5], np.int64), np.array([5], np.int64), np.array([True]), 0,
                         mx, my, mb, mi, 0, 0, near, blocked, gx, gy)
    assert n == 0


def test_a4_removes_markers_whose_neighbourhood_is_known():
    grid = np.full((10, 10), FREE, np.uint8)
    grid[0, 9] = UNKNOWN  # diagonal neighbour of (8, 1)
    mx = np.array([2, 8, 5], np.int32)
    my = np.array([2, 1, 5], np.int32)
    mb = np.array([0, 1, 2], np.int64)
    mi = np.array([10, 11, 12], np.int64)
    gx, gy = _gamma(2.0)
    near = np.zeros(grid.shape, np.int16)
    for x, y in zip(mx, my):
        near[y - 1 : y + 2, x - 1 : x + 2] += 1  # what add_from_scan painted (gamma 2: 3x3 minus corners)
        near[y - 1, x - 1] -= 1
        near[y - 1, x + 1] -= 1
        near[y + 1, x - 1] -= 1
        near[y + 1, x + 1] -= 1
    n, removed_target = remove_known(grid, mx, my, mb, mi, 3, near, gx, gy, 12, 5.0, 5.0, 1e9)
    assert n == 1 and (mx[0], my[0], mi[0]) == (8, 1, 11)
    assert removed_target
    assert near[2, 2] == 0 and near[5, 5] == 0 and near[1, 8] == 1


def test_a4_only_tests_markers_the_last_scan_could_reach():
    grid = np.full((10, 30), 255, np.uint8)
    mx = np.array([2, 25], np.int32)
    my = np.array([2, 2], np.int32)
    near = np.zeros(grid.shape, np.int16)
    gx, gy = _gamma(1.0)
    for x, y in zip(mx, my):
        near[y, x] += 1
    n, _ = remove_known(grid, mx, my, np.zeros(2, np.int64), np.array([0, 1], np.int64), 2, near, gx, gy, -1,
                        2.5, 2.5, 10.0)
    assert n == 1 and mx[0] == 25  # the far one is left for a later scan that reaches it
