"""Scan matching: the odometry's pose corrected by fitting the scan to the fused map (docs/realism.md).

A return says two things of G: the cells its beam passed are free, and the cell it ends in is an
obstacle. So its end lies on the boundary of G's free space, and the residual of a return at a
candidate pose is its end's *signed distance* to that boundary (``boundary_residual``): exact,
point to square, within ``REACH`` cells, zero on the boundary, growing linearly in front of a wall
and behind it, with the boundary's normal as its gradient. The fit is sub-pixel with no
interpolation (an interpolated field pulls every end half a cell into its wall). An end in a cell
no beam has touched says nothing (a wall's cells not hit yet, ground beyond the last range), and
a return with no obstacle of G near its end at the prediction is new ground, left out.

``match_scan`` minimises the weighted squared residuals (weight ``1 / (sigma^2 + sd(range)^2)``,
Cauchy-robust) plus the prediction's prior by Gauss-Newton, as Hector SLAM's front end does. The
prior is the odometry's own covariance, propagated pose by pose (``odometry.propagate_covariance``)
and replaced by the fit's after each match, as in an EKF: it holds what the scan cannot tell and
lets go where the scan can. Where Gauss-Newton ends on a poor fit (fewer than half its returns
within ``GOOD_FIT_PX``), a real-time correlative search (Olson 2009, the front end of Cartographer
and Karto) scores every pose of a lattice over the window and Gauss-Newton starts again from the
best one.

Status (docs/realism.md): it holds the pose with exact odometry increments (0.09 px RMS over
20,000 poses on map2, ideal sensor), and with a gyro's heading and a LiDAR of a few centimetres'
error (``matched_gyro``) to a twentieth of a pixel (median) on small generated maps, reading
every return out to the sensor's datasheet range (``sensor.SensorConfig.max_range_m``). Where G,
fused only to the robot's range, has no wall near a hall's returns, the halls' map
(``explorer.Halls``: a hall's scans fused further, their far walls drawn) stands in for G's
unknown cells. On maps whose halls are wider than the sensor's range it still drifts a few pixels
after a stretch with no wall in reach (nothing here relocalises or closes a loop), and under the
LDS-01's noise and 3.5 m it is lost: one scan pins the pose to only a quarter of a pixel and the
map carries each error on.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import njit
from .knowledge import FREE, OCCUPIED, UNKNOWN

__all__ = ["match_scan", "boundary_residual", "scan_cost", "REACH", "GOOD_FIT_PX"]

#: cells searched around a return's end for G's boundary: residuals are exact up to this (px)
REACH = 2
#: a return is scored this far beyond its range (px): inside the cell it entered last, where the
#: side of the boundary it lies on is defined
_BEYOND = 1e-3
#: a fit is good where a return's residual is within this (px)
GOOD_FIT_PX = 1.0
#: Gauss-Newton stops after this many steps, or when a step moves the pose less than _CONVERGED px
_ITERATIONS = 8
_CONVERGED = 1e-3
#: the Cauchy loss's scale (squared residuals in sds): beyond about 2 sd a return's weight falls
_ROBUST = 4.0
#: one Gauss-Newton step moves the pose at most this far
_MAX_STEP_PX = 0.5
_MAX_STEP_RAD = math.radians(0.5)
#: the lattice's tie-break: a candidate's cost grows by this per squared step from the prediction
_TIE = 1e-6


@njit(inline="always")
def _square_distance2(px, py, qx, qy):
    """Squared distance from (px, py) to cell (qx, qy)'s square [qx, qx+1] x [qy, qy+1], and its
    vector from the square's nearest point."""
    nx = min(max(px, qx), qx + 1.0)
    ny = min(max(py, qy), qy + 1.0)
    dx = px - nx
    dy = py - ny
    return dx * dx + dy * dy, dx, dy


@njit
def boundary_residual(grid, halls, px, py):
    """The signed distance (px) of the point (px, py) to the boundary of G's free space and its
    gradient: (s, gx, gy, ok, walls). A cell G leaves unknown is read from ``halls`` (of G's shape:
    the halls' map, which only the matcher reads; G itself where there is none). In a free cell
    s >= 0 is the distance to the nearest cell that is not free (the free space must end where the
    return does); in an obstacle cell s <= 0 is less the distance to the nearest free cell. ok is
    False in an unknown cell (no beam has said anything there: a wall's cells no beam hit yet,
    ground beyond the last range) and where the other side lies beyond ``REACH`` cells; walls says
    whether an obstacle is that near."""
    h, w = grid.shape
    cx = int(math.floor(px))
    cy = int(math.floor(py))
    if not (0 <= cx < w and 0 <= cy < h):
        return 0.0, 0.0, 0.0, False, False
    inside = grid[cy, cx]
    if inside == UNKNOWN:
        inside = halls[cy, cx]
    far = (REACH + 1.0) * (REACH + 1.0)
    best = far
    vx = 0.0
    vy = 0.0
    walls = False
    for qy in range(max(cy - REACH, 0), min(cy + REACH + 1, h)):
        for qx in range(max(cx - REACH, 0), min(cx + REACH + 1, w)):
            v = grid[qy, qx]
            if v == UNKNOWN:
                v = halls[qy, qx]
            walls = walls or v == OCCUPIED
            if (v == FREE) == (inside == FREE):
                continue
            dd, dx, dy = _square_distance2(px, py, qx, qy)
            if dd < best:
                best = dd
                vx = dx
                vy = dy
    if inside == UNKNOWN or best >= far:
        return 0.0, 0.0, 0.0, False, walls
    d = math.sqrt(best)
    if d == 0.0:
        return 0.0, 0.0, 0.0, True, walls
    if inside == FREE:  # in front of the boundary: the gradient points away from it
        return d, vx / d, vy / d, True, walls
    return -d, -vx / d, -vy / d, True, walls


@njit(inline="always")
def _inverse3(a00, a01, a02, a11, a12, a22):
    """The inverse of a symmetric 3 x 3 matrix, by cofactors: its six entries, or ok=False where
    the matrix is not positive definite."""
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    det = a00 * c00 + a01 * c01 + a02 * c02
    if not det > 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    return c00 / det, c01 / det, c02 / det, c11 / det, c12 / det, c22 / det, True


@njit(inline="always")
def _store3(m, a00, a01, a02, a11, a12, a22):
    """Write a symmetric 3 x 3 matrix from its six entries."""
    m[0, 0] = a00
    m[0, 1] = m[1, 0] = a01
    m[0, 2] = m[2, 0] = a02
    m[1, 1] = a11
    m[1, 2] = m[2, 1] = a12
    m[2, 2] = a22


@njit
def scan_cost(grid, halls, x, y, theta, rel_angles, readings, inlier, weights, x0, y0, th0, prior, cap):
    """The fit's cost at (x, y, theta): the weighted squared residuals of the ``inlier`` returns,
    each capped at ``cap`` (px; a return with no boundary near counts as capped), plus the prior
    (information matrix ``prior`` around (x0, y0, th0))."""
    d0 = x - x0
    d1 = y - y0
    d2 = theta - th0
    total = (prior[0, 0] * d0 * d0 + prior[1, 1] * d1 * d1 + prior[2, 2] * d2 * d2
             + 2.0 * (prior[0, 1] * d0 * d1 + prior[0, 2] * d0 * d2 + prior[1, 2] * d1 * d2))
    for b in range(rel_angles.shape[0]):
        if not inlier[b]:
            continue
        a = theta + rel_angles[b]
        r = readings[b] + _BEYOND
        s, _, _, ok, _ = boundary_residual(grid, halls, x + r * math.cos(a), y + r * math.sin(a))
        if not ok or abs(s) > cap:
            s = cap
        total += weights[b] * s * s
    return total


@njit
def _gauss_newton(grid, halls, x, y, theta, rel_angles, readings, inlier, weights, x0, y0, th0, prior, cap, cov):
    """Gauss-Newton from (x, y, theta) on the residuals within ``cap`` and the prior; returns the
    pose and how many returns end within ``GOOD_FIT_PX`` of the boundary there, and writes the
    fit's covariance (the inverse of its Hessian) into ``cov``."""
    n = rel_angles.shape[0]
    good = 0
    for it in range(_ITERATIONS + 1):
        d0 = x - x0
        d1 = y - y0
        d2 = theta - th0
        h00 = prior[0, 0]
        h01 = prior[0, 1]
        h02 = prior[0, 2]
        h11 = prior[1, 1]
        h12 = prior[1, 2]
        h22 = prior[2, 2]
        g0 = prior[0, 0] * d0 + prior[0, 1] * d1 + prior[0, 2] * d2
        g1 = prior[0, 1] * d0 + prior[1, 1] * d1 + prior[1, 2] * d2
        g2 = prior[0, 2] * d0 + prior[1, 2] * d1 + prior[2, 2] * d2
        good = 0
        for b in range(n):
            if not inlier[b]:
                continue
            a = theta + rel_angles[b]
            r = readings[b] + _BEYOND
            ex = r * math.cos(a)
            ey = r * math.sin(a)
            s, gx, gy, ok, _ = boundary_residual(grid, halls, x + ex, y + ey)
            if not ok or abs(s) > cap:
                continue
            if abs(s) <= GOOD_FIT_PX:
                good += 1
            wb = weights[b] / (1.0 + weights[b] * s * s / _ROBUST)  # Cauchy: a return far off weighs less
            j2 = gy * ex - gx * ey  # d(end)/d(theta) = (-ey, ex)
            h00 += wb * gx * gx
            h01 += wb * gx * gy
            h02 += wb * gx * j2
            h11 += wb * gy * gy
            h12 += wb * gy * j2
            h22 += wb * j2 * j2
            g0 += wb * gx * s
            g1 += wb * gy * s
            g2 += wb * j2 * s
        i00, i01, i02, i11, i12, i22, ok = _inverse3(h00, h01, h02, h11, h12, h22)
        if not ok:
            break
        _store3(cov, i00, i01, i02, i11, i12, i22)
        if it == _ITERATIONS:
            break
        dx = -(i00 * g0 + i01 * g1 + i02 * g2)
        dy = -(i01 * g0 + i11 * g1 + i12 * g2)
        dth = -(i02 * g0 + i12 * g1 + i22 * g2)
        step = max(math.hypot(dx, dy) / _MAX_STEP_PX, abs(dth) / _MAX_STEP_RAD)
        if step > 1.0:  # a trust region: the residuals are linear only near the boundary
            dx /= step
            dy /= step
            dth /= step
        x += dx
        y += dy
        theta += dth
        if abs(dx) + abs(dy) + abs(dth) * 50.0 < _CONVERGED:
            break
    return x, y, theta, good


@njit
def match_scan(grid, halls, x, y, theta, rel_angles, readings, returned, weights, inlier, cov, window_px, window_rad,
               step_px, step_rad, min_returns, sigma_px, range_sd, range_share, floor_px, floor_rad):
    """The pose near the odometry's prediction (x, y, theta) at which the scan fits G best, and
    whether it was matched: (x, y, theta, matched); the prediction itself when fewer than
    ``min_returns`` returns end at a boundary G knows (nothing to match against yet).
    ``weights`` and ``inlier`` are scratch arrays of one per beam. Where G is unknown the
    boundary is read from ``halls`` (``boundary_residual``): pass G itself for none.

    The prior is the prediction's covariance ``cov`` (``odometry.propagate_covariance``) widened
    by ``floor_px`` and ``floor_rad`` (what the odometry model leaves out); the fit's covariance
    replaces it, as an EKF's update does. So the prior holds what the scan cannot tell (along a
    corridor only the odometry knows where the robot is), and lets go where the scan can."""
    n = rel_angles.shape[0]
    cap = float(REACH)
    used = 0
    for b in range(n):
        inlier[b] = False
        if not returned[b]:
            continue
        a = theta + rel_angles[b]
        r = readings[b] + _BEYOND
        s, _, _, ok, walls = boundary_residual(grid, halls, x + r * math.cos(a), y + r * math.sin(a))
        if not (ok and walls):
            continue  # no boundary, or none with an obstacle G has seen, near its end: new ground
        sd = range_sd + range_share * readings[b]
        weights[b] = 1.0 / (sigma_px * sigma_px + sd * sd)
        inlier[b] = True
        used += 1
    if used < min_returns:
        return x, y, theta, False
    i00, i01, i02, i11, i12, i22, ok = _inverse3(cov[0, 0] + floor_px * floor_px, cov[0, 1], cov[0, 2],
                                                 cov[1, 1] + floor_px * floor_px, cov[1, 2],
                                                 cov[2, 2] + floor_rad * floor_rad)
    prior = np.empty((3, 3))
    _store3(prior, i00, i01, i02, i11, i12, i22)
    mx, my, mth, good = _gauss_newton(grid, halls, x, y, theta, rel_angles, readings, inlier, weights, x, y, theta,
                                      prior, cap, cov)
    if 2 * good < used:  # a poor fit: search the window, then refine from its best pose
        best = math.inf
        bx = x
        by = y
        bth = theta
        nxy = int(math.floor(window_px / step_px + 1e-9))
        nth = int(math.floor(window_rad / step_rad + 1e-9))
        for it in range(-nth, nth + 1):
            for iy in range(-nxy, nxy + 1):
                for ix in range(-nxy, nxy + 1):
                    cxx = x + ix * step_px
                    cyy = y + iy * step_px
                    cth = theta + it * step_rad
                    cost = scan_cost(grid, halls, cxx, cyy, cth, rel_angles, readings, inlier, weights, x, y, theta,
                                     prior, cap)
                    # a tie (a scan that cannot tell the candidates apart) goes to the one nearest the prediction
                    cost += _TIE * (ix * ix + iy * iy + it * it)
                    if cost < best:
                        best = cost
                        bx = cxx
                        by = cyy
                        bth = cth
        mx, my, mth, good = _gauss_newton(grid, halls, bx, by, bth, rel_angles, readings, inlier, weights, x, y, theta,
                                          prior, cap, cov)
    return mx, my, math.atan2(math.sin(mth), math.cos(mth)), True
