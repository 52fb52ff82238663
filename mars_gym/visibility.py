"""Line of sight between cell centres, as the LiDAR's own traversal walks it (design §1, §5).

A beam from a pose at a cell's centre aimed at another cell's centre crosses the cells the
Amanatides-Woo traversal of ``lidar.scan`` visits. Here that walk runs in integer arithmetic, so
it is exact: the crossings of the segment with the grid lines are compared as fractions. Where
the segment passes exactly through a lattice corner, a real beam (whose heading is never exactly
that angle) passes it on one side or the other, and on the same side at every corner of the
segment: ``x_first`` picks the side. A cell *sees* another when either side's walk crosses only
free cells; the relation is symmetric, so it may be walked from either end.

Two users: the observable oracle (``world.observable_mask``: a cell counts when a drivable cell
sees it, within range) and the completion check (``Explorer``: a frontier counts when a cell the
planner reaches sees into its unknown neighbour, in G).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ._jit import njit

__all__ = ["walk_clear", "sees", "range_offsets", "observable_kernel", "viewpoints_kernel", "linked_cells", "CROSS"]


@njit(inline="always")
def _walk(free, ax, ay, bx, by, x_first):
    """The exact walk from centre (ax, ay) towards centre (bx, by) over the cells between its
    ends, stopping at the first that is not free (``free == 0``): (all free, the last cell walked,
    or (ax, ay) when there is none). ``x_first``: at a corner, step x before y (the beam passes
    the corner on that side)."""
    dx = bx - ax
    dy = by - ay
    sx = 1 if dx > 0 else -1
    sy = 1 if dy > 0 else -1
    adx = abs(dx)
    ady = abs(dy)
    # the k-th crossing of a vertical grid line lies at s = (2k + 1) / (2 adx) of the segment, the
    # m-th of a horizontal one at (2m + 1) / (2 ady): compare (2k + 1) ady with (2m + 1) adx
    next_x = ady
    next_y = adx
    x = ax
    y = ay
    for _ in range(adx + ady - 1):  # the last step enters (bx, by)
        if next_x < next_y or (next_x == next_y and x_first):
            x += sx
            next_x += 2 * ady
        else:
            y += sy
            next_y += 2 * adx
        if free[y, x] == 0:
            return False, x, y
    return True, x, y


@njit(inline="always")
def walk_clear(free, ax, ay, bx, by, x_first):
    """True when every cell the segment from centre (ax, ay) to centre (bx, by) crosses between
    its ends is free (``free != 0``); neither end is tested (``_walk``)."""
    return _walk(free, ax, ay, bx, by, x_first)[0]


@njit(inline="always")
def sees(free, ax, ay, bx, by):
    """Cell (ax, ay) and cell (bx, by) see each other: a beam between their centres, passed on
    either side of any corner it grazes, crosses only free cells between them."""
    return walk_clear(free, ax, ay, bx, by, True) or walk_clear(free, ax, ay, bx, by, False)


def range_offsets(max_range: float) -> tuple[np.ndarray, np.ndarray]:
    """Integer offsets (dx, dy) != (0, 0) with dx^2 + dy^2 <= max_range^2, nearest first (ties
    in raster order): the cells a pose at a cell centre may see, searched in that order."""
    r = int(math.floor(max_range))
    ys, xs = np.mgrid[-r : r + 1, -r : r + 1]
    d2 = (xs * xs + ys * ys).ravel()
    keep = (d2 <= max_range * max_range) & (d2 > 0)
    order = np.argsort(d2[keep], kind="stable")
    return xs.ravel()[keep][order].astype(np.int64), ys.ravel()[keep][order].astype(np.int64)


@njit
def observable_kernel(free, candidates, drivable, off_x, off_y):
    """Every drivable cell, and every candidate cell that some drivable cell within the offsets
    sees (``sees``, walked on ``free``). Searched from the candidate outwards, nearest first, so
    that a cell beside the drivable space is settled in a few steps."""
    h, w = free.shape
    out = np.zeros((h, w), dtype=np.bool_)
    n_off = off_x.shape[0]
    for y in range(h):
        for x in range(w):
            if drivable[y, x] != 0:
                out[y, x] = True
                continue
            if candidates[y, x] == 0:
                continue
            for i in range(n_off):
                px = x + off_x[i]
                py = y + off_y[i]
                if px < 0 or py < 0 or px >= w or py >= h or drivable[py, px] == 0:
                    continue
                if sees(free, x, y, px, py):
                    out[y, x] = True
                    break
    return out


@njit
def _cell_before(free, ax, ay, bx, by):
    """The last cell before (bx, by) on a clear walk from (ax, ay) (``sees`` holds): (x, y)."""
    _, x, y = _walk(free, ax, ay, bx, by, walk_clear(free, ax, ay, bx, by, True))
    return x, y


#: a cell and its 4 neighbours (the 4-steps a walk takes), for ``cv2.dilate``
CROSS = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8)


def linked_cells(free: np.ndarray, stand: np.ndarray) -> np.ndarray:
    """The cells from which a walk may reach a cell where the robot may stand (``stand != 0``):
    those cells themselves, and every free cell joined by 4-steps over free cells to a free cell
    beside one (uint8, 1 where linked). A walk (``_walk``) steps 4-adjacent cells, all free
    between its ends, so a target with no linked 4-neighbour is seen from no such cell: the
    completion check skips it without walking (noise leaves specks of free cells in the unknown,
    whose unknown neighbours would each cost a failed walk from every cell in range)."""
    free_u8 = (free != 0).view(np.uint8)
    labels_n, labels = cv2.connectedComponents(free_u8, connectivity=4)
    stand_u8 = (stand != 0).view(np.uint8)
    touched = labels[(cv2.dilate(stand_u8, CROSS) > 0) & (free_u8 != 0)]
    linked_label = np.zeros(labels_n, dtype=np.uint8)
    linked_label[touched] = 1
    linked_label[0] = 0  # the label of every cell that is not free
    return linked_label[labels] | stand_u8


@njit(inline="always")
def _beside_linked(linked, x, y):
    """A 4-neighbour of cell (x, y) is linked (``linked_cells``)."""
    h, w = linked.shape
    return ((x > 0 and linked[y, x - 1] != 0) or (x + 1 < w and linked[y, x + 1] != 0)
            or (y > 0 and linked[y - 1, x] != 0) or (y + 1 < h and linked[y + 1, x] != 0))


@njit
def viewpoints_kernel(free, targets_x, targets_y, stand, linked, off_x, off_y, gap_x, gap_y):
    """For each target cell in turn (an unknown cell of G: it need not be free), the nearest cell
    where the robot may stand that sees it over ``free`` cells, and the free cell before the
    target on that line: (vx, vy, fx, fy) per target, -1 where none sees it or where a target
    given a view lies within the ``gap`` offsets (markers gamma apart: A2's spacing). ``stand``
    is 2 where the robot stands at ease (clear of its obstacle cone), 1 where it may stand: the
    nearest cell at ease wins, else the nearest where it may. ``linked`` is
    ``linked_cells(free, stand)``: a target with no linked neighbour is seen from nowhere."""
    h, w = free.shape
    n = targets_x.shape[0]
    out_vx = np.full(n, -1, dtype=np.int64)
    out_vy = np.full(n, -1, dtype=np.int64)
    out_fx = np.full(n, -1, dtype=np.int64)
    out_fy = np.full(n, -1, dtype=np.int64)
    claimed = np.zeros((h, w), dtype=np.bool_)
    for j in range(n):
        x = targets_x[j]
        y = targets_y[j]
        if claimed[y, x] or not _beside_linked(linked, x, y):
            continue
        for i in range(off_x.shape[0]):
            px = x + off_x[i]
            py = y + off_y[i]
            if px < 0 or py < 0 or px >= w or py >= h or stand[py, px] == 0:
                continue
            if out_vx[j] >= 0 and stand[py, px] < 2:
                continue  # a view is found: only one at ease can do better
            if sees(free, px, py, x, y):
                out_vx[j] = px
                out_vy[j] = py
                if stand[py, px] == 2:
                    break
        if out_vx[j] >= 0:
            fx, fy = _cell_before(free, out_vx[j], out_vy[j], x, y)
            out_fx[j] = fx
            out_fy[j] = fy
            for k in range(gap_x.shape[0]):
                cx = fx + gap_x[k]
                cy = fy + gap_y[k]
                if 0 <= cx < w and 0 <= cy < h:
                    claimed[cy, cx] = True
    return out_vx, out_vy, out_fx, out_fy
