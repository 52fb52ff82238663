"""The knowledge map G (Sec. 4.1, design §2) and the metrics computed from it (design §9).

G is uint8 with the paper's values. Next to it the explorer keeps ``obstacle_d2``: for every cell
the squared distance (cell centre to cell centre) to the nearest *known* obstacle, capped. It is
updated by the LiDAR kernel whenever a new obstacle cell is seen, so clearance queries of free
access, A5 and A* cost one lookup.
"""

from __future__ import annotations

import numpy as np

UNKNOWN = np.uint8(150)
FREE = np.uint8(255)
OCCUPIED = np.uint8(0)
D2_FAR = np.int32(1 << 30)  # no known obstacle within the painted radius

__all__ = ["UNKNOWN", "FREE", "OCCUPIED", "D2_FAR", "new_knowledge", "unknown_block_counts", "accuracy"]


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


def accuracy(grid: np.ndarray, free: np.ndarray) -> float:
    """Share (%) of known cells whose state matches the ground truth."""
    known = grid != UNKNOWN
    n_known = int(known.sum())
    if n_known == 0:
        return 100.0
    right = np.count_nonzero((grid == FREE) & free) + np.count_nonzero((grid == OCCUPIED) & ~free)
    return float(100.0 * right / n_known)
