"""Frontier exploration (Yamauchi 1997), with the nearest-frontier and explore_lite cost variants.

Frontier cells are known-free cells of G with an unknown 4-neighbour. They are grouped into
8-connected clusters; a cluster's goal is the reachable cell (by A*'s passability on G) nearest
its centroid among those within the reach radius of the cluster (so that the LiDAR sees it from
there) and not near a goal already tried. The agent drives to the best goal with the shared
controller (A* planner) and is done when no cluster of ``min_size`` cells with a reachable goal
is left. Goals already tried are blacklisted: explore_lite blacklists the abandoned ones, and a
reached goal whose frontier is still there is one the LiDAR cannot clear from that spot.

Under a noisy sensor (any but ``ideal`` sensing with the exact pose) the fused map can close
round the robot: cells thickened by range noise, with the clearance A* keeps, cut it off from
the space it drove through, and no frontier is reachable (the Intel lab map under the UTM-30LX
ended at 8.7 % after 1,470 poses). When no goal is left but frontiers are, and the robot reaches
less of the passable map than it is cut off from, the agent drives to the reachable cell nearest
the cut, beyond its reach radius (move_base's recovery: look again from another spot, so that
later beams clear the cells), up to ``recoveries`` goals in a row, each away from the last. With
an exact sensor the recovery is off, people walking or not (docs/movers.md saw no such trap), so
that those episodes are the ones before it.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from mars_gym._jit import njit
from mars_gym.envs.action import GOAL_DONE
from mars_gym.knowledge import FREE, UNKNOWN
from mars_gym.planning import geodesic_distance, passable_mask
from mars_gym.raster import neighbour, paint_disk_at

from .base import Agent

__all__ = ["FrontierAgent", "frontier_clusters"]


def _mark_near(raster: np.ndarray | None, goal, shape, cfg) -> np.ndarray:
    """``raster`` (made when None) with the cells near a tried ``goal`` set: within the reach
    radius of the cells half a marker spacing from it."""
    if raster is None:
        raster = np.zeros(shape, np.uint8)
    paint_disk_at(raster, goal[0], goal[1], (cfg.gamma_px / 2.0) ** 2 + cfg.reach_px ** 2, 1)
    return raster


@njit
def _frontier_clusters(grid, free, unknown, min_size):
    """Frontier cells (free, with an unknown 4-neighbour) labelled 8-connected by a flood fill
    seeded in raster order: (cells, starts), cluster i is cells[starts[i]:starts[i + 1]] (flat
    indices, ascending). One pass over the map and one over its frontier: no full-map labels."""
    h, w = grid.shape
    pending = np.zeros(h * w, dtype=np.bool_)
    seeds = []
    for y in range(h):
        for x in range(w):
            if grid[y, x] != free:
                continue
            if ((y > 0 and grid[y - 1, x] == unknown) or (y + 1 < h and grid[y + 1, x] == unknown)
                    or (x > 0 and grid[y, x - 1] == unknown) or (x + 1 < w and grid[y, x + 1] == unknown)):
                pending[y * w + x] = True
                seeds.append(y * w + x)
    cells = np.empty(len(seeds), dtype=np.int64)
    starts = [0]
    top = 0
    for seed in seeds:
        if not pending[seed]:
            continue
        pending[seed] = False
        begin = top
        cells[top] = seed
        top += 1
        head = begin
        while head < top:
            cur = cells[head]
            head += 1
            cx = cur % w
            cy = cur // w
            for nb in range(8):
                nx, ny, inside = neighbour(cx, cy, nb, w, h)
                if not inside:
                    continue
                nxt = ny * w + nx
                if pending[nxt]:
                    pending[nxt] = False
                    cells[top] = nxt
                    top += 1
        if top - begin < min_size:
            top = begin  # too small: dropped
        else:
            cells[begin:top] = np.sort(cells[begin:top])
            starts.append(top)
    return cells[:top], np.array(starts, dtype=np.int64)


def frontier_clusters(grid: np.ndarray, min_size: int) -> list[np.ndarray]:
    """Frontier cells grouped into 8-connected clusters of at least ``min_size`` cells, as (y, x),
    in the raster order of each cluster's first cell."""
    cells, starts = _frontier_clusters(grid, FREE, UNKNOWN, int(min_size))
    w = grid.shape[1]
    yx = np.stack([cells // w, cells % w], axis=1)
    return [yx[starts[i] : starts[i + 1]] for i in range(len(starts) - 1)]


class FrontierAgent(Agent):
    """``cost="distance"``: the nearest goal by path distance. ``cost="explore_lite"``:
    ``distance_weight x path distance - size_weight x cluster size`` (explore_lite's potential and
    gain scales, both in px). Goals are first searched within ``search_ranges`` x mS of path
    distance, and on the whole map only when none lies there: exact for the nearest rule, a
    bound on the cost rule (a bigger cluster farther away is not weighed against a near one)."""

    env_options = {"end_on_empty": False, "planner": "astar", "observation": "none", "action_type": "goal"}

    def __init__(self, cost: str = "distance", min_size: int = 4, distance_weight: float = 3.0,
                 size_weight: float = 1.0, search_ranges: float = 8.0, recoveries: int = 5,
                 seed: int | None = None):
        super().__init__(seed)
        if cost not in ("distance", "explore_lite"):
            raise ValueError(f"unknown frontier cost {cost!r}; known: ['distance', 'explore_lite']")
        if int(min_size) < 1:
            raise ValueError(f"min_size must be >= 1, got {min_size!r}")
        if isinstance(recoveries, bool) or not isinstance(recoveries, (int, np.integer)) or recoveries < 0:
            raise ValueError(f"recoveries must be an integer >= 0, got {recoveries!r}")
        self.cost = cost
        self.min_size = int(min_size)
        self.distance_weight = float(distance_weight)
        self.size_weight = float(size_weight)
        self.search_ranges = float(search_ranges)
        self.max_clears = 2
        self._clears = 0
        self.recoveries = int(recoveries)
        self._recovering = 0  # recovery goals in a row
        self._recovery_tried: np.ndarray | None = None  # near the goals of this row (forgetting keeps it)
        self.recovered = 0  # recovery goals this episode
        self.name = "frontier" if cost == "distance" else "frontier-cost"
        self.blacklist: list[tuple[float, float]] = []
        self._last_goal: tuple[float, float] | None = None
        self._blocked: np.ndarray | None = None

    def reset(self, env, obs, info, seed=None):
        super().reset(env, obs, info, seed)
        self.blacklist = []
        self._last_goal = None
        self._clears = 0
        self._blocked = None
        self._recovering = 0
        self._recovery_tried = None
        self.recovered = 0

    def _forget_goals(self):
        self.blacklist = []
        if self._blocked is not None:
            self._blocked[:] = 0

    def _block(self, goal, shape, cfg):
        """Blacklist ``goal``: a raster of the cells near tried goals keeps the per-candidate
        test O(1), however many goals were tried (thousands on map3)."""
        self.blacklist.append(goal)
        self._blocked = _mark_near(self._blocked, goal, shape, cfg)

    def act(self, env, obs, info):
        base = env.unwrapped
        grid = base.knowledge_view()
        cfg = base.config
        if self._last_goal is not None:
            # a goal is tried once: reached, the frontier it served has moved on (or can never be
            # seen from there); abandoned, it is unreachable (explore_lite blacklists these)
            self._block(self._last_goal, grid.shape, cfg)
        x, y, _ = base.robot_pose()
        clusters = frontier_clusters(grid, self.min_size)
        if not clusters:
            return GOAL_DONE
        # A*'s passability rule, everywhere; the distance field reaches only what is reachable
        sx, sy = int(math.floor(x)), int(math.floor(y))
        passable = passable_mask(grid, base.obstacle_distance_view(), x, y, cfg.radius)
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
            self._forget_goals()
            goal = self._best_goal(grid, clusters, dist, cfg)
        if goal is not None:
            self._recovering = 0
            self._recovery_tried = None
        elif self._recovering < self.recoveries and not (base.sensor.ideal and base.pose.exact):
            # ``dist`` covers the whole map here: the windowed search found nothing
            goal = self._recovery_goal(passable, dist, x, y, cfg.reach_px)
            if goal is not None:
                self._recovering += 1
                self.recovered += 1
                self._recovery_tried = _mark_near(self._recovery_tried, goal, grid.shape, cfg)
        self._last_goal = goal
        return GOAL_DONE if goal is None else np.array(goal, dtype=np.float64)

    def _recovery_goal(self, passable, dist, x, y, reach):
        """The reachable cell nearest the passable cells the robot is cut off from, when those
        are more than it reaches (a map closed round it, not a finished one); None otherwise.
        The cell lies beyond ``reach`` of the robot, or the goal would count as reached at once."""
        reachable = np.isfinite(dist)
        cut = passable & ~reachable
        if int(cut.sum()) <= int(reachable.sum()):
            return None
        ys, xs = np.indices(dist.shape)
        ok = reachable & ((xs + 0.5 - x) ** 2 + (ys + 0.5 - y) ** 2 > reach * reach)
        if self._recovery_tried is not None:
            ok &= self._recovery_tried == 0  # each try looks from elsewhere
        if not ok.any():
            return None
        to_cut = cv2.distanceTransform((~cut).astype(np.uint8), cv2.DIST_L2, 5)
        gy, gx = np.unravel_index(int(np.argmin(np.where(ok, to_cut, np.inf))), to_cut.shape)
        return float(gx) + 0.5, float(gy) + 0.5

    def _cost(self, d, size):
        return d if self.cost == "distance" else self.distance_weight * d - self.size_weight * size

    def _best_goal(self, grid, clusters, dist, cfg):
        reach = cfg.reach_px
        size = 2 * int(math.ceil(reach)) + 1
        disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
        blocked = self._blocked  # None until a goal is tried; all zero after the goals are forgotten
        best, best_cost = None, math.inf
        for cells in clusters:
            y0, x0 = cells.min(axis=0)
            y1, x1 = cells.max(axis=0) + 1
            pad = size
            ya, xa = max(0, y0 - pad), max(0, x0 - pad)
            yb, xb = min(grid.shape[0], y1 + pad), min(grid.shape[1], x1 + pad)
            window = dist[ya:yb, xa:xb]
            nearest = window.min()
            # no goal of this cluster is reachable, or none can beat the best: its cost is at
            # least that of the nearest reachable cell around it (exact pruning, both costs)
            if not np.isfinite(nearest) or self._cost(float(nearest), len(cells)) >= best_cost:
                continue
            local = np.zeros((yb - ya, xb - xa), np.uint8)
            local[cells[:, 0] - ya, cells[:, 1] - xa] = 1
            near = (cv2.dilate(local, disk) > 0) & np.isfinite(window)
            if blocked is not None:
                near &= blocked[ya:yb, xa:xb] == 0
            cand = np.argwhere(near)
            if cand.size == 0:
                continue  # no reachable cell sees this frontier, or all lie near tried goals
            cy, cx = cells.mean(axis=0)
            gy = cand[:, 0] + ya + 0.5
            gx = cand[:, 1] + xa + 0.5
            k = int(np.argmin((gy - 0.5 - cy) ** 2 + (gx - 0.5 - cx) ** 2))
            goal = (float(gx[k]), float(gy[k]))
            cost = self._cost(float(dist[int(gy[k]), int(gx[k])]), len(cells))
            if cost < best_cost:
                best, best_cost = goal, cost
        return best
