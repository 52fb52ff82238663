"""The knowledge map G (Sec. 4.1, design §2) and the metrics computed from it (design §9).

G is uint8 with the paper's values. Next to it the explorer keeps ``obstacle_d2``: for every cell
the squared distance (cell centre to cell centre) to the nearest *known* obstacle, capped. It is
updated by the LiDAR kernel whenever a new obstacle cell is seen, so clearance queries of free
access, A5 and A* cost one lookup.
"""

from __future__ import annotations

import numpy as np

from ._jit import njit

UNKNOWN = np.uint8(150)
FREE = np.uint8(255)
OCCUPIED = np.uint8(0)
D2_FAR = np.int32(1 << 30)  # no known obstacle within the painted radius

__all__ = ["UNKNOWN", "FREE", "OCCUPIED", "D2_FAR", "new_knowledge", "unknown_block_counts", "disk_offsets",
           "accuracy"]


def new_knowledge(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """G all unknown, and the clearance raster with no known obstacle."""
    grid = np.full(shape, UNKNOWN, dtype=np.uint8)
    d2 = np.full(shape, D2_FAR, dtype=np.int32)
    return grid, d2


def unknown_block_counts(shape: tuple[int, int], block_size: int) -> np.ndarray:
    """Cells per ``block_size`` square of a map all unknown: the start of the counts the LiDAR
    kernel lowers as cells become known (edge blocks are smaller)."""
    h, w = shape
    rows = np.minimum(block_size, h - np.arange(0, h, block_size))
    cols = np.minimum(block_size, w - np.arange(0, w, block_size))
    return np.outer(rows, cols).astype(np.int32)


def disk_offsets(radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integer offsets (dx, dy) with dx^2 + dy^2 <= radius^2, and their squared lengths."""
    r = int(np.floor(radius))
    ys, xs = np.mgrid[-r : r + 1, -r : r + 1]
    d2 = xs * xs + ys * ys
    keep = d2 <= radius * radius
    return (xs[keep].astype(np.int32), ys[keep].astype(np.int32), d2[keep].astype(np.int32))


@njit
def paint_obstacle_d2(d2, x, y, off_x, off_y, off_d2):
    """Lower ``d2`` around a newly known obstacle cell (x, y)."""
    h, w = d2.shape
    for i in range(off_x.shape[0]):
        xx = x + off_x[i]
        yy = y + off_y[i]
        if 0 <= xx < w and 0 <= yy < h:
            if off_d2[i] < d2[yy, xx]:
                d2[yy, xx] = off_d2[i]


def accuracy(grid: np.ndarray, free: np.ndarray) -> float:
    """Share (%) of known cells whose state matches the ground truth."""
    known = grid != UNKNOWN
    n_known = int(known.sum())
    if n_known == 0:
        return 100.0
    right = np.count_nonzero((grid == FREE) & free) + np.count_nonzero((grid == OCCUPIED) & ~free)
    return float(100.0 * right / n_known)
