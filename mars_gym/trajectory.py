"""The paper's trajectory record (Sec. 4, 4.6): one row per pose, written as Parquet or CSV.

Columns: pose, time_s, x, y, theta (the pose the robot believes, px and rad), true_x, true_y,
true_theta (where it is: the same under the exact pose, docs/realism.md), target (marker id; -1
none, -2 a point goal), markers_alive, coverage (% of the observable free space known free),
beam_000 .. beam_N (LiDAR readings, px), and in a world with movers mover_00_x, mover_00_y ...
(where each mover stands, px; docs/movers.md).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .files import atomic_path

__all__ = ["TrajectoryRecorder", "load_log", "LOG_SUFFIXES"]

LOG_SUFFIXES = (".parquet", ".csv")


class TrajectoryRecorder:
    """A pose hook (``env.reset(options={"pose_hook": (1, recorder)})``): one row per pose."""

    def __init__(self):
        self.rows: list[tuple] = []
        self.readings: list[np.ndarray] = []
        self.movers: list[np.ndarray] = []
        self.dt = None

    def __call__(self, explorer) -> None:
        if self.dt is None:  # set at the episode's first pose
            self.dt = explorer.config.dt
        x, y, theta = explorer.pose
        true_x, true_y, true_theta = explorer.true_pose
        coverage = explorer.completeness  # the kernel's counters: no pass over the map per pose
        self.rows.append((explorer.poses, explorer.poses * self.dt, x, y, theta, true_x, true_y, true_theta,
                          explorer.target_id, explorer.n_markers, coverage))
        self.readings.append(explorer.readings.astype(np.float32))
        if explorer.crowd.x.size:
            self.movers.append(explorer.mover_positions.ravel().astype(np.float32))

    def frame(self):
        import pandas as pd

        cols = ["pose", "time_s", "x", "y", "theta", "true_x", "true_y", "true_theta", "target", "markers_alive",
                "coverage"]
        df = pd.DataFrame(self.rows, columns=cols)
        if self.readings:
            beams = np.stack(self.readings)
            beam_df = pd.DataFrame(beams, columns=[f"beam_{i:03d}" for i in range(beams.shape[1])])
            df = pd.concat([df, beam_df], axis=1)
        if self.movers:
            at = np.stack(self.movers)
            names = [f"mover_{i // 2:02d}_{'xy'[i % 2]}" for i in range(at.shape[1])]
            df = pd.concat([df, pd.DataFrame(at, columns=names)], axis=1)
        return df

    def write(self, path: str | os.PathLike) -> Path:
        """Parquet for ``.parquet`` (needs pyarrow), CSV for ``.csv``; written atomically."""
        path = Path(path)
        if path.suffix not in LOG_SUFFIXES:
            raise ValueError(f"trajectory log {str(path)!r}: name it .parquet or .csv, the formats it is written in")
        df = self.frame()
        with atomic_path(path) as tmp:
            if path.suffix == ".parquet":
                df.to_parquet(tmp, index=False)
            else:
                df.to_csv(tmp, index=False)
        return path


def load_log(path: str | os.PathLike):
    """Read a trajectory record back as a pandas DataFrame."""
    import pandas as pd

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no trajectory log at {path}")
    return pd.read_parquet(path) if path.suffix == ".parquet" else pd.read_csv(path)
