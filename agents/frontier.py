"""Frontier exploration (Yamauchi 1997), with the nearest-frontier and explore_lite cost variants.

Frontier cells are known-free cells of G with an unknown 4-neighbour. They are grouped into
8-connected clusters; a cluster's goal is the reachable cell (by A*'s passability on G) nearest
its centroid among those within the reach radius of the cluster (so that the LiDAR sees it from
there) and not near a goal already tried. The agent drives to the best goal with the shared
controller (A* planner) and is done when no cluster of ``min_size`` cells with a reachable goal
is left. Goals already tried are blacklisted: explore_lite blacklists the abandoned ones, and a
reached goal whose frontier is still there is one the LiDAR cannot clear from that spot.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from mars_gym.knowledge import FREE, UNKNOWN
from mars_gym.planning import geodesic_distance, passable_mask

from .base import Agent

__all__ = ["FrontierAgent", "frontier_clusters"]


def frontier_clusters(grid: np.ndarray, min_size: int) -> list[np.ndarray]:
    """Frontier cells grouped into 8-connected clusters of at least ``min_size`` cells, as (y, x)."""
    unknown = (grid == UNKNOWN).astype(np.uint8)
    cross = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8)
    near_unknown = cv2.dilate(unknown, cross) > 0
    frontier = ((grid == FREE) & near_unknown).astype(np.uint8)
    n, labels = cv2.connectedComponents(frontier, connectivity=8)
    if n <= 1:
        return []
    cells = np.flatnonzero(frontier)  # only the frontier cells, not the whole map, are sorted
    lab = labels.ravel()[cells]
    order = np.argsort(lab, kind="stable")
    cells, lab = cells[order], lab[order]
    counts = np.bincount(lab, minlength=n)
    starts = np.concatenate([[0], np.cumsum(counts)])
    w = grid.shape[1]
    out = []
    for label in range(1, n):
        if counts[label] < min_size:
            continue
        idx = cells[starts[label] : starts[label + 1]]
        out.append(np.stack([idx // w, idx % w], axis=1))
    return out


class FrontierAgent(Agent):
    """``cost="distance"``: the nearest goal by path distance. ``cost="explore_lite"``:
    ``distance_weight x path distance - size_weight x cluster size`` (explore_lite's potential and
    gain scales, both in px). Goals are first searched within ``search_ranges`` x mS of path
    distance, and on the whole map only when none lies there: exact for the nearest rule, a
    bound on the cost rule (a bigger cluster farther away is not weighed against a near one)."""

    env_options = {"end_on_empty": False, "planner": "astar"}

    def __init__(self, cost: str = "distance", min_size: int = 4, distance_weight: float = 3.0,
                 size_weight: float = 1.0, search_ranges: float = 8.0, seed: int | None = None):
        super().__init__(seed)
        if cost not in ("distance", "explore_lite"):
            raise ValueError(f"unknown frontier cost {cost!r}; known: ['distance', 'explore_lite']")
        if int(min_size) < 1:
            raise ValueError(f"min_size must be >= 1, got {min_size!r}")
        self.cost = cost
        self.min_size = int(min_size)
        self.distance_weight = float(distance_weight)
        self.size_weight = float(size_weight)
        self.search_ranges = float(search_ranges)
        self.max_clears = 2
        self._clears = 0
        self.name = "frontier" if cost == "distance" else "frontier-cost"
        self.blacklist: list[tuple[float, float]] = []
        self._last_goal: tuple[float, float] | None = None

    def reset(self, env, obs, info, seed=None):
        super().reset(env, obs, info, seed)
        self.blacklist = []
        self._last_goal = None
        self._clears = 0

    def act(self, env, obs, info):
        base = env.unwrapped
        ex = base.explorer
        if self._last_goal is not None:
            # a goal is tried once: reached, the frontier it served has moved on (or can never be
            # seen from there); abandoned, it is unreachable (explore_lite blacklists these)
            self.blacklist.append(self._last_goal)
        grid = base.knowledge_view()
        cfg = base.config
        x, y = ex.position
        clusters = frontier_clusters(grid, self.min_size)
        if not clusters:
            return None
        # A*'s passability rule, everywhere; the distance field reaches only what is reachable
        sx, sy = int(math.floor(x)), int(math.floor(y))
        passable = passable_mask(grid, ex.d2, x, y, cfg.radius)
        # search near the robot first: most goals lie within a few ranges; the whole map only
        # when no frontier is reachable in the window (exact for the nearest rule)
        bound = self.search_ranges * cfg.max_range
        dist = geodesic_distance(passable, sx, sy, bound)
        goal = self._best_goal(grid, clusters, dist, cfg)
        if goal is None and np.isfinite(bound):
            dist = geodesic_distance(passable, sx, sy)
            goal = self._best_goal(grid, clusters, dist, cfg)
        if goal is None and self.blacklist and self._clears < self.max_clears:
            # every reachable frontier lies near a goal already tried: forget the old goals and
            # look again (a bounded number of times, so unclearable frontiers cannot loop)
            self._clears += 1
            self.blacklist = []
            goal = self._best_goal(grid, clusters, dist, cfg)
        self._last_goal = goal
        return goal

    def _best_goal(self, grid, clusters, dist, cfg):
        reach = cfg.reach_px
        size = 2 * int(math.ceil(reach)) + 1
        disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
        black_r2 = (cfg.gamma_px / 2.0) ** 2 + reach * reach
        best, best_cost = None, math.inf
        for cells in clusters:
            y0, x0 = cells.min(axis=0)
            y1, x1 = cells.max(axis=0) + 1
            pad = size
            ya, xa = max(0, y0 - pad), max(0, x0 - pad)
            yb, xb = min(grid.shape[0], y1 + pad), min(grid.shape[1], x1 + pad)
            local = np.zeros((yb - ya, xb - xa), np.uint8)
            local[cells[:, 0] - ya, cells[:, 1] - xa] = 1
            near = (cv2.dilate(local, disk) > 0) & np.isfinite(dist[ya:yb, xa:xb])
            cand = np.argwhere(near)
            if cand.size == 0:
                continue  # no reachable cell sees this frontier
            cy, cx = cells.mean(axis=0)
            gy = cand[:, 0] + ya + 0.5
            gx = cand[:, 1] + xa + 0.5
            ok = np.ones(len(gx), bool)
            for bx, by in self.blacklist:
                ok &= (gx - bx) ** 2 + (gy - by) ** 2 >= black_r2
            if not ok.any():
                continue
            gy, gx = gy[ok], gx[ok]
            k = int(np.argmin((gy - 0.5 - cy) ** 2 + (gx - 0.5 - cx) ** 2))
            goal = (float(gx[k]), float(gy[k]))
            d = float(dist[int(gy[k]), int(gx[k])])
            cost = d if self.cost == "distance" else self.distance_weight * d - self.size_weight * len(cells)
            if cost < best_cost:
                best, best_cost = goal, cost
        return best
