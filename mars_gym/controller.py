"""Moving towards the target: Algorithm A1 with obstacle avoidance and target abandonment
(Sec. 4.4, 4.5; design §7).

Each pose the controller picks the wheel speeds (px per pose):
- during the initial 360 deg rotation, vR = -vL = vM;
- with free access to the target, it aims straight at it and drops any planned path;
- without, it plans once (A5, or A* where A5 finds nothing or after a stall), drives to the
  waypoints one by one, and when they are used up goes straight for the target;
- it turns in place while the heading error is large, else steers proportionally at up to vM.

Obstacle avoidance (a reading <= mOd within +-25 deg on a collision course, or a next step that
would touch a known obstacle of G) is a safety net: the
evasion turns towards the freer side until the way ahead is clear, then drives on for mOd before it
aims again, so that it cannot alternate "turn away" and "turn back" in place (design §7's deadlock).
A goal that comes no closer for ``stall_limit`` poses makes the robot plan again, with A*; after
``max_plans`` such replans the target is abandoned. With the pruning rule on (``prune_unreachable``,
beyond the paper) a marker for which A* finds no path, and not even a search through unknown
cells finds one (``planning.could_reach``), is dropped at once instead.
"""

from __future__ import annotations

import math

import numpy as np

from . import state
from ._jit import njit
from .planning import astar, could_reach, pathfind_a5
from .robot import obstacle_within
from .selection import free_access

__all__ = ["choose_wheel_speeds", "front_blocked", "ACT_MOVE", "ACT_ABANDON", "ACT_REACHED", "ACT_UNREACHABLE"]

ACT_MOVE = 0
ACT_ABANDON = 1
ACT_REACHED = 2
ACT_UNREACHABLE = 3  # the pruning rule: no way at all leads within reach of the target (could_reach)
SOFT_COST = 2.0  # A*: extra cost per step on cells closer than mOd to a known obstacle
# paths planned for one target, of any outcome, before it is abandoned: x max_plans. No target
# needed more than 3 in an MSP run on map2 or an A3 run on map1; a cycling one needs them without end
ROUTES_PER_PLAN = 3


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
def _forward_blocked(grid, x, y, theta, v_left, v_right, radius):
    """Would the translation of these wheel speeds run into a known obstacle?"""
    v = 0.5 * (v_left + v_right)
    # G marks obstacles 0 like the ground truth: the robot's own collision test, run on G
    return obstacle_within(grid, x + v * math.cos(theta), y + v * math.sin(theta), radius)


@njit
def evade_direction(readings, rel_angles):
    """+1 to turn towards positive angles (the freer side by summed ranges), -1 otherwise."""
    left = 0.0
    right = 0.0
    for b in range(rel_angles.shape[0]):
        if rel_angles[b] > 0:
            left += readings[b]
        elif rel_angles[b] < 0:
            right += readings[b]
    return 1 if left >= right else -1


@njit
def _plan(ints, floats, params, grid, d2, x, y, px, py):
    """A5 (with A* where it fails) or A*; returns (wx, wy, ok) and sets PATH_ENDS_AT_TARGET."""
    r = params[state.P_RADIUS]
    # A5 needs a marker (a point goal has no pose that saw it)
    if params[state.P_PLANNER] == 0 and ints[state.FORCE_ASTAR] == 0 and ints[state.TARGET_ID] >= 0:
        wx, wy, ok = pathfind_a5(px, py, ints[state.K], ints[state.TARGET_BORN], int(params[state.P_SEARCH_STEP]),
                                 grid, d2, r * r)
        if ok and wx.shape[0] > 0:  # an empty A5 path (target seen from here) gives way to A*
            ints[state.A5_PLANS] += 1
            ints[state.PATH_ENDS_AT_TARGET] = 0
            return wx, wy, True
    ints[state.ASTAR_PLANS] += 1
    mod = params[state.P_OBSTACLE]
    wx, wy, ok = astar(grid, d2, x, y, floats[state.TX], floats[state.TY], params[state.P_REACH], (r + 1.0) * (r + 1.0),
                       r * r, mod * mod, SOFT_COST)
    ints[state.PATH_ENDS_AT_TARGET] = 1
    return wx, wy, ok


@njit
def _check_stall(ints, floats, params, path_x, path_y):
    """After ``stall_limit`` poses without progress, plan again with A* (the path is dropped);
    after ``max_plans`` such replans, abandon. Returns (path_x, path_y, abandon)."""
    if ints[state.STALL] <= params[state.P_STALL]:
        return path_x, path_y, False
    ints[state.PLANS] += 1
    if ints[state.PLANS] > params[state.P_MAX_PLANS]:
        return path_x, path_y, True
    ints[state.FORCE_ASTAR] = 1
    ints[state.DIRECT] = 0
    ints[state.STALL] = 0
    ints[state.EVADE_PHASE] = 0
    ints[state.PATH_POS] = 0
    floats[state.BEST_DIST] = np.inf
    return np.empty(0, dtype=np.float64), np.empty(0, dtype=np.float64), False


@njit
def _turn(speed, direction):
    return -speed * direction, speed * direction


@njit
def choose_wheel_speeds(ints, floats, params, grid, d2, x, y, theta, readings, rel_angles, px, py,
                        path_x, path_y):
    """Wheel speeds for the next pose; returns (vL, vR, action, path_x, path_y)."""
    speed = params[state.P_SPEED]
    if ints[state.ROTATING] != 0:
        return -speed, speed, ACT_MOVE, path_x, path_y
    radius = params[state.P_RADIUS]
    mod = params[state.P_OBSTACLE]
    cone = params[state.P_CONE]
    # --- evasion in progress; it makes no progress towards the goal, so its poses count as stalled
    if ints[state.EVADE_PHASE] != 0:
        ints[state.STALL] += 1
        path_x, path_y, abandon = _check_stall(ints, floats, params, path_x, path_y)
        if abandon:
            return 0.0, 0.0, ACT_ABANDON, path_x, path_y
    if ints[state.EVADE_PHASE] == 1:
        if front_blocked(readings, rel_angles, cone, mod, radius):
            vl, vr = _turn(speed, ints[state.EVADE_DIR])
            return vl, vr, ACT_MOVE, path_x, path_y
        ints[state.EVADE_PHASE] = 2
        ints[state.EVADE_TIMER] = int(params[state.P_EVADE_POSES])
    if ints[state.EVADE_PHASE] == 2:
        if (front_blocked(readings, rel_angles, cone, mod, radius)
                or _forward_blocked(grid, x, y, theta, speed, speed, radius)):
            ints[state.EVADE_PHASE] = 1
            vl, vr = _turn(speed, ints[state.EVADE_DIR])
            return vl, vr, ACT_MOVE, path_x, path_y
        if ints[state.EVADE_TIMER] > 0:
            ints[state.EVADE_TIMER] -= 1
            return speed, speed, ACT_MOVE, path_x, path_y
        ints[state.EVADE_PHASE] = 0
    # --- which goal: the target, or the next waypoint of a planned path
    tx = floats[state.TX]
    ty = floats[state.TY]
    if free_access(grid, d2, x, y, tx, ty, params[state.P_REACH], mod, radius):
        if path_x.shape[0] > 0:
            path_x = np.empty(0, dtype=np.float64)
            path_y = np.empty(0, dtype=np.float64)
        ints[state.PATH_POS] = 0
        gx = tx
        gy = ty
    else:
        if ints[state.PATH_POS] >= path_x.shape[0] and ints[state.DIRECT] == 0:
            # every plan counts here, successful or not: a path that is driven to its end, then
            # lost (free access comes and goes by a wall) and planned again resets the stall count
            # each time, and would cycle for ever (design §7: abandoned after a few plans)
            ints[state.ROUTES] += 1
            if ints[state.ROUTES] > ROUTES_PER_PLAN * params[state.P_MAX_PLANS]:
                return 0.0, 0.0, ACT_ABANDON, path_x, path_y
            path_x, path_y, ok = _plan(ints, floats, params, grid, d2, x, y, px, py)
            ints[state.PATH_POS] = 0
            ints[state.FORCE_ASTAR] = 0
            floats[state.BEST_DIST] = np.inf
            ints[state.STALL] = 0
            if (not ok and params[state.P_PRUNE] != 0 and ints[state.TARGET_ID] >= 0
                    and ints[state.PATH_ENDS_AT_TARGET] != 0
                    and not could_reach(grid, d2, x, y, floats[state.TX], floats[state.TY], params[state.P_REACH],
                                        radius)):
                # no path at all, not even through unknown cells with only the robot's radius
                # clear, leads within reach of the marker: G shows it can never be reached
                return 0.0, 0.0, ACT_UNREACHABLE, path_x, path_y
            if not ok:
                ints[state.PLANS] += 1
                ints[state.DIRECT] = 1
                if ints[state.PLANS] > params[state.P_MAX_PLANS]:
                    return 0.0, 0.0, ACT_ABANDON, path_x, path_y
            elif path_x.shape[0] == 0:
                ints[state.DIRECT] = 1
        # pop waypoints already reached
        while ints[state.PATH_POS] < path_x.shape[0]:
            wx = path_x[ints[state.PATH_POS]]
            wy = path_y[ints[state.PATH_POS]]
            if math.hypot(wx - x, wy - y) > params[state.P_WAYPOINT_REACH]:
                break
            ints[state.PATH_POS] += 1
            floats[state.BEST_DIST] = np.inf
            ints[state.STALL] = 0
            if ints[state.PATH_POS] >= path_x.shape[0]:
                if ints[state.PATH_ENDS_AT_TARGET] != 0:
                    return 0.0, 0.0, ACT_REACHED, path_x, path_y
                ints[state.DIRECT] = 1
        if ints[state.PATH_POS] < path_x.shape[0]:
            gx = path_x[ints[state.PATH_POS]]
            gy = path_y[ints[state.PATH_POS]]
        else:
            gx = tx
            gy = ty
    # --- progress towards the goal; replan, then abandon, when there is none
    dist = math.hypot(gx - x, gy - y)
    if dist < floats[state.BEST_DIST] - 1.0:
        floats[state.BEST_DIST] = dist
        ints[state.STALL] = 0
    else:
        ints[state.STALL] += 1
    path_x, path_y, abandon = _check_stall(ints, floats, params, path_x, path_y)
    if abandon:
        return 0.0, 0.0, ACT_ABANDON, path_x, path_y
    # --- steering
    err = math.atan2(gy - y, gx - x) - theta
    err = math.atan2(math.sin(err), math.cos(err))
    if abs(err) > params[state.P_TURN_IN_PLACE]:
        vl, vr = _turn(speed, 1 if err > 0 else -1)
        return vl, vr, ACT_MOVE, path_x, path_y
    wheel_base = params[state.P_WHEEL_BASE]
    diff = 0.5 * err * wheel_base
    if diff > speed:
        diff = speed
    elif diff < -speed:
        diff = -speed
    base = speed - 0.5 * abs(diff)
    v_left = base - 0.5 * diff
    v_right = base + 0.5 * diff
    if (front_blocked(readings, rel_angles, cone, mod, radius)
            or _forward_blocked(grid, x, y, theta, v_left, v_right, radius)):
        ints[state.EVADE_PHASE] = 1
        ints[state.EVADE_DIR] = evade_direction(readings, rel_angles)
        ints[state.EVADES] += 1
        vl, vr = _turn(speed, ints[state.EVADE_DIR])
        return vl, vr, ACT_MOVE, path_x, path_y
    return v_left, v_right, ACT_MOVE, path_x, path_y
