"""Observation builders: what a marker selector sees (in the manner of HighwayEnv's
``KinematicObservation``: fixed rows, a presence flag, features scaled to [-1, 1]).

Kept apart from the env so that variants (more features, an egocentric map) can be swapped in.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from .knowledge import UNKNOWN

__all__ = ["MarkerListObservation", "MARKER_FEATURES", "BASE_FEATURES", "EXTRA_FEATURES", "ROBOT_FEATURES"]

BASE_FEATURES = ("presence", "x_robot", "y_robot", "distance", "distance_local", "age", "free_access")
EXTRA_FEATURES = ("unknown_around", "path_distance")
MARKER_FEATURES = BASE_FEATURES + EXTRA_FEATURES
ROBOT_FEATURES = ("x", "y", "cos_theta", "sin_theta", "known", "markers_alive", "budget_used")
AGE_SCALE_TURNS = 20  # age is divided by the poses of this many full turns in place


class MarkerListObservation:
    """The K nearest markers (ties by id) as rows of features, a mask and robot state.

    The rows always hold ``BASE_FEATURES``; ``extra`` adds any of ``EXTRA_FEATURES``:
    ``unknown_around``, the unknown share of G in a square of side 2 gamma around the marker (how
    much a visit may reveal), and ``path_distance``, the robot's path length to it over the cells
    A* may use (divided by the diagonal; 1 when unreachable), which costs a distance field per step.
    """

    def __init__(self, max_markers: int, extra: tuple[str, ...] = ()):
        unknown = sorted(set(extra) - set(EXTRA_FEATURES))
        if unknown:
            raise ValueError(f"unknown marker feature(s) {unknown}; known extras: {list(EXTRA_FEATURES)}")
        self.max_markers = int(max_markers)
        self.extra = tuple(f for f in EXTRA_FEATURES if f in extra)
        self.features = BASE_FEATURES + self.extra
        self.n_features = len(self.features)
        self.slot_ids = np.empty(0, dtype=np.int64)

    def space(self) -> spaces.Dict:
        k, f = self.max_markers, self.n_features
        return spaces.Dict({
            "markers": spaces.Box(-1.0, 1.0, shape=(k * f,), dtype=np.float32),
            "mask": spaces.Box(0.0, 1.0, shape=(k,), dtype=np.float32),
            "robot": spaces.Box(-1.0, 1.0, shape=(len(ROBOT_FEATURES),), dtype=np.float32),
        })

    def observe(self, explorer, max_episode_poses: int) -> dict[str, np.ndarray]:
        k = self.max_markers
        cfg = explorer.config
        view = explorer.markers()
        x, y, theta = explorer.pose
        h, w = explorer.world.shape
        diag = math.hypot(h, w)
        order = np.lexsort((view.ids, view.distance))[:k]
        self.slot_ids = view.ids[order]
        n = order.shape[0]
        rows = np.zeros((k, self.n_features), dtype=np.float64)
        if n:
            dx = view.x[order] - x
            dy = view.y[order] - y
            c, s = math.cos(theta), math.sin(theta)
            age_scale = AGE_SCALE_TURNS * 2 * math.pi / cfg.turn_rate
            rows[:n, 0] = 1.0
            rows[:n, 1] = (c * dx + s * dy) / diag
            rows[:n, 2] = (-s * dx + c * dy) / diag
            rows[:n, 3] = view.distance[order] / diag
            rows[:n, 4] = np.minimum(view.distance[order] / cfg.max_range, 1.0)
            rows[:n, 5] = np.minimum(view.age[order] / age_scale, 1.0)
            rows[:n, 6] = view.free_access_of(order)
            col = len(BASE_FEATURES)
            if "unknown_around" in self.extra:
                rows[:n, col] = _unknown_share(explorer.grid, view.x[order], view.y[order], cfg.gamma_px)
                col += 1
            if "path_distance" in self.extra:
                rows[:n, col] = _path_distance(explorer, view.x[order], view.y[order]) / diag
        mask = np.zeros(k, dtype=np.float32)
        mask[:n] = 1.0
        robot = np.array([
            2.0 * x / w - 1.0,
            2.0 * y / h - 1.0,
            math.cos(theta),
            math.sin(theta),
            2.0 * explorer.metrics_known_fraction() - 1.0,
            2.0 * min(1.0, len(view) / k) - 1.0,
            2.0 * min(1.0, explorer.poses / max_episode_poses) - 1.0,
        ])
        return {
            "markers": np.clip(rows.ravel(), -1.0, 1.0).astype(np.float32),
            "mask": mask,
            "robot": np.clip(robot, -1.0, 1.0).astype(np.float32),
        }


def _unknown_share(grid: np.ndarray, xs: np.ndarray, ys: np.ndarray, half: float) -> np.ndarray:
    """Share of unknown cells in the square of side 2 half + 1 around each point (clipped to the map)."""
    r = max(1, int(round(half)))
    out = np.empty(xs.shape[0])
    for i, (x, y) in enumerate(zip(xs.astype(int), ys.astype(int))):
        window = grid[max(0, y - r) : y + r + 1, max(0, x - r) : x + r + 1]
        out[i] = np.count_nonzero(window == UNKNOWN) / max(1, window.size)
    return out


def _path_distance(explorer, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Path length (px) from the robot to each point over A*'s passable cells; the diagonal when
    unreachable. A marker borders unknown space, so the nearest passable cell within the reach
    radius stands for it."""
    from .planning import geodesic_distance, passable_mask

    cfg = explorer.config
    x, y = explorer.position
    passable = passable_mask(explorer.grid, explorer.d2, x, y, cfg.radius)
    field = geodesic_distance(passable, int(x), int(y))
    h, w = field.shape
    diag = math.hypot(h, w)
    reach = int(math.ceil(cfg.reach_px))
    out = np.full(xs.shape[0], diag)
    for i, (mx, my) in enumerate(zip(xs.astype(int), ys.astype(int))):
        window = field[max(0, my - reach) : my + reach + 1, max(0, mx - reach) : mx + reach + 1]
        best = window.min() if window.size else np.inf
        if np.isfinite(best):
            out[i] = min(diag, best + reach)
    return out
