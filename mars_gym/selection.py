"""Free access and the marker selection rules of Algorithm A3 (design §6).

Free access to marker m: the straight segment from the robot towards m runs only through
known-free cells of G and keeps ``mOd`` clear of known obstacles, so that the obstacle avoidance
of Sec. 4.4 does not fire on the way. Two parts are excepted: near the robot (within mOd of it)
only its own radius is checked, since it may stand closer than mOd to a wall; and the last reach
radius before m is not checked at all, since m borders unknown space and the target counts as
reached from there (design §7).

The rules pick among the free-access markers Mf; with Mf empty every rule falls back to A3's lines
3-7, a tournament of rho markers from all of M, where the closest wins.

``ttr`` (time to reach) is ours, beyond the paper: the free-access marker with the fewest poses to
get there, ``distance / speed + turn_weight * |bearing| / turn_rate``, driving poses plus turning
poses. MSP ignores the turn, and turning in place costs poses (design §14: MSP turns about five
times as much as frontier exploration over the same path).
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import njit
from .knowledge import FREE
from .lidar import dda_next, dda_start

__all__ = ["segment_clear", "free_access", "free_access_all", "RULES", "TURN_WEIGHT", "select", "select_index",
           "ttr_among", "soonest_first"]


@njit
def segment_clear(grid, d2, x0, y0, x1, y1, need_free, near_len, near_r2, far_r2):
    """Walk the cells of segment (x0, y0)-(x1, y1) by exact traversal.

    Each cell must be known free (when ``need_free``) and have squared clearance ``d2`` above
    ``near_r2`` while within ``near_len`` of the start, above ``far_r2`` beyond.
    """
    h, w = grid.shape
    length = math.hypot(x1 - x0, y1 - y0)
    angle = math.atan2(y1 - y0, x1 - x0)
    cx, cy, step_x, step_y, t_max_x, t_max_y, t_delta_x, t_delta_y = dda_start(x0, y0, angle)
    t = 0.0
    while True:
        if cx < 0 or cy < 0 or cx >= w or cy >= h:
            return False
        if need_free and grid[cy, cx] != FREE:
            return False
        limit = near_r2 if t < near_len else far_r2
        if d2[cy, cx] <= limit:
            return False
        cx, cy, t_max_x, t_max_y, t = dda_next(cx, cy, step_x, step_y, t_max_x, t_max_y, t_delta_x, t_delta_y)
        if t > length:
            return True


@njit
def free_access(grid, d2, x, y, tx, ty, reach, obstacle_dist, radius):
    """design §6 free access from (x, y) to a target at (tx, ty)."""
    dist = math.hypot(tx - x, ty - y)
    if dist <= reach:
        return True
    s = (dist - reach) / dist
    ex = x + (tx - x) * s
    ey = y + (ty - y) * s
    return segment_clear(grid, d2, x, y, ex, ey, True, obstacle_dist, radius * radius,
                         obstacle_dist * obstacle_dist)


@njit
def free_access_all(grid, d2, x, y, mx, my, n, reach, obstacle_dist, radius):
    """Free access to each of the first n markers (their cell centres)."""
    out = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        out[i] = free_access(grid, d2, x, y, mx[i] + 0.5, my[i] + 0.5, reach, obstacle_dist, radius)
    return out


def _closest(candidates: np.ndarray, dist: np.ndarray) -> int:
    """Index (into the marker list) of the closest candidate; ties go to the lower index (older id)."""
    return int(candidates[np.argmin(dist[candidates])])


def _tournament(candidates: np.ndarray, dist: np.ndarray, rng: np.random.Generator, rho: int) -> int:
    size = min(int(rho), candidates.shape[0])
    drawn = rng.choice(candidates, size=size, replace=False)
    return _closest(np.sort(drawn), dist)


RULES = ("age", "proximity", "tournament", "balanced", "random", "ttr")
TURN_WEIGHT = 3.0  # ttr's default weight of turning poses against driving poses


def select_index(rule: str, born: np.ndarray, ids: np.ndarray, dist: np.ndarray, free: np.ndarray,
                 rng: np.random.Generator, rho: int = 3, mu: float = 2.0,
                 time_to_reach: np.ndarray | None = None) -> int:
    """Index into the marker list chosen by ``rule`` (design §6); the list must not be empty.

    ``born``, ``ids``, ``dist`` (robot to marker) and ``free`` (free access) are per marker;
    ``time_to_reach`` (poses, ``MarkerView.time_to_reach``) is what ``ttr`` minimises.
    ``random`` draws uniformly from Mf: the floor every rule must beat.
    """
    n = ids.shape[0]
    if n == 0:
        raise ValueError("select_index: the marker list is empty")
    if rule not in RULES:
        raise ValueError(f"unknown selection rule {rule!r}; known: {list(RULES)}")
    mf = np.flatnonzero(free)
    if mf.size == 0:  # A3 lines 3-7
        return _tournament(np.arange(n), dist, rng, rho)
    if rule == "proximity":
        return _closest(mf, dist)
    if rule == "tournament":
        return _tournament(mf, dist, rng, rho)
    if rule == "random":
        return int(mf[rng.integers(mf.size)])
    if rule == "ttr":
        if time_to_reach is None:
            raise ValueError("select_index: rule 'ttr' needs time_to_reach")
        return int(mf[np.lexsort((mf, time_to_reach[mf]))[0]])  # ties: the lower index
    order = np.lexsort((ids[mf], born[mf]))  # oldest: smallest born index, then smallest id
    oldest = int(mf[order[0]])
    if rule == "age":
        return oldest
    closest = _closest(mf, dist)  # balanced, A3 lines 9-20
    return closest if dist[oldest] > mu * dist[closest] else oldest


def _first_free(view, order: np.ndarray, chunk: int = 8) -> int:
    """The first marker in ``order`` with free access, or -1; computes free access lazily."""
    for start in range(0, order.shape[0], chunk):
        part = order[start : start + chunk]
        fa = view.free_access_of(part)
        if fa.any():
            return int(part[np.argmax(fa)])
    return -1


def select(rule: str, view, rng: np.random.Generator, rho: int = 3, mu: float = 2.0,
           turn_weight: float = TURN_WEIGHT) -> int:
    """The id of the marker ``rule`` picks from an explorer's ``MarkerView``.

    Same choice as ``select_index`` on the full free-access array (the tests check it), but
    proximity, age, balanced and ttr stop at the first free marker in their order instead of
    testing free access for every marker.
    """
    if rule not in RULES:
        raise ValueError(f"unknown selection rule {rule!r}; known: {list(RULES)}")
    n = len(view)
    if n == 0:
        raise ValueError("select: the marker list is empty")
    time_to_reach = view.time_to_reach(turn_weight) if rule == "ttr" else None
    if rule in ("proximity", "ttr", "age", "balanced"):
        cost = view.distance if time_to_reach is None else time_to_reach  # what "closest" means
        closest = _first_free(view, np.lexsort((np.arange(n), cost))) if rule != "age" else -1
        oldest = _first_free(view, np.lexsort((view.ids, view.born))) if rule in ("age", "balanced") else -1
        found = closest if rule in ("proximity", "ttr") else oldest
        if found >= 0:
            if rule == "balanced":
                found = closest if view.distance[oldest] > mu * view.distance[closest] else oldest
            return int(view.ids[found])
        # no marker has free access: A3 lines 3-7, as in select_index
    i = select_index(rule, view.born, view.ids, view.distance, view.free_access, rng, rho, mu, time_to_reach)
    return int(view.ids[i])


def ttr_among(view, indices: np.ndarray, turn_weight: float = TURN_WEIGHT) -> int:
    """The id of the marker ``ttr`` picks among ``indices`` of a ``MarkerView`` (not empty): the
    free-access one soonest reached, else the one soonest reached. The region decision setting
    of the env chooses so inside the region the agent chose."""
    indices = np.asarray(indices)
    if indices.size == 0:
        raise ValueError("ttr_among: no marker to choose from")
    order = soonest_first(view, indices, turn_weight)
    found = _first_free(view, order)
    return int(view.ids[found if found >= 0 else order[0]])


def soonest_first(view, indices: np.ndarray | None = None, turn_weight: float = TURN_WEIGHT) -> np.ndarray:
    """Indices of a ``MarkerView``'s markers (all, or those of ``indices``) by time to reach,
    soonest first, ties by id: the order of ``ttr`` and of the observation's slots."""
    cost = view.time_to_reach(turn_weight)
    if indices is None:
        return np.lexsort((view.ids, cost))
    indices = np.asarray(indices)
    return indices[np.lexsort((view.ids[indices], cost[indices]))]
