"""The differential-drive robot and its collision with the ground truth (Sec. 4.3, design §3).

The robot is a disk of radius r. It overlaps an obstacle when the centre of an obstacle cell (or
of a cell outside the image) lies within r of its centre. A step that would overlap one keeps the
heading change but not the translation; the pose still counts.
"""

from __future__ import annotations

import math

from ._jit import njit

__all__ = ["collides", "obstacle_within", "step"]


@njit
def collides(truth, edt, x, y, radius):
    """True when an obstacle cell centre lies within ``radius`` of (x, y)."""
    h, w = truth.shape
    cx = int(math.floor(x))
    cy = int(math.floor(y))
    if cx < 0 or cy < 0 or cx >= w or cy >= h:
        return True
    if edt[cy, cx] > radius + 0.7072:  # the cell centre is at most sqrt(2)/2 from (x, y)
        return False
    return obstacle_within(truth, x, y, radius)


@njit
def obstacle_within(grid, x, y, radius):
    """True when a cell of value 0 (an obstacle of the ground truth, or of G), or a cell outside
    the grid, has its centre within ``radius`` of (x, y)."""
    h, w = grid.shape
    cx = int(math.floor(x))
    cy = int(math.floor(y))
    r = int(math.ceil(radius)) + 1
    r2 = radius * radius
    for yy in range(cy - r, cy + r + 1):
        for xx in range(cx - r, cx + r + 1):
            ddx = xx + 0.5 - x
            ddy = yy + 0.5 - y
            if ddx * ddx + ddy * ddy <= r2:
                if xx < 0 or yy < 0 or xx >= w or yy >= h or grid[yy, xx] == 0:
                    return True
    return False


@njit
def step(truth, edt, x, y, theta, v_left, v_right, wheel_base, radius):
    """One pose of differential drive; wheel speeds in px per pose.

    v = (vL + vR) / 2, w = (vR - vL) / L, dx = v cos(theta), dy = v sin(theta), dtheta = w.
    Returns the new (x, y, theta) and whether the translation was blocked.
    """
    v = 0.5 * (v_left + v_right)
    w = (v_right - v_left) / wheel_base
    new_theta = theta + w
    new_theta = math.atan2(math.sin(new_theta), math.cos(new_theta))
    if v == 0.0:
        return x, y, new_theta, False
    nx = x + v * math.cos(theta)
    ny = y + v * math.sin(theta)
    if collides(truth, edt, nx, ny, radius):
        return x, y, new_theta, True
    return nx, ny, new_theta, False
