"""How right the robot's map and pose are, against the ground truth (docs/realism.md).

With the paper's ideal robot every known cell of G is right by construction; an imperfect robot's
map is not, and coverage alone cannot tell. Occupied precision and recall allow one pixel: an
obstacle of G within one cell (8-neighbourhood) of an obstacle of the truth is right, and an
obstacle of the truth that bounds the observable free space is found when G has an obstacle within
one cell of it. The false-free share is the figure a robot's safety rests on: cells G calls free
that are obstacles in the truth.
"""

from __future__ import annotations

import cv2
import numpy as np

from .knowledge import FREE, OCCUPIED

__all__ = ["map_quality", "map_errors", "pose_errors"]

_SQUARE = np.ones((3, 3), np.uint8)


def _within_one(mask: np.ndarray) -> np.ndarray:
    return cv2.dilate(mask.view(np.uint8), _SQUARE) > 0


def map_errors(grid: np.ndarray, free: np.ndarray, observable: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where G is wrong, as masks: (false_free, missed). False free: G calls the cell free, the
    truth has an obstacle. Missed: an obstacle of the truth that bounds the observable free space
    with no obstacle of G within one cell (what ``occupied_recall`` counts against)."""
    obstacle = ~free
    false_free = (grid == FREE) & obstacle
    missed = obstacle & _within_one(observable) & ~_within_one(grid == OCCUPIED)
    return false_free, missed


def map_quality(grid: np.ndarray, free: np.ndarray, observable: np.ndarray) -> dict[str, float]:
    """``occupied_precision``, ``occupied_recall`` and ``false_free`` (shares in [0, 1]) of G
    against the truth's free cells; an empty set scores 1 (precision, recall) or 0 (false free)."""
    occupied = grid == OCCUPIED
    believed_free = grid == FREE
    obstacle = ~free
    n_occupied = int(occupied.sum())
    precision = float(np.count_nonzero(occupied & _within_one(obstacle)) / n_occupied) if n_occupied else 1.0
    bounding = obstacle & _within_one(observable)
    n_bounding = int(bounding.sum())
    recall = float(np.count_nonzero(bounding & _within_one(occupied)) / n_bounding) if n_bounding else 1.0
    n_free = int(believed_free.sum())
    false_free = float(np.count_nonzero(believed_free & obstacle) / n_free) if n_free else 0.0
    return {"occupied_precision": precision, "occupied_recall": recall, "false_free": false_free}


def pose_errors(believed: np.ndarray, true: np.ndarray, cell_size: float) -> dict[str, float]:
    """RMS and largest distance between the believed and the true poses ((n, 3) arrays of x, y,
    theta in px and rad), in px and metres, and the RMS heading error (rad)."""
    d = np.hypot(believed[:, 0] - true[:, 0], believed[:, 1] - true[:, 1])
    dth = np.arctan2(np.sin(believed[:, 2] - true[:, 2]), np.cos(believed[:, 2] - true[:, 2]))
    rms = float(np.sqrt(np.mean(d * d))) if d.size else 0.0
    largest = float(d.max()) if d.size else 0.0
    return {"pose_error_rms_px": rms, "pose_error_max_px": largest, "pose_error_rms_m": rms * cell_size,
            "pose_error_max_m": largest * cell_size,
            "heading_error_rms": float(np.sqrt(np.mean(dth * dth))) if dth.size else 0.0}
