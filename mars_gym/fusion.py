"""The fused map: G as the thresholded view of a log-odds occupancy belief (docs/realism.md).

Every beam, walked from the *believed* pose at its nominal angle, lowers the log-odds of each cell
it passes (a miss) and raises that of the cell its return lies in (a hit), clamped, with OctoMap's
values (``AbstractOccupancyOcTree``: hit 0.7, miss 0.4, clamp 0.1192 and 0.971 in probability).
A cell of G turns occupied once its belief reaches one hit from unknown (P >= 0.7) and free once it
falls to one miss (P <= 0.4); in between it keeps what it was, so a wall hit ten times stays a wall
after one missed beam, and a cell is unknown until a beam has touched it. With the ideal sensor no
cell is ever both hit and missed, so G is the paper's G, cell for cell.

A beam that returned nothing is the trap of the issue: a dropout looks like an out-of-range beam,
and MARS places its markers at the end of those. With ``guard`` the mapper trusts a no-return beam
less than a return: it clears no cell that G already calls occupied (no real beam passes a wall),
and, where the sensor drops beams (``drops``), it clears no further than the shorter return of its
two neighbours; either way it then proposes no marker (A2). ROS's costmaps leave this to
``inf_is_valid`` (default: a no-return clears nothing).
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import njit
from .knowledge import D2_FAR, FREE, OCCUPIED, UNKNOWN, new_knowledge, unknown_block_counts
from .lidar import dda_start, dda_start_dir
from .movers import disc_range
from .raster import disk_offsets, paint_min

__all__ = ["LOG_ODDS_HIT", "LOG_ODDS_MISS", "LOG_ODDS_MIN", "LOG_ODDS_MAX", "LOG_ODDS_SCALE", "fuse", "fuse_exact_scan",
           "repair_clearance", "new_log_odds", "logit", "FusedMap", "HALL_BEAMS", "HALL_SMOOTH", "hall_reach",
           "hall_beams", "hall_scan"]


def logit(p: float) -> float:
    return math.log(p / (1.0 - p))


#: OctoMap's sensor model and clamping, in log-odds
LOG_ODDS_HIT = logit(0.7)  # +0.847
LOG_ODDS_MISS = logit(0.4)  # -0.405
LOG_ODDS_MIN = logit(0.1192)  # -2.0
LOG_ODDS_MAX = logit(0.971)  # +3.5
#: the belief is stored as int8 in 1/32ths of a log-odds unit (a quarter of the memory a float32
#: takes: the fusion's walk reads a cell per step, and on a large map that is its cost); OctoMap's
#: values round to hit 27, miss -13, clamp -64 .. 112 (0.844, -0.406, -2.0, 3.5)
LOG_ODDS_SCALE = 32
_HIT = round(LOG_ODDS_HIT * LOG_ODDS_SCALE)
_MISS = round(LOG_ODDS_MISS * LOG_ODDS_SCALE)
_MIN = round(LOG_ODDS_MIN * LOG_ODDS_SCALE)
_MAX = round(LOG_ODDS_MAX * LOG_ODDS_SCALE)
_OCCUPIED_AT = _HIT  # one hit from unknown
_FREE_AT = _MISS  # one miss from unknown
#: a return's hit is the cell its beam is in a little beyond the range: ``_ON_BOUNDARY`` with an
#: exact range at the exact pose (an exact range ends where the beam enters its obstacle cell),
#: and up to ``HIT_DEPTH`` px, two sds of the range and the believed pose together, where either
#: is uncertain: an exact range ends on its wall cell's face, so a reading short by any noise at
#: all (or a pose off by a thousandth of a pixel) would give the hit to the free cell before the
#: wall, walls would grow towards the robot and the scan matcher would follow them
HIT_DEPTH = 0.5
_ON_BOUNDARY = 1e-6


def new_log_odds(shape: tuple[int, int]) -> np.ndarray:
    """All cells at P = 0.5 (log-odds 0): nothing seen. In 1/``LOG_ODDS_SCALE`` units, int8."""
    return np.zeros(shape, dtype=np.int8)


@njit(inline="always")
def _belief(log_odds_flat, idx, delta):
    """The cell's log-odds (1/32 units) after one hit or miss, clamped."""
    value = int(log_odds_flat[idx]) + delta
    if value > _MAX:
        value = _MAX
    elif value < _MIN:
        value = _MIN
    log_odds_flat[idx] = value
    return value


@njit
def _turn(grid_flat, idx, new, w, d2, off_x, off_y, off_d2, tally_flat, counts, unknown_blocks, block_size,
          grid, n_cleared):
    """G's cell ``idx`` turns ``new``: keep the coverage counters, the unknown blocks and the
    clearance raster with it (``repair_clearance`` where an obstacle was cleared). Rare, so out
    of line. Returns the new count of cleared obstacle cells."""
    old = grid_flat[idx]
    cx = idx % w
    cy = idx // w
    bits = tally_flat[idx]
    if old == UNKNOWN:
        counts[0] += 1
        unknown_blocks[cy // block_size, cx // block_size] -= 1
    elif old == FREE:
        if bits & 1:
            counts[1] -= 1
        if bits & 2:
            counts[2] -= 1
    grid_flat[idx] = new
    if new == FREE:
        if bits & 1:
            counts[1] += 1
        if bits & 2:
            counts[2] += 1
        if old == OCCUPIED:
            repair_clearance(grid, d2, cx, cy, off_x, off_y, off_d2)
            n_cleared += 1
    else:
        paint_min(d2, cx, cy, off_x, off_y, off_d2)
    return n_cleared


@njit(inline="always")
def _step(cx, cy, idx, t_max_x, t_max_y, step_x, step_y, step_row, t_delta_x, t_delta_y):
    """One step of the walk on flat indices (``lidar.dda_next`` with the cell's index kept)."""
    if t_max_x < t_max_y:
        return cx + step_x, cy, idx + step_x, t_max_x + t_delta_x, t_max_y
    return cx, cy + step_y, idx + step_row, t_max_x, t_max_y + t_delta_y


#: the incidence's sine is read no lower than this (a band of at most 20 x the pose's sd) ...
_MIN_SIN_INCIDENCE = 0.05
#: ... and the band no longer than this (px): a dead-reckoned pose's sd grows without bound, and a
#: band as long would free no cell before any return
_MAX_POSE_BAND = 2.0


@njit(inline="always")
def _sin_incidence(readings, returned, cos_rel, sin_rel, b, n, wrap):
    """The sine of the angle at which beam ``b`` meets its wall, from the line through its
    neighbours' returns (1 where they are missing: no evidence of a graze). ``cos_rel`` and
    ``sin_rel`` are the beams' relative angles' cosines and sines."""
    i = b - 1
    j = b + 1
    if wrap:
        i %= n
        j %= n
    if not (0 <= i < n and 0 <= j < n and returned[i] and returned[j]):
        return 1.0
    ax = readings[i] * cos_rel[i]
    ay = readings[i] * sin_rel[i]
    bx = readings[j] * cos_rel[j]
    by = readings[j] * sin_rel[j]
    wx = bx - ax
    wy = by - ay
    length = math.hypot(wx, wy)
    if length == 0.0:
        return 1.0
    # |sin| of the angle between the wall (a -> b) and the beam's direction
    value = abs(wx * sin_rel[b] - wy * cos_rel[b]) / length
    # at most 1: rounding can put a head-on return's value a hair above it, and its cotangent,
    # sqrt(1 - sin^2) / sin, would be NaN
    return min(max(value, _MIN_SIN_INCIDENCE), 1.0)


@njit
def fuse(grid, log_odds, d2, x, y, theta, rel_angles, readings, returned, starts, max_range, guard, drops, wrap,
         range_sd, range_share, pose_sd, angle_sd, end_x, end_y, beam_free, off_x, off_y, off_d2, tally, counts,
         unknown_blocks, block_size):
    """Fuse one scan, taken at the believed pose (x, y, theta), into the belief and G. Beam ``b``
    is walked from ``starts[b]`` px along it (at most its range; the halls' map, whose near cells
    are G's: ``hall_beams``), every beam from the pose where ``starts`` is empty.

    Fills ``end_x`` / ``end_y`` / ``beam_free`` for A2 (``beam_free``: a no-return beam trusted
    as out of range, which may propose its end cell as a marker). Returns (obstacle cells new in
    G, obstacle cells of G cleared).

    Every cell a return's beam passes before its hit cell is missed, however noisy the range: with
    OctoMap's hit and miss (their ratio about 2) a wall cell stays occupied under a range sd of up to
    about 2 px, while a band of unmissed cells before the end (one range sd, as before) left the
    cell in front of the wall more often hit than missed, so that walls grew towards the robot and
    the matched pose slid with them (docs/realism.md). What is not missed is the stretch that an
    error *across* the beam moves onto a wall it grazes: ``across`` (the believed position's sd
    ``pose_sd`` and its heading's and the beam's jitter ``angle_sd`` (rad) at the range) is
    ``across * cot(incidence)`` along the beam (the incidence read from the neighbours' returns),
    up to ``_MAX_POSE_BAND``; without it a jittered beam along a wall carves the wall's cells."""
    h, w = grid.shape
    grid_flat = grid.ravel()
    lo_flat = log_odds.ravel()
    tally_flat = tally.ravel()
    n = rel_angles.shape[0]
    new_obstacles = 0
    n_cleared = 0
    # the incidence (``_sin_incidence``) is read only where an error across the beam is possible
    n_trig = n if pose_sd > 0.0 or angle_sd > 0.0 else 0
    cos_rel = np.empty(n_trig)
    sin_rel = np.empty(n_trig)
    for b in range(n_trig):
        cos_rel[b] = math.cos(rel_angles[b])
        sin_rel[b] = math.sin(rel_angles[b])
    for b in range(n):
        # a return beyond the robot's range (a sensor that reaches further: ``sensor.SensorConfig``)
        # is fused as the ideal sensor's out-of-range beam: free out to max_range, no hit, a marker
        came_back = returned[b]
        got = came_back and readings[b] < max_range
        r = readings[b] if got else max_range
        limit = r if not got else math.inf  # a return ends at its hit
        range_error = range_sd + range_share * r
        # across the beam: the believed position's sd, and its heading's and the beam's jitter at range r
        across = math.sqrt(pose_sd * pose_sd + (r * angle_sd) ** 2)
        hit_depth = min(HIT_DEPTH, _ON_BOUNDARY + 2.0 * math.sqrt(across * across + range_error * range_error))
        band = 0.0
        if got and across > 0.0:  # an error across the beam moves its end along it by cot(incidence)
            sin_i = _sin_incidence(readings, returned, cos_rel, sin_rel, b, n, wrap)
            band = min(across * math.sqrt(1.0 - sin_i * sin_i) / sin_i, _MAX_POSE_BAND)
        sure_until = r - band if got else math.inf
        trusted = not got
        if came_back and not got and readings[b] < max_range + 2.0 * range_error:
            # just past the range: perhaps a wall at it that the noise pushed beyond, so it proposes
            # no marker there
            trusted = False
        if not came_back and guard and drops:  # a dropout beside returns: clear no further than they reach
            for j in (b - 1, b + 1):
                if wrap:
                    j = j % n
                if 0 <= j < n and returned[j] and readings[j] < limit:
                    limit = readings[j]
                    trusted = False
        angle = theta + rel_angles[b]
        start = min(starts[b], r) if starts.shape[0] > 0 else 0.0
        # the walk's distances from where it starts
        sure_until -= start
        limit -= start
        if start > 0.0 and limit <= 0.0:  # it may end before it starts: nothing to fuse
            beam_free[b] = False
            end_x[b] = -1
            end_y[b] = -1
            continue
        dir_x = math.cos(angle)
        dir_y = math.sin(angle)
        bx = x + start * dir_x
        by = y + start * dir_y
        cx, cy, step_x, step_y, t_max_x, t_max_y, t_delta_x, t_delta_y = dda_start_dir(bx, by, dir_x, dir_y)
        # a beam whose whole walk lies inside the map skips the bounds test (as lidar.scan does)
        reach = min(limit, r - start + hit_depth) + 1.5
        inside = (0.0 <= bx + reach * dir_x < w - 1 and 0.0 <= by + reach * dir_y < h - 1
                  and 0 <= cx < w and 0 <= cy < h)
        idx = cy * w + cx
        step_row = step_y * w
        last = -1
        reached = False
        if got:  # a return: missed up to sure_until, neither after it, hit in the cell it ends in
            hit_at = r - start + hit_depth
            in_noise = False
            while inside or (0 <= cx < w and 0 <= cy < h):
                t_next = t_max_x if t_max_x < t_max_y else t_max_y
                if not t_next <= sure_until:  # (a NaN band misses no cell, as before: the walk still ends)
                    in_noise = True
                    break
                # a cell already as free as the clamp allows stays so without a write (most of a
                # long beam's walk)
                if lo_flat[idx] > _MIN and _belief(lo_flat, idx, _MISS) <= _FREE_AT and grid_flat[idx] != FREE:
                    n_cleared = _turn(grid_flat, idx, FREE, w, d2, off_x, off_y, off_d2, tally_flat, counts,
                                      unknown_blocks, block_size, grid, n_cleared)
                last = idx
                cx, cy, idx, t_max_x, t_max_y = _step(cx, cy, idx, t_max_x, t_max_y, step_x, step_y, step_row,
                                                      t_delta_x, t_delta_y)
            # within the return's noise (or its last half cell): neither free nor hit
            while in_noise and (inside or (0 <= cx < w and 0 <= cy < h)):
                t_next = t_max_x if t_max_x < t_max_y else t_max_y
                if t_next > hit_at:  # the return lies in this cell
                    if _belief(lo_flat, idx, _HIT) >= _OCCUPIED_AT and grid_flat[idx] != OCCUPIED:
                        n_cleared = _turn(grid_flat, idx, OCCUPIED, w, d2, off_x, off_y, off_d2, tally_flat,
                                          counts, unknown_blocks, block_size, grid, n_cleared)
                        new_obstacles += 1
                    break
                last = idx
                cx, cy, idx, t_max_x, t_max_y = _step(cx, cy, idx, t_max_x, t_max_y, step_x, step_y, step_row,
                                                      t_delta_x, t_delta_y)
        else:  # nothing came back within range: missed out to ``limit``
            guarded = guard and not came_back
            while inside or (0 <= cx < w and 0 <= cy < h):
                if guarded and grid_flat[idx] == OCCUPIED:  # no real beam passes a wall
                    trusted = False
                    break
                if lo_flat[idx] > _MIN and _belief(lo_flat, idx, _MISS) <= _FREE_AT and grid_flat[idx] != FREE:
                    n_cleared = _turn(grid_flat, idx, FREE, w, d2, off_x, off_y, off_d2, tally_flat, counts,
                                      unknown_blocks, block_size, grid, n_cleared)
                last = idx
                if (t_max_x if t_max_x < t_max_y else t_max_y) > limit:
                    reached = True
                    break
                cx, cy, idx, t_max_x, t_max_y = _step(cx, cy, idx, t_max_x, t_max_y, step_x, step_y, step_row,
                                                      t_delta_x, t_delta_y)
        beam_free[b] = trusted and reached
        end_x[b] = last % w if last >= 0 else -1
        end_y[b] = last // w if last >= 0 else -1
    return new_obstacles, n_cleared


@njit
def repair_clearance(grid, d2, cx, cy, off_x, off_y, off_d2):
    """The obstacle cell (cx, cy) of G was cleared: every cell whose clearance it set is given
    its nearest remaining obstacle again, searched over ``off_x`` / ``off_y`` in order of
    ``off_d2`` (the explorer sorts its disk so, nearest first), or none. Exact, as if the raster
    were painted from scratch: a cell whose squared distance to (cx, cy) is above its value had
    a nearer obstacle, which is still there."""
    h, w = grid.shape
    for i in range(off_x.shape[0]):
        qx = cx + off_x[i]
        qy = cy + off_y[i]
        if not (0 <= qx < w and 0 <= qy < h) or d2[qy, qx] != off_d2[i]:
            continue
        value = D2_FAR
        for j in range(off_x.shape[0]):
            ox = qx + off_x[j]
            oy = qy + off_y[j]
            if 0 <= ox < w and 0 <= oy < h and grid[oy, ox] == OCCUPIED:
                value = off_d2[j]
                break
        d2[qy, qx] = value


@njit
def fuse_exact_scan(truth, grid, log_odds, d2, x, y, theta, rel_angles, max_range, crowd_x, crowd_y, crowd_radius,
                    readings, returned, end_x, end_y, beam_free, off_x, off_y, off_d2, tally, counts, unknown_blocks,
                    block_size):
    """The ideal sensor at the exact pose in a world with movers, in one pass: the paper's walk
    over the truth (``lidar.scan``), stopped by a mover's disc too (``movers.disc_range``), fused
    into the belief as ``fuse`` fuses an exact return (a miss for each cell before the hit, a hit
    for the cell it ends in, the same log-odds and clamps), so that a cell where a mover was seen
    turns free again once later beams pass it. Fills the scan's buffers as ``lidar.scan`` does;
    returns (obstacle cells new in G, obstacle cells of G cleared). One walk instead of
    ``sensor.sense``'s and ``fuse``'s two (measured: 1.6x)."""
    h, w = truth.shape
    truth_flat = truth.ravel()
    grid_flat = grid.ravel()
    lo_flat = log_odds.ravel()
    tally_flat = tally.ravel()
    new_obstacles = 0
    n_cleared = 0
    for b in range(rel_angles.shape[0]):
        angle = theta + rel_angles[b]
        disc = disc_range(crowd_x, crowd_y, crowd_radius, x, y, angle, max_range + 1.0)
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
                hit = True  # the map's edge is a wall
                break
            t_next = t_max_x if t_max_x < t_max_y else t_max_y
            on_disc = disc <= max_range and t_next > disc + _ON_BOUNDARY
            if truth_flat[idx] == 0 or on_disc:
                hit = True
                if on_disc and truth_flat[idx] != 0:
                    t = disc
                if _belief(lo_flat, idx, _HIT) >= _OCCUPIED_AT and grid_flat[idx] != OCCUPIED:
                    n_cleared = _turn(grid_flat, idx, OCCUPIED, w, d2, off_x, off_y, off_d2, tally_flat, counts,
                                      unknown_blocks, block_size, grid, n_cleared)
                    new_obstacles += 1
                break
            if lo_flat[idx] > _MIN and _belief(lo_flat, idx, _MISS) <= _FREE_AT and grid_flat[idx] != FREE:
                n_cleared = _turn(grid_flat, idx, FREE, w, d2, off_x, off_y, off_d2, tally_flat, counts,
                                  unknown_blocks, block_size, grid, n_cleared)
            last = idx
            t = t_next
            if t_max_x < t_max_y:
                t_max_x += t_delta_x
                idx += step_x
                cx += step_x
            else:
                t_max_y += t_delta_y
                idx += step_row
                cy += step_y
            if t > max_range:
                break
        returned[b] = hit
        beam_free[b] = not hit
        if hit:
            readings[b] = t
            end_x[b] = cx
            end_y[b] = cy
        else:
            readings[b] = max_range
            end_x[b] = last % w
            end_y[b] = last // w
    return new_obstacles, n_cleared


#: a hall's far wall is drawn between neighbouring returns with this many beams per gap (the
#: returns of 1-degree beams lie 7 px apart at 20 m; dotted walls pull the matched pose along them)
HALL_BEAMS = 4
#: ... where the two returns differ by less than this share of the nearer one (one wall)
HALL_SMOOTH = 0.1


@njit
def hall_reach(readings, returned, map_px, max_px, share_beams):
    """How far (px) a scan is fused: ``map_px``, or, where fewer than ``share_beams`` of its returns
    lie within it (a hall wider than the map's range), just past its ``share_beams``-th shortest
    return, at most ``max_px``. A SLAM front end needs walls to match the next scans to: in a hall
    a map fused to the robot's range has none (docs/replay.md, "Halls")."""
    if share_beams <= 0:
        return map_px
    n = readings.shape[0]
    got = 0
    near = 0
    for b in range(n):
        if returned[b]:
            got += 1
            if readings[b] < map_px:
                near += 1
    if got < share_beams or near >= share_beams:
        return map_px
    values = np.empty(got)
    i = 0
    for b in range(n):
        if returned[b]:
            values[i] = readings[b]
            i += 1
    kth = np.partition(values, share_beams - 1)[share_beams - 1]
    return min(max_px, kth + 1.0)


@njit(inline="always")
def _one_wall(r0, r1):
    """Whether two neighbouring returns lie on one wall (``hall_beams``)."""
    return abs(r0 - r1) < HALL_SMOOTH * min(r0, r1)


@njit(inline="always")
def _isolated(readings, returned, b, max_px):
    """Whether neither neighbour of return ``b`` returned from its wall (``hall_beams``)."""
    for j in (b - 1, b + 1):
        if 0 <= j < readings.shape[0] and returned[j] and readings[j] < max_px and _one_wall(readings[b], readings[j]):
            return False
    return True


@njit
def hall_beams(rel_angles, readings, returned, max_px, from_px, tail_px, speckle, out_angles, out_readings,
               out_returned, out_starts):
    """A hall's scan as fused: each beam, and after it, where it and the next beam return from one
    wall (ranges within ``HALL_SMOOTH`` of each other, both short of ``max_px``), ``HALL_BEAMS - 1``
    beams that end on the segment joining their ends. Written into the ``out_`` arrays (at least
    ``HALL_BEAMS`` x the beams long); returns how many beams they hold. Each is walked (``fuse``'s
    ``starts``) over its last ``tail_px``, and not before ``from_px``: the matcher reads a boundary
    within ``scan_matching.REACH`` of a wall, so the cells nearer the robot need no second walk
    (a no-return beam, its range ``max_px``, none at all).

    With ``speckle``, a return that neither neighbour's return lies within ``HALL_SMOOTH`` of (a
    speck, as ROS's ``LaserScanSpeckleFilter`` calls it: a spurious return, or a grazed edge) is
    left out: walked over its tail only, its hit would stay where no wall is, since no later beam
    walks the cells before a tail (docs/realism.md, seventh pass)."""
    n = rel_angles.shape[0]
    m = 0
    for b in range(n):
        if not (speckle and returned[b] and readings[b] < max_px and _isolated(readings, returned, b, max_px)):
            out_angles[m] = rel_angles[b]
            out_readings[m] = readings[b]
            out_returned[m] = returned[b]
            out_starts[m] = max(from_px, readings[b] - tail_px)
            m += 1
        if b + 1 >= n:
            break
        r0 = readings[b]
        r1 = readings[b + 1]
        if not (returned[b] and returned[b + 1] and r0 < max_px and r1 < max_px and _one_wall(r0, r1)):
            continue
        a0 = rel_angles[b]
        a1 = rel_angles[b + 1]
        x0 = r0 * math.cos(a0)
        y0 = r0 * math.sin(a0)
        dx = r1 * math.cos(a1) - x0
        dy = r1 * math.sin(a1) - y0
        for j in range(1, HALL_BEAMS):
            a = a0 + (j / HALL_BEAMS) * (a1 - a0)
            # where the beam at angle a meets the segment from (x0, y0) along (dx, dy)
            r = (x0 * dy - y0 * dx) / (math.cos(a) * dy - math.sin(a) * dx)
            out_angles[m] = a
            out_readings[m] = r
            out_returned[m] = True
            out_starts[m] = max(from_px, r - tail_px)
            m += 1
    return m


def hall_scan(rel_angles: np.ndarray, readings: np.ndarray, returned: np.ndarray, max_px: float):
    """``hall_beams`` into new arrays, every beam walked from the pose: (angles, readings, returned)."""
    n = rel_angles.shape[0] * HALL_BEAMS
    angles, ranges, got, starts = np.zeros(n), np.zeros(n), np.zeros(n, dtype=np.bool_), np.zeros(n)
    m = hall_beams(rel_angles, readings, returned, max_px, 0.0, math.inf, False, angles, ranges, got, starts)
    return angles[:m], ranges[:m], got[:m]


#: ``fuse``'s ``starts`` for a scan whose every beam is walked from the pose
_FROM_THE_POSE = np.zeros(0)


class FusedMap:
    """A map fused scan by scan outside the simulator (a replay, a submap of the pose graph): G, its
    belief and the state ``fuse`` keeps beside them, with the sensor's settings."""

    BLOCK = 64

    def __init__(self, shape: tuple[int, int], beams: int, wrap: bool, max_range: float, guard: bool, drops: bool,
                 range_sd: float, range_share: float):
        self.grid, self.d2 = new_knowledge(shape)
        self.log_odds = new_log_odds(shape)
        ox, oy, od2 = disk_offsets(3.0)
        order = np.argsort(od2, kind="stable")
        self.offsets = (ox[order], oy[order], od2[order])
        self.tally = np.zeros(shape, dtype=np.uint8)
        self.counts = np.zeros(3, dtype=np.int64)
        self.blocks = unknown_block_counts(shape, self.BLOCK)
        self.end_x, self.end_y = np.zeros(beams, np.int64), np.zeros(beams, np.int64)
        self.beam_free = np.zeros(beams, dtype=np.bool_)
        self.settings = (max_range, guard, drops, wrap, range_sd, range_share)

    def fuse(self, x: float, y: float, theta: float, rel_angles: np.ndarray, readings: np.ndarray,
             returned: np.ndarray, pose_sd: float, angle_sd: float, max_range: float | None = None) -> None:
        """Fuse one scan taken at (x, y, theta) (cells of this map), ``pose_sd`` and ``angle_sd``
        the believed pose's sds (px, rad; ``fuse``), its returns out to ``max_range`` (px; None: the
        map's own)."""
        if rel_angles.shape[0] > self.end_x.shape[0]:
            raise ValueError(f"a scan of {rel_angles.shape[0]} beams into a FusedMap made for {self.end_x.shape[0]}")
        own, guard, drops, wrap, range_sd, range_share = self.settings
        max_range = own if max_range is None else max_range
        fuse(self.grid, self.log_odds, self.d2, x, y, theta, rel_angles, readings, returned, _FROM_THE_POSE, max_range,
             guard, drops, wrap, range_sd, range_share, pose_sd, angle_sd, self.end_x, self.end_y, self.beam_free,
             *self.offsets, self.tally, self.counts, self.blocks, self.BLOCK)
