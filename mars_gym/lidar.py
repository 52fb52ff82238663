"""The LiDAR: exact cell traversal fused with the update of G (Sec. 4.2, 4.6; design §4).

Each beam walks the grid from the robot's position with the Amanatides-Woo traversal, which visits
every cell the ray crosses, so a one-pixel diagonal wall never lets a beam through. The cells
before the hit become free, the hit cell occupied; an out-of-range beam frees every cell it
crosses up to ``max_range`` and ends in the cell at the range limit, which A2 may turn into a marker.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import njit
from .knowledge import FREE, OCCUPIED
from .raster import paint_min

__all__ = ["beam_angles", "scan", "cast_ray", "dda_start", "dda_start_dir", "dda_next"]

_INF = 1e30


def beam_angles(n_beams: int, scan_deg: float) -> np.ndarray:
    """nM relative angles spread evenly over sR degrees centred on the heading."""
    if n_beams < 1:
        raise ValueError(f"n_beams must be >= 1, got {n_beams}")
    if n_beams == 1:
        return np.zeros(1)
    half = math.radians(scan_deg) / 2.0
    if scan_deg >= 360.0:  # a full circle: do not cast the same beam twice
        return np.linspace(-math.pi, math.pi, n_beams, endpoint=False)
    return np.linspace(-half, half, n_beams)


@njit
def dda_start(x, y, angle):
    """Amanatides-Woo set-up of a ray from (x, y): start cell, steps, first crossings, deltas."""
    return dda_start_dir(x, y, math.cos(angle), math.sin(angle))


@njit(inline="always")
def dda_start_dir(x, y, dx, dy):
    """``dda_start`` for the ray whose direction's cosine and sine (dx, dy) the caller has (inlined,
    so that the paper's scan compiles as it did: the same time per beam, measured in one process)."""
    cx = int(math.floor(x))
    cy = int(math.floor(y))
    step_x = 1 if dx > 0 else -1
    step_y = 1 if dy > 0 else -1
    if dx > 1e-12:
        t_delta_x = 1.0 / dx
        t_max_x = (cx + 1 - x) / dx
    elif dx < -1e-12:
        t_delta_x = -1.0 / dx
        t_max_x = (x - cx) / -dx
    else:
        t_delta_x = _INF
        t_max_x = _INF
    if dy > 1e-12:
        t_delta_y = 1.0 / dy
        t_max_y = (cy + 1 - y) / dy
    elif dy < -1e-12:
        t_delta_y = -1.0 / dy
        t_max_y = (y - cy) / -dy
    else:
        t_delta_y = _INF
        t_max_y = _INF
    return cx, cy, step_x, step_y, t_max_x, t_max_y, t_delta_x, t_delta_y


@njit
def dda_next(cx, cy, step_x, step_y, t_max_x, t_max_y, t_delta_x, t_delta_y):
    """One step of the traversal: the next cell, the updated crossings, and the distance at which
    the ray enters the next cell."""
    if t_max_x < t_max_y:
        return cx + step_x, cy, t_max_x + t_delta_x, t_max_y, t_max_x
    return cx, cy + step_y, t_max_x, t_max_y + t_delta_y, t_max_y


@njit
def cast_ray(truth, x, y, angle, max_range):
    """Walk one ray from (x, y); returns (distance, end cell x, end cell y, hit).

    ``distance`` is where the ray enters the first obstacle cell (hit) or ``max_range``; the end
    cell is the obstacle cell, or the last free cell within range.
    """
    h, w = truth.shape
    cx, cy, step_x, step_y, t_max_x, t_max_y, t_delta_x, t_delta_y = dda_start(x, y, angle)
    t = 0.0
    last_x = cx
    last_y = cy
    while True:
        if cx < 0 or cy < 0 or cx >= w or cy >= h or truth[cy, cx] == 0:
            return t, cx, cy, True
        last_x = cx
        last_y = cy
        cx, cy, t_max_x, t_max_y, t = dda_next(cx, cy, step_x, step_y, t_max_x, t_max_y, t_delta_x, t_delta_y)
        if t > max_range:
            return max_range, last_x, last_y, False


@njit
def scan(truth, grid, d2, x, y, theta, rel_angles, max_range, readings, end_x, end_y, beam_free,
         off_x, off_y, off_d2, tally, counts, unknown_blocks, block_size):
    """One scan from pose (x, y, theta), fused with the update of G and of the clearance raster.

    Fills ``readings`` (px), ``end_x``/``end_y`` (end cells) and ``beam_free`` (out of range);
    returns the number of obstacle cells seen for the first time. The walk runs on flat indices
    and skips the bounds test for beams whose whole segment lies inside the map (measured: 1.4x).
    Coverage is counted as it grows: ``counts[0]`` known cells, ``counts[1]`` and ``counts[2]``
    free cells newly known where ``tally`` has bit 1 (observable) and bit 2 (reachable) set;
    ``unknown_blocks`` counts the unknown cells of each ``block_size`` square (the observation's
    unknown-space feature reads it in O(1) per marker).
    """
    h, w = truth.shape
    truth_flat = truth.ravel()
    grid_flat = grid.ravel()
    tally_flat = tally.ravel()
    new_obstacles = 0
    for b in range(rel_angles.shape[0]):
        angle = theta + rel_angles[b]
        cx, cy, step_x, step_y, t_max_x, t_max_y, t_delta_x, t_delta_y = dda_start(x, y, angle)
        far_x = x + max_range * math.cos(angle)
        far_y = y + max_range * math.sin(angle)
        inside = 0.0 <= far_x < w - 1 and 0.0 <= far_y < h - 1 and 0 <= cx < w and 0 <= cy < h
        idx = cy * w + cx
        step_row = step_y * w
        t = 0.0
        hit = False
        last = idx
        while True:
            if not inside and (cx < 0 or cy < 0 or cx >= w or cy >= h):
                hit = True
                break
            if truth_flat[idx] == 0:
                hit = True
                if grid_flat[idx] != OCCUPIED:
                    grid_flat[idx] = OCCUPIED
                    paint_min(d2, cx, cy, off_x, off_y, off_d2)
                    new_obstacles += 1
                    counts[0] += 1
                    unknown_blocks[cy // block_size, cx // block_size] -= 1
                break
            if grid_flat[idx] != FREE:  # unknown: a truth-free cell is never marked occupied
                grid_flat[idx] = FREE
                counts[0] += 1
                unknown_blocks[cy // block_size, cx // block_size] -= 1
                bits = tally_flat[idx]
                if bits & 1:
                    counts[1] += 1
                if bits & 2:
                    counts[2] += 1
            last = idx
            if t_max_x < t_max_y:
                t = t_max_x
                t_max_x += t_delta_x
                idx += step_x
                cx += step_x
            else:
                t = t_max_y
                t_max_y += t_delta_y
                idx += step_row
                cy += step_y
            if t > max_range:
                break
        if hit:
            readings[b] = t
            beam_free[b] = False
            end_x[b] = cx
            end_y[b] = cy
        else:
            readings[b] = max_range
            beam_free[b] = True
            end_x[b] = last % w
            end_y[b] = last // w
    return new_obstacles
