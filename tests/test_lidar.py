import math

import numpy as np
import pytest

from mars_gym.knowledge import FREE, OCCUPIED, UNKNOWN, new_knowledge, unknown_block_counts
from mars_gym.lidar import beam_angles, cast_ray, scan
from mars_gym.raster import disk_offsets


def _scan(truth, x, y, theta, angles, max_range):
    grid, d2 = new_knowledge(truth.shape)
    n = len(angles)
    readings = np.zeros(n)
    ex = np.zeros(n, np.int64)
    ey = np.zeros(n, np.int64)
    bf = np.zeros(n, np.bool_)
    off = disk_offsets(3.0)
    tally = np.full(truth.shape, 3, np.uint8)
    counts = np.zeros(3, np.int64)
    blocks = unknown_block_counts(truth.shape, 4)
    new = scan(truth, grid, d2, x, y, theta, np.asarray(angles, float), float(max_range), readings, ex, ey,
               bf, *off, tally, counts, blocks, 4)
    assert counts[0] == np.count_nonzero(grid != UNKNOWN)
    # the per-block unknown counts follow G exactly
    h, w = truth.shape
    padded = np.zeros((-(-h // 4) * 4, -(-w // 4) * 4), bool)
    padded[:h, :w] = grid == UNKNOWN
    assert np.array_equal(blocks, padded.reshape(padded.shape[0] // 4, 4, -1, 4).sum(axis=(1, 3)))
    assert counts[1] == counts[2] == np.count_nonzero(grid == FREE)
    return grid, d2, readings, ex, ey, bf, new


def test_beam_angles_spread_over_the_field_of_view():
    a = beam_angles(181, 180)
    assert a.shape == (181,)
    assert a[0] == pytest.approx(-math.pi / 2) and a[-1] == pytest.approx(math.pi / 2)
    assert a[90] == pytest.approx(0.0)
    with pytest.raises(ValueError, match="n_beams"):
        beam_angles(0, 180)


def test_ranges_match_hand_computed_distances():
    truth = np.ones((50, 40), np.uint8)
    truth[:, 30] = 0  # wall at column 30: entered at x = 30
    truth[5, :] = 0  # wall at row 5: entered (going up) at y = 6
    x, y = 10.5, 20.5
    angles = [0.0, -math.pi / 2, math.pi / 2, math.pi / 4]
    grid, _, readings, ex, ey, bf, new = _scan(truth, x, y, 0.0, angles, 100.0)
    assert readings[0] == pytest.approx(30 - 10.5)  # straight right
    assert readings[1] == pytest.approx(20.5 - 6)  # straight up (negative y)
    # straight down: no wall before the image border at y = 50
    assert readings[2] == pytest.approx(50 - 20.5)
    # 45 deg down-right: hits the column 30 wall first, at dx = 19.5
    assert readings[3] == pytest.approx(19.5 * math.sqrt(2))
    assert (ex[0], ey[0]) == (30, 20) and grid[20, 30] == OCCUPIED
    assert grid[20, 11:30].tolist() == [FREE] * 19
    assert not bf.any()
    assert new == 3  # wall cells (30, 20), (10, 5) and the diagonal's (30, 40); the border is no cell


def test_out_of_range_beam_frees_up_to_the_range_and_ends_there():
    truth = np.ones((30, 60), np.uint8)
    grid, _, readings, ex, ey, bf, _ = _scan(truth, 5.5, 10.5, 0.0, [0.0], 20.0)
    assert bf[0] and readings[0] == 20.0
    assert (ex[0], ey[0]) == (25, 10)  # the cell holding x = 25.5
    assert (grid[10, 5:26] == FREE).all() and grid[10, 26] == UNKNOWN


def test_no_beam_passes_a_one_pixel_diagonal_wall():
    truth = np.ones((60, 60), np.uint8)
    for i in range(60):
        truth[i, 59 - i] = 0  # anti-diagonal, 8-connected, one pixel thin
    x, y = 10.3, 10.7
    for angle in np.linspace(-0.2, math.pi / 2 + 0.2, 721):
        d, cx, cy, hit = cast_ray(truth, x, y, angle, 200.0)
        assert hit
        assert cx + cy <= 59  # never beyond the wall
    angles = np.linspace(0, math.pi / 2, 2001)
    grid, *_ = _scan(truth, x, y, 0.0, angles, 200.0)
    yy, xx = np.nonzero(grid == FREE)
    assert (xx + yy < 59).all()


def test_clearance_raster_is_painted_around_new_obstacles():
    truth = np.ones((20, 20), np.uint8)
    truth[:, 15] = 0
    grid, d2, *_ = _scan(truth, 5.5, 10.5, 0.0, [0.0], 50.0)
    assert d2[10, 15] == 0 and d2[10, 13] == 4 and d2[12, 14] == 5
    assert d2[10, 11] > 9  # outside the painted radius of 3
