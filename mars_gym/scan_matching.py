"""Scan matching: the odometry's pose corrected by fitting the scan to the fused map (docs/realism.md).

Real-time correlative scan matching (Olson 2009, the front end of Cartographer and Karto): every
pose of a window around the odometry's prediction, on a lattice of ``step_px`` and ``step_rad``, is
scored by how well the scan's returns fall on G's obstacles, read from a likelihood field
``exp(-d^2 / 2 sigma^2)`` of the squared distance to the nearest obstacle of G (the clearance
raster the explorer keeps anyway, so the field costs nothing to build), less a prior around the
prediction. The best lattice pose is then refined by a local search with halving steps (the role
Gauss-Newton plays in Hector SLAM), down to ``REFINE_TO_PX``.

A return is scored in the cell it ends in, the cell ``fusion.fuse`` marks as its hit: the range
ends where the beam enters its obstacle cell, so a field interpolated between cell centres would
pull every pose half a cell into the walls, and the map with it.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import njit

__all__ = ["likelihood_table", "match_scan", "scan_score", "REFINE_TO_PX"]

#: a return is scored this far beyond its range (px): inside the cell it entered last
_BEYOND = 1e-3
#: the local search stops when its step falls below this (px; the turn step shrinks with it)
REFINE_TO_PX = 0.05


def likelihood_table(sigma_px: float, max_d2: int) -> np.ndarray:
    """The log-likelihood of a return at squared distance 0 .. max_d2 from G's nearest obstacle:
    -d2 / 2 sigma^2, and beyond it (or with no obstacle near) the value at max_d2 (an outlier)."""
    d2 = np.arange(max_d2 + 1, dtype=np.float64)
    table = -d2 / (2.0 * sigma_px * sigma_px)
    return np.append(table, table[-1])


@njit(inline="always")
def _field(d2, table, ex, ey):
    h, w = d2.shape
    cx = int(math.floor(ex))
    cy = int(math.floor(ey))
    top = table.shape[0] - 1
    if cx < 0 or cy < 0 or cx >= w or cy >= h:
        return table[top]
    v = d2[cy, cx]
    return table[v] if v < top else table[top]


@njit
def scan_score(d2, table, x, y, theta, rel_angles, readings, returned):
    """How well the returns of a scan taken at (x, y, theta) fall on G's obstacles, and how many
    returns landed where the field is non-zero."""
    total = 0.0
    used = 0
    for b in range(rel_angles.shape[0]):
        if not returned[b]:
            continue
        a = theta + rel_angles[b]
        r = readings[b] + _BEYOND
        ex = x + r * math.cos(a)
        ey = y + r * math.sin(a)
        v = _field(d2, table, ex, ey)
        if v > table[table.shape[0] - 1]:
            used += 1
        total += v
    return total, used


@njit
def match_scan(d2, table, x, y, theta, rel_angles, readings, returned, window_px, window_rad, step_px, step_rad,
               min_returns, prior_px, prior_rad):
    """The pose near (x, y, theta) at which the scan fits G best; the prediction itself when fewer
    than ``min_returns`` returns fall near a known obstacle (nothing to match against yet).
    Returns (x, y, theta, matched).

    The fit is the score less a Gaussian prior around the odometry's prediction (sd ``prior_px``
    and ``prior_rad``, per return that scored; Cartographer's correlative matcher weighs its
    translation and rotation deltas so): along a corridor the scan cannot tell where it is, and
    the odometry must."""
    n = rel_angles.shape[0]
    # the returns that land near an obstacle G knows: the rest see new ground, no evidence of the pose
    inlier = np.zeros(n, dtype=np.bool_)
    top = table.shape[0] - 1
    h, w = d2.shape
    used = 0
    for b in range(n):
        if returned[b]:
            a = theta + rel_angles[b]
            r = readings[b] + _BEYOND
            cx = int(math.floor(x + r * math.cos(a)))
            cy = int(math.floor(y + r * math.sin(a)))
            if 0 <= cx < w and 0 <= cy < h and d2[cy, cx] < top:
                inlier[b] = True
                used += 1
    if used < min_returns:
        return x, y, theta, False
    returned = inlier
    base, _ = scan_score(d2, table, x, y, theta, rel_angles, readings, returned)
    wt = 0.5 / (prior_px * prior_px)
    wr = 0.5 / (prior_rad * prior_rad)
    nxy = int(math.floor(window_px / step_px + 1e-9))
    nth = int(math.floor(window_rad / step_rad + 1e-9))
    cos_r = np.empty(n)
    sin_r = np.empty(n)
    best = base
    bx = x
    by = y
    bth = theta
    for it in range(-nth, nth + 1):
        th = theta + it * step_rad
        for b in range(n):
            r = readings[b] + _BEYOND
            cos_r[b] = r * math.cos(th + rel_angles[b])
            sin_r[b] = r * math.sin(th + rel_angles[b])
        for iy in range(-nxy, nxy + 1):
            yy = y + iy * step_px
            for ix in range(-nxy, nxy + 1):
                if ix == 0 and iy == 0 and it == 0:
                    continue
                xx = x + ix * step_px
                total = -wt * (ix * ix + iy * iy) * step_px * step_px - wr * (it * step_rad) ** 2
                for b in range(n):
                    if returned[b]:
                        total += _field(d2, table, xx + cos_r[b], yy + sin_r[b])
                if total > best:
                    best = total
                    bx = xx
                    by = yy
                    bth = th
    # refine: move while a neighbour fits better, else halve the steps
    sx = 0.5 * step_px
    sth = 0.5 * step_rad
    best, _ = scan_score(d2, table, bx, by, bth, rel_angles, readings, returned)
    best -= wt * ((bx - x) ** 2 + (by - y) ** 2) + wr * (bth - theta) ** 2
    while sx >= REFINE_TO_PX:
        moved = False
        for k in range(6):
            cx = bx + (sx if k == 0 else -sx if k == 1 else 0.0)
            cy = by + (sx if k == 2 else -sx if k == 3 else 0.0)
            cth = bth + (sth if k == 4 else -sth if k == 5 else 0.0)
            if abs(cx - x) > window_px or abs(cy - y) > window_px or abs(cth - theta) > window_rad:
                continue
            total, _ = scan_score(d2, table, cx, cy, cth, rel_angles, readings, returned)
            total -= wt * ((cx - x) ** 2 + (cy - y) ** 2) + wr * (cth - theta) ** 2
            if total > best:
                best = total
                bx = cx
                by = cy
                bth = cth
                moved = True
        if not moved:
            sx *= 0.5
            sth *= 0.5
    return bx, by, math.atan2(math.sin(bth), math.cos(bth)), True
