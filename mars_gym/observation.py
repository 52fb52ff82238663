"""Observation builders: what a marker selector sees (in the manner of HighwayEnv's
``KinematicObservation``: fixed rows, a presence flag, features scaled to [-1, 1]).

Kept apart from the env so that variants (more features, an egocentric map) can be swapped in.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

__all__ = ["MarkerListObservation", "MARKER_FEATURES", "ROBOT_FEATURES"]

MARKER_FEATURES = ("presence", "x_robot", "y_robot", "distance", "distance_local", "age", "free_access")
ROBOT_FEATURES = ("x", "y", "cos_theta", "sin_theta", "known", "markers_alive", "budget_used")
AGE_SCALE_TURNS = 20  # age is divided by the poses of this many full turns in place


class MarkerListObservation:
    """The K nearest markers (ties by id) as rows of ``MARKER_FEATURES``, a mask and robot state."""

    def __init__(self, max_markers: int):
        self.max_markers = int(max_markers)
        self.n_features = len(MARKER_FEATURES)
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
            rows[:n, 6] = view.free_access[order]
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
