"""The observable oracle and the completion check against the LiDAR's own traversal (design §1, §5).

The brute force here casts the LiDAR's Amanatides-Woo walk (``lidar.dda_start`` / ``dda_next``)
from the centre of every drivable cell at the centre of every cell within range, turned a hair
either way (a real heading is never exactly the angle of a lattice corner), and keeps what a
beam enters before an obstacle.
"""

import math

import cv2
import numba
import numpy as np
import pytest

from mars_gym.explorer import Explorer
from mars_gym.knowledge import FREE, OCCUPIED, UNKNOWN
from mars_gym.lidar import dda_next, dda_start
from mars_gym.planning import plannable_cells
from mars_gym.raster import clearance
from mars_gym.visibility import sees
from mars_gym.world import World, drivable_mask, observable_mask

RADIUS = 1.0
RANGE = 12.0


@numba.njit(cache=False)
def _beam_enters(free, px, py, cx, cy, angle):
    """Does the LiDAR's beam from the centre of (px, py) at ``angle`` enter (cx, cy) before an obstacle?"""
    h, w = free.shape
    gx, gy, sx, sy, tmx, tmy, tdx, tdy = dda_start(px + 0.5, py + 0.5, angle)
    for _ in range(abs(cx - px) + abs(cy - py) + 2):
        gx, gy, tmx, tmy, _t = dda_next(gx, gy, sx, sy, tmx, tmy, tdx, tdy)
        if gx == cx and gy == cy:
            return True
        if gx < 0 or gy < 0 or gx >= w or gy >= h or free[gy, gx] == 0:
            return False
    return False


@numba.njit(cache=False)
def _beam_sees(free, px, py, cx, cy):
    a = math.atan2(cy - py, cx - px)
    return _beam_enters(free, px, py, cx, cy, a + 1e-6) or _beam_enters(free, px, py, cx, cy, a - 1e-6)


@numba.njit(cache=False)
def _brute_force(free, drivable, max_range):
    h, w = free.shape
    out = drivable.copy()
    r = int(max_range)
    for py in range(h):
        for px in range(w):
            if not drivable[py, px]:
                continue
            for cy in range(max(0, py - r), min(h, py + r + 1)):
                for cx in range(max(0, px - r), min(w, px + r + 1)):
                    if out[cy, cx] or free[cy, cx] == 0:
                        continue
                    if (cx - px) ** 2 + (cy - py) ** 2 <= max_range * max_range and _beam_sees(free, px, py, cx, cy):
                        out[cy, cx] = True
    return out


def diagonal_wall_map() -> np.ndarray:
    """A room cut by a one-pixel diagonal wall (8-connected: its two sides touch only at
    corners), whose far side is entered through a slit 1 px wide at the wall's end."""
    g = np.zeros((40, 48), np.uint8)
    g[2:38, 2:46] = 255
    cv2.line(g, (2, 37), (34, 5), 0, 1, lineType=8)
    g[2:6, 34] = 0
    g[3, 34] = 255  # the slit
    return g


def gap_map() -> np.ndarray:
    """Two rooms split by a wall 2 px thick with a 1 px gap and a door 6 px wide in it, plus boxes."""
    g = np.zeros((36, 50), np.uint8)
    g[2:34, 2:48] = 255
    g[2:34, 24:26] = 0
    g[10, 24:26] = 255
    g[18:24, 24:26] = 255
    g[27:30, 8:11] = 0
    g[6:8, 38:44] = 0
    return g


def small_fan_map() -> np.ndarray:
    """A room beside a block cut by a fan of 1 px streaks and a slit 3 px wide."""
    g = np.zeros((40, 64), np.uint8)
    g[2:38, 2:30] = 255
    for deg in range(-40, 41, 10):
        t = np.radians(deg)
        cv2.line(g, (29, 20), (int(29 + 30 * np.cos(t)), int(20 + 30 * np.sin(t))), 255, 1, lineType=4)
    g[6:9, 29:50] = 255
    return g


MAPS = {"diagonal wall": (diagonal_wall_map, (6.5, 20.5)), "gaps": (gap_map, (6.5, 6.5)),
        "fan": (small_fan_map, (10.5, 20.5))}


@pytest.mark.parametrize("name", sorted(MAPS))
def test_the_oracle_is_what_a_beam_of_ours_reaches_from_a_drivable_cell(name):
    make, (x, y) = MAPS[name]
    world = World.from_image(make(), name=name)
    drivable = drivable_mask(world, RADIUS, x, y)
    obs = observable_mask(world, RADIUS, RANGE, x, y)
    brute = _brute_force(world.truth_u8, drivable, RANGE)
    expected = brute & ~world.thin_free
    assert np.array_equal(obs, expected), f"{int((obs != expected).sum())} cells differ"
    assert (brute & ~drivable).sum() > 10  # cells seen beyond where the robot stands


def test_one_notion_of_where_the_robot_can_get_to():
    """The oracle's drivable cells are the planner's: A*'s rule flooded over the fully known map."""
    world = World.from_image(gap_map())
    drivable = drivable_mask(world, RADIUS, 6.5, 6.5)
    grid = np.where(world.free, FREE, OCCUPIED).astype(np.uint8)
    d2 = np.rint(clearance(world.free).astype(np.float64) ** 2).astype(np.int32)
    assert np.array_equal(drivable, plannable_cells(grid, d2, 6.5, 6.5, RADIUS))
    assert (world.edt[drivable] > RADIUS + 1).all()
    assert drivable[14, 40] and not drivable[10, 24]  # the far room, through the door; not the gap


def test_nothing_is_seen_through_a_one_pixel_diagonal_wall():
    world = World.from_image(diagonal_wall_map())
    obs = observable_mask(world, RADIUS, RANGE, 6.5, 20.5)
    behind = world.reachable_from(6.5, 20.5) & ~drivable_mask(world, RADIUS, 6.5, 20.5)
    assert behind[30, 30]  # reachable (through the slit), yet no drivable cell lies behind the wall
    assert not obs[30, 30] and not obs[20:30, 25:40].any()
    # and the exact walk agrees with the LiDAR beam on every pair of a random map
    rng = np.random.default_rng(0)
    free = (rng.random((24, 24)) > 0.3).astype(np.uint8)
    for _ in range(3000):
        ax, ay, bx, by = (int(v) for v in rng.integers(0, 24, 4))
        if (ax, ay) == (bx, by):
            continue
        assert sees(free, ax, ay, bx, by) == _beam_sees(free, ax, ay, bx, by), (ax, ay, bx, by)
        assert sees(free, ax, ay, bx, by) == sees(free, bx, by, ax, ay)


@pytest.mark.parametrize("name", sorted(MAPS))
def test_the_completion_check_finds_every_frontier_a_drivable_pose_sees_into(name):
    """With G all known but a band of unknown cells, the check gives every unknown cell beside
    free space that a cell the robot can get to sees a marker within gamma, and no other."""
    make, (x, y) = MAPS[name]
    world = World.from_image(make(), name=name)
    from mars_gym.config import preset

    cfg = preset("map3").replace(max_range=RANGE, radius=RADIUS, obstacle_dist=2.0)
    ex = Explorer(world, cfg, completion_check=True)
    ex.reset(start=(x, y, 0.0))
    # G: the truth, but every cell right of x = 16 unknown
    grid = np.where(world.free, FREE, OCCUPIED).astype(np.uint8)
    grid[:, 16:] = UNKNOWN
    ex.grid[:] = grid
    d2 = np.rint(clearance(world.free).astype(np.float64) ** 2).astype(np.int32)
    ex.d2[:] = np.where(grid == OCCUPIED, 0, d2)
    ex._st.n_markers = 0
    ex.near_count[:] = 0
    added = ex._add_frontier_markers()
    stand = plannable_cells(ex.grid, ex.d2, x, y, RADIUS)
    free = (ex.grid == FREE).view(np.uint8)
    beside = cv2.dilate(free, np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8)) > 0
    unknown = np.argwhere((ex.grid == UNKNOWN) & beside)
    seen_into = [(uy, ux) for uy, ux in unknown
                 if any(stand[py, px] and (px - ux) ** 2 + (py - uy) ** 2 <= RANGE ** 2 and sees(free, px, py, ux, uy)
                        for py in range(max(0, uy - 12), min(grid.shape[0], uy + 13))
                        for px in range(max(0, ux - 12), min(grid.shape[1], ux + 13)))]
    assert added > 0 and seen_into
    mx, my = ex.marker_list.x[: ex.n_markers], ex.marker_list.y[: ex.n_markers]
    for uy, ux in seen_into:
        assert np.hypot(mx - ux, my - uy).min() <= cfg.gamma_px + 1.5, (ux, uy)
    for vx, vy, ux, uy in ex._views.values():
        assert stand[vy, vx] and sees(free, vx, vy, ux, uy)


def test_the_completion_check_skips_only_targets_no_walk_reaches():
    """``linked_cells`` lets the check skip a target without walking (a speck of free cells out in
    the unknown, as a noisy LiDAR leaves them): on a noisy G the views are exactly those of the
    unpruned search (every cell linked), and the specks are skipped."""
    from mars_gym.visibility import linked_cells, range_offsets, viewpoints_kernel

    rng = np.random.default_rng(5)
    h, w = 60, 80
    free = np.zeros((h, w), np.uint8)
    free[10:50, 5:40] = 1                                  # a room the robot stands in
    free[rng.random((h, w)) < 0.04] = 0                    # noise: cells marked occupied or unknown
    free[25:28, 38:70] = 1                                 # a corridor out into the unknown
    specks = rng.integers([0, 45], [h, w], size=(60, 2))  # free specks in the unknown, seen through
    free[specks[:, 0], specks[:, 1]] = 1
    stand = np.zeros((h, w), np.uint8)
    stand[15:45, 10:35] = free[15:45, 10:35]
    stand[20:40, 15:30] *= 2                               # at ease in the middle
    beside_free = cv2.dilate(free, np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8)) > 0
    ty, tx = np.nonzero((free == 0) & beside_free)
    off_x, off_y = range_offsets(30.0)
    gap_x, gap_y = range_offsets(3.0)
    args = (tx.astype(np.int64), ty.astype(np.int64), stand)
    linked = linked_cells(free, stand)
    pruned = viewpoints_kernel(free, *args, linked, off_x, off_y, gap_x, gap_y)
    every = viewpoints_kernel(free, *args, np.ones_like(free), off_x, off_y, gap_x, gap_y)
    for a, b in zip(pruned, every):
        np.testing.assert_array_equal(a, b)
    assert (pruned[0] >= 0).sum() > 10                     # views are found, beside the room and corridor
    lone = [(y, x) for y, x in specks if free[max(y - 1, 0):y + 2, max(x - 1, 0):x + 2].sum() == 1]
    assert lone and not any(linked[y, x] for y, x in lone)
    assert linked[30, 20] and linked[26, 60]               # the room and the corridor are linked
