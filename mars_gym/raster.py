"""Raster helpers shared by the core, the generator and the agents: one home for each.

- Disks of integer offsets and the kernels that paint them into a raster around a cell: add a
  count, set a flag, lower a squared distance; and a disk around a point that is no cell centre.
- The 8 neighbours of a cell, in the one order every grid search walks them (the order breaks ties,
  so it is part of the behaviour).
- The largest connected component of a mask, and the clearance (Euclidean distance to the nearest
  obstacle cell, the outside counting as obstacle).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ._jit import njit

__all__ = ["disk_offsets", "paint_add", "paint_set", "paint_min", "paint_disk_at", "NEIGHBOURS_DX", "NEIGHBOURS_DY",
           "neighbour",
           "largest_component", "clearance"]

#: the 8 neighbours (dx, dy), row by row from the top-left, as nested ``for dy, for dx`` loops walk them
NEIGHBOURS_DX = np.array([-1, 0, 1, -1, 1, -1, 0, 1], dtype=np.int64)
NEIGHBOURS_DY = np.array([-1, -1, -1, 0, 0, 1, 1, 1], dtype=np.int64)


@njit(inline="always")
def neighbour(x, y, nb, w, h):
    """The ``nb``-th (0-7) of the 8 neighbours of cell (x, y): (nx, ny, inside a w x h raster)."""
    nx = x + NEIGHBOURS_DX[nb]
    ny = y + NEIGHBOURS_DY[nb]
    return nx, ny, 0 <= nx < w and 0 <= ny < h


def disk_offsets(radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integer offsets (dx, dy) with dx^2 + dy^2 <= radius^2, and their squared lengths."""
    r = int(np.floor(radius))
    ys, xs = np.mgrid[-r : r + 1, -r : r + 1]
    d2 = xs * xs + ys * ys
    keep = d2 <= radius * radius
    return (xs[keep].astype(np.int32), ys[keep].astype(np.int32), d2[keep].astype(np.int32))


@njit
def paint_add(raster, x, y, off_x, off_y, delta):
    """Add ``delta`` to the cells at (x, y) + offsets (those inside the raster)."""
    h, w = raster.shape
    for i in range(off_x.shape[0]):
        xx = x + off_x[i]
        yy = y + off_y[i]
        if 0 <= xx < w and 0 <= yy < h:
            raster[yy, xx] += delta


@njit
def paint_set(raster, x, y, off_x, off_y, value):
    """Set the cells at (x, y) + offsets to ``value``."""
    h, w = raster.shape
    for i in range(off_x.shape[0]):
        xx = x + off_x[i]
        yy = y + off_y[i]
        if 0 <= xx < w and 0 <= yy < h:
            raster[yy, xx] = value


@njit
def paint_min(raster, x, y, off_x, off_y, values):
    """Lower the cells at (x, y) + offsets to ``values`` (one per offset) where these are smaller."""
    h, w = raster.shape
    for i in range(off_x.shape[0]):
        xx = x + off_x[i]
        yy = y + off_y[i]
        if 0 <= xx < w and 0 <= yy < h:
            if values[i] < raster[yy, xx]:
                raster[yy, xx] = values[i]


@njit
def paint_disk_at(raster, cx, cy, r2, value):
    """Set the cells whose centre lies closer than sqrt(r2) to the point (cx, cy)."""
    h, w = raster.shape
    r = math.sqrt(r2)
    for y in range(max(0, int(math.floor(cy - r))), min(h, int(math.ceil(cy + r)) + 1)):
        for x in range(max(0, int(math.floor(cx - r))), min(w, int(math.ceil(cx + r)) + 1)):
            ddx = x + 0.5 - cx
            ddy = y + 0.5 - cy
            if ddx * ddx + ddy * ddy < r2:
                raster[y, x] = value


def largest_component(mask: np.ndarray, connectivity: int = 4) -> np.ndarray:
    """The largest connected component of ``mask`` (bool); all False when ``mask`` is empty."""
    _, labels = cv2.connectedComponents(np.asarray(mask, dtype=np.uint8), connectivity=connectivity)
    counts = np.bincount(labels.ravel())
    counts[0] = 0
    if counts.max() == 0:
        return np.zeros(mask.shape, dtype=bool)
    return labels == int(np.argmax(counts))


def clearance(free: np.ndarray) -> np.ndarray:
    """float32 distance (px) from each cell centre to the nearest obstacle cell centre; outside
    the raster counts as obstacle."""
    padded = np.pad(np.asarray(free, dtype=np.uint8), 1, constant_values=0)
    dist = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return np.ascontiguousarray(dist[1:-1, 1:-1].astype(np.float32))
