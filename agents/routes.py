"""The baselines that know the map (Sec. 5.1, design §12): zigzag and ACO routes.

Route markers lie on a grid over the reachable free space, ``spacing_factor x mS`` apart, each
snapped to the drivable cell nearest its grid point. Zigzag visits the rows left to right, then
right to left. ACO orders them with an Ant Colony System (Dorigo and Gambardella 1997, with
candidate lists; compiled with numba rather than vectorised in numpy, 50x faster here) over
geodesic distances, then 2-opt; its initial best tour is nearest neighbour + 2-opt, so it is
never longer. The robot drives the route with the shared controller, planning each leg with A* on
the ground truth. Planning time is the PT of Table 5.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from mars_gym._jit import njit
from mars_gym.envs.action import GOAL_DONE
from mars_gym.planning import geodesic_distance
from mars_gym.world import World

from .base import Agent

__all__ = ["RouteAgent", "route_points", "zigzag_order", "aco_order", "nearest_neighbour_order", "two_opt",
           "path_length", "geodesic_matrix"]


def route_points(free: np.ndarray, edt: np.ndarray, start_xy: tuple[float, float], radius: float,
                 spacing: float) -> np.ndarray:
    """Grid points over the drivable space reachable from the start, as (x, y) cell centres."""
    drivable = (edt > radius + 1.0).astype(np.uint8)
    _, labels = cv2.connectedComponents(drivable, connectivity=8)
    sx, sy = int(start_xy[0]), int(start_xy[1])
    label = labels[sy, sx]
    if label == 0:  # the start is closer to a wall than radius + 1: take the nearest component
        ys, xs = np.nonzero(labels)
        k = int(np.argmin((xs - sx) ** 2 + (ys - sy) ** 2))
        label = labels[ys[k], xs[k]]
    mask = labels == label
    h, w = free.shape
    half = spacing / 2.0
    points = []
    for gy in np.arange(half, h, spacing):
        for gx in np.arange(half, w, spacing):
            y0, y1 = int(max(0, gy - half)), int(min(h, gy + half + 1))
            x0, x1 = int(max(0, gx - half)), int(min(w, gx + half + 1))
            ys, xs = np.nonzero(mask[y0:y1, x0:x1])
            if ys.size == 0:
                continue
            k = int(np.argmin((xs + x0 + 0.5 - gx) ** 2 + (ys + y0 + 0.5 - gy) ** 2))
            points.append((xs[k] + x0 + 0.5, ys[k] + y0 + 0.5))
    return np.array(points, dtype=np.float64).reshape(-1, 2)


def zigzag_order(points: np.ndarray, spacing: float) -> np.ndarray:
    """Rows top to bottom, alternately left to right and right to left."""
    rows = np.floor(points[:, 1] / spacing).astype(int)
    order = []
    for i, row in enumerate(np.unique(rows)):
        idx = np.flatnonzero(rows == row)
        idx = idx[np.argsort(points[idx, 0], kind="stable")]
        order.extend(idx if i % 2 == 0 else idx[::-1])
    return np.array(order, dtype=np.int64)


def geodesic_matrix(points: np.ndarray, free: np.ndarray, edt: np.ndarray, radius: float,
                    start_xy: tuple[float, float], spacing: float) -> np.ndarray:
    """Path distances between the start (row 0) and the points (rows 1..n), on a grid coarsened by
    up to 4 (a quarter of the route spacing) for speed; pairs the coarse grid does not join get 3x
    their Euclidean distance."""
    factor = int(max(1, min(4, spacing // 4)))
    drivable = (edt > radius + 1.0).astype(np.float32)
    h, w = free.shape
    ch, cw = math.ceil(h / factor), math.ceil(w / factor)
    padded = np.zeros((ch * factor, cw * factor), np.float32)
    padded[:h, :w] = drivable
    coarse = padded.reshape(ch, factor, cw, factor).mean(axis=(1, 3)) >= 0.5
    nodes = np.vstack([np.asarray(start_xy, float)[None], points])
    cells = np.minimum((nodes / factor).astype(int), [cw - 1, ch - 1])
    coarse[cells[:, 1], cells[:, 0]] = True
    n = nodes.shape[0]
    dist = np.empty((n, n))
    for i in range(n):
        field = geodesic_distance(coarse, int(cells[i, 0]), int(cells[i, 1]))
        dist[i] = field[cells[:, 1], cells[:, 0]] * factor
    euclid = np.hypot(nodes[:, None, 0] - nodes[None, :, 0], nodes[:, None, 1] - nodes[None, :, 1])
    bad = ~np.isfinite(dist)
    dist[bad] = 3.0 * euclid[bad]
    dist = np.maximum(0.5 * (dist + dist.T), euclid)
    np.fill_diagonal(dist, 0.0)
    return dist


def path_length(order: np.ndarray, dist: np.ndarray) -> float:
    """Length of the open path start (node 0) -> order[0] -> ... (order indexes nodes 1..n)."""
    nodes = np.concatenate([[0], order + 1])
    return float(dist[nodes[:-1], nodes[1:]].sum())


def nearest_neighbour_order(dist: np.ndarray) -> np.ndarray:
    n = dist.shape[0] - 1
    visited = np.zeros(n + 1, bool)
    visited[0] = True
    cur = 0
    order = []
    for _ in range(n):
        d = np.where(visited, np.inf, dist[cur])
        cur = int(np.argmin(d))
        visited[cur] = True
        order.append(cur - 1)
    return np.array(order, dtype=np.int64)


@njit
def _two_opt(path, dist):
    """2-opt on an open path whose first node (the start) stays fixed."""
    n = path.shape[0]
    improved = True
    while improved:
        improved = False
        for i in range(1, n - 1):
            a = path[i - 1]
            b = path[i]
            for j in range(i + 1, n):
                c = path[j]
                d_old = dist[a, b]
                d_new = dist[a, c]
                if j + 1 < n:
                    e = path[j + 1]
                    d_old += dist[c, e]
                    d_new += dist[b, e]
                if d_new < d_old - 1e-9:
                    path[i : j + 1] = path[i : j + 1][::-1].copy()
                    improved = True
                    b = path[i]
    return path


def two_opt(order: np.ndarray, dist: np.ndarray) -> np.ndarray:
    path = np.concatenate([[0], order + 1]).astype(np.int64)
    return _two_opt(path, dist)[1:] - 1


@njit
def _acs(dist, cand, n_ants, iterations, beta, q0, rho, xi, tau0, best, best_len, seed):
    """Ant Colony System on an open path from node 0 (Dorigo and Gambardella 1997), compiled.

    Each step an ant looks at the nearest unvisited candidates of its node (all unvisited nodes
    when none is left): with probability q0 it takes the best tau x eta^beta, else it draws one in
    proportion. Local update on every edge taken, global update on the best path so far.
    """
    np.random.seed(seed)
    n = dist.shape[0]
    tau = np.full((n, n), tau0)
    path = np.empty(n, dtype=np.int64)
    visited = np.zeros(n, dtype=np.bool_)
    weights = np.empty(cand.shape[1])
    for _ in range(iterations):
        for _a in range(n_ants):
            visited[:] = False
            visited[0] = True
            path[0] = 0
            cur = 0
            length = 0.0
            for step in range(1, n):
                m = 0
                total = 0.0
                for c in range(cand.shape[1]):
                    j = cand[cur, c]
                    if visited[j]:
                        weights[c] = 0.0
                        continue
                    wgt = tau[cur, j] * (1.0 / max(dist[cur, j], 1e-9)) ** beta
                    weights[c] = wgt
                    total += wgt
                    m += 1
                nxt = -1
                if m > 0:
                    if np.random.random() < q0:
                        best_w = -1.0
                        for c in range(cand.shape[1]):
                            if weights[c] > best_w:
                                best_w = weights[c]
                                nxt = cand[cur, c]
                    else:
                        u = np.random.random() * total
                        acc = 0.0
                        for c in range(cand.shape[1]):
                            acc += weights[c]
                            if weights[c] > 0.0 and acc >= u:
                                nxt = cand[cur, c]
                                break
                        if nxt < 0:
                            for c in range(cand.shape[1] - 1, -1, -1):
                                if weights[c] > 0.0:
                                    nxt = cand[cur, c]
                                    break
                else:  # every candidate visited: the nearest unvisited node
                    d_best = np.inf
                    for j in range(n):
                        if not visited[j] and dist[cur, j] < d_best:
                            d_best = dist[cur, j]
                            nxt = j
                length += dist[cur, nxt]
                tau[cur, nxt] = (1.0 - xi) * tau[cur, nxt] + xi * tau0
                tau[nxt, cur] = tau[cur, nxt]
                visited[nxt] = True
                path[step] = nxt
                cur = nxt
            if length < best_len:
                best_len = length
                best[:] = path
        for step in range(1, n):
            a = best[step - 1]
            b = best[step]
            tau[a, b] = (1.0 - rho) * tau[a, b] + rho / best_len
            tau[b, a] = tau[a, b]
    return best, best_len


def aco_order(dist: np.ndarray, rng: np.random.Generator, n_ants: int = 10, iterations: int = 60,
              beta: float = 2.0, q0: float = 0.9, rho: float = 0.1, xi: float = 0.1,
              candidates: int = 20) -> np.ndarray:
    """Order of the route points (indices of nodes 1..n) by ACS, then 2-opt.

    Pheromone starts at 1 / (n L), L the nearest neighbour + 2-opt path, which is also the first
    best path, so the result is never longer than it. Deterministic in ``rng``.
    """
    n = dist.shape[0]
    best = two_opt(nearest_neighbour_order(dist), dist)
    best_len = path_length(best, dist)
    if n <= 3:
        return best
    k = min(candidates, n - 1)
    cand = np.argsort(dist + np.diag(np.full(n, np.inf)), axis=1, kind="stable")[:, :k].astype(np.int64)
    start = np.concatenate([[0], best + 1]).astype(np.int64)
    path, length = _acs(dist, cand, int(n_ants), int(iterations), beta, q0, rho, xi, 1.0 / (n * best_len),
                        start, best_len, int(rng.integers(2**31 - 1)))
    order = path[1:] - 1
    improved = two_opt(order, dist)
    return improved if path_length(improved, dist) <= best_len else best


class RouteAgent(Agent):
    """``method="zigzag"`` or ``"aco"``: plans a route over the known map at reset, then drives it."""

    env_options = {"end_on_empty": False, "plan_on": "truth", "planner": "astar", "observation": "none",
                   "action_type": "goal"}
    plans_ahead = True

    def __init__(self, method: str = "zigzag", spacing_factor: float = 0.75, iterations: int = 60,
                 n_ants: int = 10, seed: int | None = None):
        super().__init__(seed)
        if method not in ("zigzag", "aco"):
            raise ValueError(f"unknown route method {method!r}; known: ['zigzag', 'aco']")
        if not float(spacing_factor) > 0:
            raise ValueError(f"spacing_factor must be > 0, got {spacing_factor!r}")
        for name, value in (("iterations", iterations), ("n_ants", n_ants)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        self.method = method
        self.name = method
        self.spacing_factor = float(spacing_factor)
        self.iterations = int(iterations)
        self.n_ants = int(n_ants)
        self.route = np.zeros((0, 2))
        self._next = 0

    def plan(self, world, config, start_xy) -> np.ndarray:
        spacing = self.spacing_factor * config.max_range
        points = route_points(world.free, world.edt, start_xy, config.radius, spacing)
        if self.method == "zigzag":
            return points[zigzag_order(points, spacing)]
        dist = geodesic_matrix(points, world.free, world.edt, config.radius, start_xy, spacing)
        return points[aco_order(dist, self.rng, n_ants=self.n_ants, iterations=self.iterations)]

    def reset(self, env, obs, info, seed=None):
        super().reset(env, obs, info, seed)
        base = env.unwrapped
        # the routes know the map by definition (design §12): the env's ground-truth view
        x, y, _ = base.robot_pose()
        self.route = self.plan(World(free=base.ground_truth_view()), base.config, (x, y))
        self._next = 0

    def act(self, env, obs, info):
        if self._next >= len(self.route):
            return GOAL_DONE
        x, y = self.route[self._next]
        self._next += 1
        return np.array([x, y], dtype=np.float64)
