"""The marker list as arrays: addition (Algorithm A2) and removal (Algorithm A4), design §5.

A marker is an integer cell (x, y), the index of the pose whose scan placed it, and an id. The
list is kept in id order (removal compacts it stably), so every rule that walks it is reproducible.

Two rasters make A2's tests one lookup each:
- ``near_count[y, x]``: how many markers lie closer than gamma to cell (x, y). A2 as printed
  compares every proposal with every marker; this gives the same answer.
- ``blocked[y, x]``: 1 within gamma/2 of a visited or abandoned target (design §7), where no new
  marker is placed, so that a spot that is never fully seen cannot draw markers back for ever.
"""

from __future__ import annotations

import numpy as np

from ._jit import njit
from .knowledge import OCCUPIED, UNKNOWN
from .raster import paint_add, paint_set

__all__ = ["MarkerList", "unknown_around", "add_from_scan", "remove_known", "remove_at", "can_host",
           "remove_unhostable", "cluster_labels"]


@njit
def unknown_around(grid, x, y):
    """True when cell (x, y) or one of its 8 neighbours is unknown (A2 lines 15-25, A4 lines 4-14)."""
    h, w = grid.shape
    for yy in range(y - 1, y + 2):
        if yy < 0 or yy >= h:
            continue
        for xx in range(x - 1, x + 2):
            if 0 <= xx < w and grid[yy, xx] == UNKNOWN:
                return True
    return False


@njit
def add_from_scan(grid, end_x, end_y, beam_free, pose_index, mx, my, mborn, mid, n, next_id,
                  near_count, blocked, gamma_x, gamma_y):
    """A2: each out-of-range beam proposes its end cell; returns the new (n, next_id).

    A proposal becomes a marker when no marker lies closer than gamma, it is not near a visited or
    abandoned spot, and its cell or one of its 8 neighbours is unknown. A2's ``while kappa`` loop
    is read as one pass over M (design §5). The caller leaves room for one marker per beam.
    """
    h, w = grid.shape
    for b in range(end_x.shape[0]):
        if not beam_free[b]:
            continue
        x = end_x[b]
        y = end_y[b]
        if x < 0 or y < 0 or x >= w or y >= h:
            continue
        if near_count[y, x] != 0 or blocked[y, x] != 0:
            continue
        if not unknown_around(grid, x, y):
            continue
        mx[n] = x
        my[n] = y
        mborn[n] = pose_index
        mid[n] = next_id
        paint_add(near_count, x, y, gamma_x, gamma_y, 1)
        n += 1
        next_id += 1
    return n, next_id


@njit
def remove_at(i, mx, my, mborn, mid, n, near_count, gamma_x, gamma_y):
    """Remove marker i, keeping the order of the rest; returns the new n."""
    paint_add(near_count, mx[i], my[i], gamma_x, gamma_y, -1)
    for j in range(i, n - 1):
        mx[j] = mx[j + 1]
        my[j] = my[j + 1]
        mborn[j] = mborn[j + 1]
        mid[j] = mid[j + 1]
    return n - 1


@njit
def _compact(keep, mx, my, mborn, mid, n, near_count, gamma_x, gamma_y, target_id):
    """Keep the markers where ``keep`` is True, in order; the others leave the rasters.
    Returns (new n, whether the marker with id ``target_id`` left)."""
    kept = 0
    target_left = False
    for i in range(n):
        if keep[i]:
            mx[kept] = mx[i]
            my[kept] = my[i]
            mborn[kept] = mborn[i]
            mid[kept] = mid[i]
            kept += 1
        else:
            paint_add(near_count, mx[i], my[i], gamma_x, gamma_y, -1)
            if mid[i] == target_id:
                target_left = True
    return kept, target_left


@njit
def _near(mx, my, i, x, y, reach2):
    ddx = mx[i] + 0.5 - x
    ddy = my[i] + 0.5 - y
    return ddx * ddx + ddy * ddy <= reach2


@njit
def remove_known(grid, mx, my, mborn, mid, n, near_count, gamma_x, gamma_y, target_id, x, y, reach):
    """A4: drop every marker whose cell and 8 neighbours are all known.

    Only markers within ``reach`` of (x, y) are tested: the last scan changed no cell farther
    away, so the others cannot have changed (pass a huge ``reach`` to test all).
    Returns (new n, whether the marker with id ``target_id`` was among them).
    """
    keep = np.ones(n, dtype=np.bool_)
    reach2 = reach * reach
    for i in range(n):
        if _near(mx, my, i, x, y, reach2) and not unknown_around(grid, mx[i], my[i]):
            keep[i] = False
    return _compact(keep, mx, my, mborn, mid, n, near_count, gamma_x, gamma_y, target_id)


@njit
def can_host(grid, d2, x, y, off_x, off_y, block_r2):
    """Could the robot ever stand within reach of cell (x, y)? True when some cell of the reach
    disk (``off_x``, ``off_y``, nearest first, so that an open spot answers at once) is not a
    known obstacle and has known clearance above ``block_r2`` (the robot's radius, squared).
    Known cells never change and the clearance raster only falls, so a False is final."""
    h, w = grid.shape
    for i in range(off_x.shape[0]):
        xx = x + off_x[i]
        yy = y + off_y[i]
        if 0 <= xx < w and 0 <= yy < h and grid[yy, xx] != OCCUPIED and d2[yy, xx] > block_r2:
            return True
    return False


@njit
def remove_unhostable(grid, d2, mx, my, mborn, mid, n, near_count, gamma_x, gamma_y, blocked, blk_x, blk_y,
                      target_id, x, y, within, off_x, off_y, block_r2):
    """The pruning rule's local test: drop the markers within ``within`` of (x, y) that no robot
    pose could reach (``can_host`` is False), and block their spots as abandonment does.
    Returns (new n, whether the marker with id ``target_id`` was among them, how many)."""
    keep = np.ones(n, dtype=np.bool_)
    within2 = within * within
    for i in range(n):
        if _near(mx, my, i, x, y, within2) and not can_host(grid, d2, mx[i], my[i], off_x, off_y, block_r2):
            keep[i] = False
            paint_set(blocked, mx[i], my[i], blk_x, blk_y, 1)
    kept, target_dropped = _compact(keep, mx, my, mborn, mid, n, near_count, gamma_x, gamma_y, target_id)
    return kept, target_dropped, n - kept


class MarkerList:
    """Storage for the markers: parallel arrays with a count, grown on demand."""

    def __init__(self, capacity: int = 256):
        self.x = np.zeros(capacity, dtype=np.int32)
        self.y = np.zeros(capacity, dtype=np.int32)
        self.born = np.zeros(capacity, dtype=np.int64)
        self.id = np.zeros(capacity, dtype=np.int64)

    @property
    def capacity(self) -> int:
        return self.x.shape[0]

    def ensure(self, needed: int) -> None:
        """Grow (doubling) so that ``needed`` markers fit."""
        if needed <= self.capacity:
            return
        size = self.capacity
        while size < needed:
            size *= 2
        for name in ("x", "y", "born", "id"):
            old = getattr(self, name)
            new = np.zeros(size, dtype=old.dtype)
            new[: old.shape[0]] = old
            setattr(self, name, new)


@njit
def cluster_labels(xs, ys, link):
    """Cluster of every marker: markers chained by links shorter than ``link`` share a label (the
    smallest index among them). A breadth-first search over a grid hash of cell ``link``."""
    n = xs.shape[0]
    cell_x = np.floor(xs / link).astype(np.int64)
    cell_y = np.floor(ys / link).astype(np.int64)
    key = cell_y * 1_000_003 + cell_x
    order = np.argsort(key)
    sorted_key = key[order]
    label = np.full(n, -1, dtype=np.int64)
    queue = np.empty(n, dtype=np.int64)
    l2 = link * link
    for s in range(n):
        if label[s] >= 0:
            continue
        label[s] = s
        head = 0
        tail = 1
        queue[0] = s
        while head < tail:
            cur = queue[head]
            head += 1
            for dy in range(-1, 2):
                for dx in range(-1, 2):
                    k = (cell_y[cur] + dy) * 1_000_003 + cell_x[cur] + dx
                    j = np.searchsorted(sorted_key, k)
                    while j < n and sorted_key[j] == k:
                        m = order[j]
                        j += 1
                        if label[m] < 0 and (xs[m] - xs[cur]) ** 2 + (ys[m] - ys[cur]) ** 2 < l2:
                            label[m] = s
                            queue[tail] = m
                            tail += 1
    return label
