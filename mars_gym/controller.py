"""Moving towards the target: Algorithm A1 with obstacle avoidance and target abandonment
(Sec. 4.4, 4.5; design §7).

Each pose the controller picks the wheel speeds (px per pose) in three steps, each a kernel of its
own that a test can call:
- ``evade``: an evasion in progress (Sec. 4.4) runs on. Obstacle avoidance (a reading <= mOd
  within +-25 deg on a collision course, or a next step that would touch a known obstacle of G) is
  a safety net: the evasion turns towards the freer side until the way ahead is clear, then drives
  on for mOd before it aims again, so that it cannot alternate "turn away" and "turn back" in place
  (design §7's deadlock);
- ``plan``: which point to drive to. With free access to the target, the target itself (any
  planned path is dropped); without, it plans once (A5, or A* where A5 finds nothing or after a
  stall), drives to the waypoints one by one, and when they are used up goes straight for the
  target. A goal that comes no closer for ``stall_limit`` poses makes the robot plan again, with
  A*; after ``max_plans`` such replans the target is abandoned (``track_progress``). Free access
  overrides that replan unless ``follow_replan`` is on: a target a little more than the reach
  radius away, beyond a wall, keeps free access, and the robot drives into the wall until the
  target is abandoned (design §7). With the
  pruning rule on (``prune_unreachable``, beyond the paper) a marker for which A* finds no path,
  and not even a search through unknown cells finds one (``planning.could_reach``), is dropped at
  once instead;
- ``steer``: turn in place while the heading error is large, else steer proportionally at up to
  vM; a way ahead that is blocked starts an evasion.

``choose_wheel_speeds`` runs them in that order. ``st`` and ``cfg`` are the loop's state and
settings records (``mars_gym.state``); a step that ends the target returns its ``END_*`` code.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from ._jit import njit
from .planning import astar, could_reach, pathfind_a5
from .robot import obstacle_within
from .selection import free_access
from .state import END_ABANDONED, END_NONE, END_PRUNED, END_REACHED

__all__ = ["Path", "no_path", "choose_wheel_speeds", "evade", "plan", "track_progress", "steer", "front_blocked",
           "evade_direction"]

SOFT_COST = 2.0  # A*: extra cost per step on cells closer than mOd to a known obstacle
# paths planned for one target, of any outcome, before it is abandoned: x max_plans. No target
# needed more than 3 in an MSP run on map2 or an A3 run on map1; a cycling one needs them without end
ROUTES_PER_PLAN = 3

#: the waypoints of the current plan (px); ``st.path_pos`` is the next one
Path = namedtuple("Path", "x y")


@njit
def no_path():
    return Path(np.empty(0, dtype=np.float64), np.empty(0, dtype=np.float64))


@njit
def front_blocked(readings, rel_angles, cone, obstacle_dist, radius):
    """Sec. 4.4: a reading <= mOd within +-cone that driving straight on would run into."""
    for b in range(rel_angles.shape[0]):
        a = rel_angles[b]
        if -cone <= a <= cone and readings[b] <= obstacle_dist:
            if readings[b] * abs(math.sin(a)) < radius + 1.0:
                return True
    return False


@njit
def _forward_blocked(grid, seen, cfg, x, y, theta, v_left, v_right, radius, readings, rel_angles):
    """Would the translation of these wheel speeds run into a known obstacle? Known: in the grid
    the robot plans on, and with ``cfg.forward_on_seen`` (a route planned on the truth among
    movers) in G, ``seen``, too: a person the LiDAR shows is no wall of the truth. Among movers
    (``cfg.forward_on_returns``) also where a return of the last scan would lie inside the
    robot's disc: a person's disc passes between cell centres, which the cell tests miss."""
    v = 0.5 * (v_left + v_right)
    nx = x + v * math.cos(theta)
    ny = y + v * math.sin(theta)
    # G marks obstacles 0 like the ground truth: the robot's own collision test, run on G
    if obstacle_within(grid, nx, ny, radius):
        return True
    if cfg.forward_on_returns != 0 and _return_within(readings, rel_angles, cfg.max_range, v, radius):
        return True
    return cfg.forward_on_seen != 0 and obstacle_within(seen, nx, ny, radius)


@njit
def _return_within(readings, rel_angles, max_range, v, radius):
    """Whether a return (a reading short of ``max_range``) would lie within ``radius`` of the
    robot after ``v`` px straight ahead (in the robot's frame: the scan was taken where it stands)."""
    r2 = radius * radius
    for b in range(rel_angles.shape[0]):
        r = readings[b]
        if r >= max_range:
            continue
        ex = r * math.cos(rel_angles[b]) - v
        ey = r * math.sin(rel_angles[b])
        if ex * ex + ey * ey < r2:
            return True
    return False


@njit
def evade_direction(readings, rel_angles, max_range):
    """+1 to turn towards positive angles (the freer side by summed ranges, each capped at the
    robot's range mS: a longer-reaching sensor steers as the paper's does), -1 otherwise."""
    left = 0.0
    right = 0.0
    for b in range(rel_angles.shape[0]):
        r = min(readings[b], max_range)
        if rel_angles[b] > 0:
            left += r
        elif rel_angles[b] < 0:
            right += r
    return 1 if left >= right else -1


@njit
def _turn(speed, direction):
    return -speed * direction, speed * direction


@njit
def _new_path(st, cfg, grid, d2, x, y, px, py):
    """A5 (with A* where it fails) or A*; returns (path, ok) and sets ``st.path_ends_at_target``."""
    r = cfg.radius
    # A5 needs a marker (a point goal has no pose that saw it)
    # (a view target of the completion check is no marker either: born where it was chosen, A5
    # would only lead back there)
    if cfg.planner == 0 and st.force_astar == 0 and st.target_id >= 0 and st.look == 0:
        wx, wy, ok = pathfind_a5(px, py, st.poses, st.target_born, cfg.search_step, grid, d2, r * r)
        if ok and wx.shape[0] > 0:  # an empty A5 path (target seen from here) gives way to A*
            st.a5_plans += 1
            st.path_ends_at_target = 0
            return Path(wx, wy), True
    st.astar_plans += 1
    mod = cfg.obstacle_dist
    wx, wy, ok = astar(grid, d2, x, y, st.tx, st.ty, st.target_reach, (r + 1.0) * (r + 1.0), r * r, mod * mod,
                       SOFT_COST)
    st.path_ends_at_target = 1
    return Path(wx, wy), ok


@njit
def _check_stall(st, cfg, path):
    """After ``stall_limit`` poses without progress, plan again with A* (the path is dropped);
    after ``max_plans`` such replans, abandon. Returns (path, abandon)."""
    if st.stall <= cfg.stall_limit:
        return path, False
    st.plans += 1
    if st.plans > cfg.max_plans:
        return path, True
    st.force_astar = 1
    st.direct = 0
    st.stall = 0
    st.evade_phase = 0
    st.path_pos = 0
    st.best_dist = np.inf
    return no_path(), False


@njit
def evade(st, cfg, grid, seen, x, y, theta, readings, rel_angles):
    """Sec. 4.4: run on an evasion in progress. Returns (evading, v_left, v_right); when not
    evading (none in progress, or it just ended) the wheel speeds are unset."""
    speed = cfg.speed
    radius = cfg.radius
    mod = cfg.obstacle_dist
    if st.evade_phase == 1:  # turning away until the way ahead is clear
        if front_blocked(readings, rel_angles, cfg.cone, mod, radius):
            vl, vr = _turn(speed, st.evade_dir)
            return True, vl, vr
        st.evade_phase = 2
        st.evade_timer = cfg.evade_poses
    if st.evade_phase == 2:  # driving along the free side for mOd
        if front_blocked(readings, rel_angles, cfg.cone, mod, radius) or _forward_blocked(
                grid, seen, cfg, x, y, theta, speed, speed, radius, readings, rel_angles):
            st.evade_phase = 1
            vl, vr = _turn(speed, st.evade_dir)
            return True, vl, vr
        if st.evade_timer > 0:
            st.evade_timer -= 1
            return True, speed, speed
        st.evade_phase = 0
    return False, 0.0, 0.0


@njit
def plan(st, cfg, grid, d2, x, y, px, py, path):
    """Which point to drive to now: the target where it has free access, else the next waypoint of
    a plan (made here when none is left). Returns (gx, gy, end, path); ``end`` is ``END_NONE``
    unless the target ends here (reached at a path's end, abandoned, or pruned)."""
    tx = st.tx
    ty = st.ty
    # free access looks only as far as the reach radius short of the target, so it can hold where
    # a wall stands between: with follow_replan, a stalled target follows its A* replan instead
    if (cfg.follow_replan == 0 or st.plans == 0) and free_access(grid, d2, x, y, tx, ty, st.target_reach,
                                                                  cfg.obstacle_dist, cfg.radius):
        if path.x.shape[0] > 0:
            path = no_path()
        st.path_pos = 0
        return tx, ty, END_NONE, path
    if st.path_pos >= path.x.shape[0] and st.direct == 0:
        # every plan counts here, successful or not: a path that is driven to its end, then
        # lost (free access comes and goes by a wall) and planned again resets the stall count
        # each time, and would cycle for ever (design §7: abandoned after a few plans)
        st.routes += 1
        if st.routes > ROUTES_PER_PLAN * cfg.max_plans:
            return tx, ty, END_ABANDONED, path
        path, ok = _new_path(st, cfg, grid, d2, x, y, px, py)
        st.path_pos = 0
        st.force_astar = 0
        st.best_dist = np.inf
        st.stall = 0
        if (not ok and cfg.prune_unreachable != 0 and st.target_id >= 0 and st.path_ends_at_target != 0
                and not could_reach(grid, d2, x, y, tx, ty, st.target_reach, cfg.radius)):
            # no path at all, not even through unknown cells with only the robot's radius
            # clear, leads within reach of the marker: G shows it can never be reached
            return tx, ty, END_PRUNED, path
        if not ok:
            st.plans += 1
            st.direct = 1
            if st.plans > cfg.max_plans:
                return tx, ty, END_ABANDONED, path
        elif path.x.shape[0] == 0:
            st.direct = 1
    # pop waypoints already reached
    while st.path_pos < path.x.shape[0]:
        wx = path.x[st.path_pos]
        wy = path.y[st.path_pos]
        if math.hypot(wx - x, wy - y) > cfg.waypoint_reach:
            break
        st.path_pos += 1
        st.best_dist = np.inf
        st.stall = 0
        if st.path_pos >= path.x.shape[0]:
            if st.path_ends_at_target != 0:
                return tx, ty, END_REACHED, path
            st.direct = 1
    if st.path_pos < path.x.shape[0]:
        return path.x[st.path_pos], path.y[st.path_pos], END_NONE, path
    return tx, ty, END_NONE, path


@njit
def track_progress(st, cfg, x, y, gx, gy, path):
    """Progress towards the goal (gx, gy); replan, then abandon, when there is none.
    Returns (path, abandon)."""
    dist = math.hypot(gx - x, gy - y)
    if dist < st.best_dist - 1.0:
        st.best_dist = dist
        st.stall = 0
    else:
        st.stall += 1
    return _check_stall(st, cfg, path)


@njit
def steer(st, cfg, grid, seen, x, y, theta, gx, gy, readings, rel_angles):
    """Wheel speeds towards (gx, gy): in place while the heading error exceeds the turn-in-place
    angle, else proportional at up to vM; a blocked way ahead starts an evasion instead."""
    speed = cfg.speed
    err = math.atan2(gy - y, gx - x) - theta
    err = math.atan2(math.sin(err), math.cos(err))
    if st.retracing != 0:
        return _retrace_step(cfg, grid, seen, x, y, theta, gx, gy, err, readings, rel_angles)
    if abs(err) > cfg.turn_in_place:
        return _turn(speed, 1 if err > 0 else -1)
    diff = 0.5 * err * cfg.wheel_base
    if diff > speed:
        diff = speed
    elif diff < -speed:
        diff = -speed
    base = speed - 0.5 * abs(diff)
    v_left = base - 0.5 * diff
    v_right = base + 0.5 * diff
    if front_blocked(readings, rel_angles, cfg.cone, cfg.obstacle_dist, cfg.radius) or _forward_blocked(
            grid, seen, cfg, x, y, theta, v_left, v_right, cfg.radius, readings, rel_angles):
        st.evade_phase = 1
        st.evade_dir = evade_direction(readings, rel_angles, cfg.max_range)
        st.evades += 1
        return _turn(speed, st.evade_dir)
    return v_left, v_right


#: heading error (rad) above which a retracing robot turns in place
RETRACE_TURN = 0.05


@njit
def _retrace_step(cfg, grid, seen, x, y, theta, gx, gy, err, readings, rel_angles):
    """A wedged robot's way back along its own poses: face the next one, then step straight at it,
    no farther than it lies. Every waypoint is a pose it stood on, so the cone evasion that
    spins a robot standing closer than mOd to walls never starts; a step onto a known obstacle
    turns it instead (and the stall count replans)."""
    speed = cfg.speed
    turn = _turn(speed, 1 if err > 0 else -1)
    if abs(err) > RETRACE_TURN:
        return turn
    v = min(speed, math.hypot(gx - x, gy - y))
    if _forward_blocked(grid, seen, cfg, x, y, theta, v, v, cfg.radius, readings, rel_angles):
        return turn
    return v, v


@njit
def choose_wheel_speeds(st, cfg, grid, d2, seen, x, y, theta, readings, rel_angles, px, py, path):
    """Wheel speeds for the next pose: returns (v_left, v_right, end, path); ``end`` is
    ``END_NONE`` while the target lives (then the robot drives), else how it ended. ``grid`` and
    ``d2`` are what it plans on (G, or the truth for routes), ``seen`` is G."""
    if st.rotating != 0:
        return -cfg.speed, cfg.speed, END_NONE, path
    if st.retracing != 0 and st.path_pos >= path.x.shape[0]:
        st.retracing = 0  # the way back was driven (or dropped): the target's own plan from here
    if st.evade_phase != 0:
        # an evasion makes no progress towards the goal, so its poses count as stalled
        st.stall += 1
        path, abandon = _check_stall(st, cfg, path)
        if abandon:
            return 0.0, 0.0, END_ABANDONED, path
    evading, v_left, v_right = evade(st, cfg, grid, seen, x, y, theta, readings, rel_angles)
    if evading:
        return v_left, v_right, END_NONE, path
    gx, gy, end, path = plan(st, cfg, grid, d2, x, y, px, py, path)
    if end != END_NONE:
        return 0.0, 0.0, end, path
    path, abandon = track_progress(st, cfg, x, y, gx, gy, path)
    if abandon:
        return 0.0, 0.0, END_ABANDONED, path
    v_left, v_right = steer(st, cfg, grid, seen, x, y, theta, gx, gy, readings, rel_angles)
    return v_left, v_right, END_NONE, path
