"""The knowledge map G as a ROS map_server pair (PGM + YAML), and back.

map_server's trinary convention (negate 0): free 254, occupied 0, unknown 205; a cell is free when
(255 - v) / 255 < free_thresh, occupied when above occupied_thresh, unknown between.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import yaml

from .files import write_atomic
from .knowledge import FREE, OCCUPIED, UNKNOWN
from .world import read_map_server

__all__ = ["write_ros_map", "read_ros_map", "DEFAULT_RESOLUTION"]

PGM_FREE, PGM_OCCUPIED, PGM_UNKNOWN = 254, 0, 205
FREE_THRESH, OCCUPIED_THRESH = 0.196, 0.65
#: metres per cell of a map that carries none (a PNG), as map_server maps commonly have
DEFAULT_RESOLUTION = 0.05


def write_ros_map(grid: np.ndarray, prefix: str | os.PathLike, resolution: float = DEFAULT_RESOLUTION,
                  origin: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> tuple[Path, Path]:
    """Write ``prefix.pgm`` and ``prefix.yaml``. Row 0 of G is the image's top row, as map_server
    expects; ``origin`` is the pose of the lower-left pixel (metres, radians)."""
    if not resolution > 0:
        raise ValueError(f"resolution must be > 0 m/px, got {resolution!r}")
    prefix = Path(prefix)
    prefix.parent.mkdir(parents=True, exist_ok=True)
    pgm = np.full(grid.shape, PGM_UNKNOWN, np.uint8)
    pgm[grid == FREE] = PGM_FREE
    pgm[grid == OCCUPIED] = PGM_OCCUPIED
    ok, data = cv2.imencode(".pgm", pgm)
    if not ok:
        raise OSError(f"could not encode {prefix}.pgm")
    pgm_path = prefix.with_suffix(".pgm")
    yaml_path = prefix.with_suffix(".yaml")
    write_atomic(pgm_path, data.tobytes())
    meta = {"image": pgm_path.name, "mode": "trinary", "resolution": float(resolution),
            "origin": [float(v) for v in origin], "negate": 0, "occupied_thresh": OCCUPIED_THRESH,
            "free_thresh": FREE_THRESH}
    write_atomic(yaml_path, yaml.safe_dump(meta, sort_keys=False).encode())
    return pgm_path, yaml_path


def read_ros_map(yaml_path: str | os.PathLike) -> np.ndarray:
    """A map_server pair as a trinary grid in G's values (150 unknown, 255 free, 0 occupied)."""
    free, occupied, _ = read_map_server(yaml_path)
    out = np.full(free.shape, UNKNOWN, np.uint8)
    out[free] = FREE
    out[occupied] = OCCUPIED
    return out
