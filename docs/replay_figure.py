"""Draws docs/replay_map1.png: a simulated map1 run (MSP, seed 0, a UTM-30LX, the heading from a
gyro: ``odometry_gyro``), written as a CARMEN log and replayed dead-reckoned and matched, beside
the truth (its path in green, the replay's in blue; RMS against the log's TRUEPOS).

    python docs/replay_figure.py [--scans 10000] [--out docs/replay_map1.png]
"""

import argparse
import tempfile
from pathlib import Path

import cv2
import numpy as np

from mars_gym.explorer import Explorer
from mars_gym.knowledge import FREE, OCCUPIED
from mars_gym.recording import RunRecorder, read_carmen, write_carmen
from mars_gym.replay import replay

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--scans", type=int, default=10000)
parser.add_argument("--out", default="docs/replay_map1.png")
args = parser.parse_args()
ex = Explorer("map1", "map1", sensor="utm30lx", pose="odometry_gyro")
rr = RunRecorder()
ex.pose_hook = (1, rr)
ex.reset(np.random.default_rng(0))
ex.run(lambda e: int(e.markers().ids[np.argmin(e.markers().distance)]), max_poses=args.scans)
rec = read_carmen(write_carmen(rr.recording(), Path(tempfile.mkdtemp()) / "run.log"))
cs = ex.cell_size
h, w = ex.world.shape
panels = []
truth_img = np.where(ex.world.free, 255, 60).astype(np.uint8)


def to_px(xy):
    """The log's metres (y up) as the simulator's pixels."""
    return np.stack([xy[:, 0] / cs, h - xy[:, 1] / cs], 1)


for name, matcher in (("truth", None), ("dead reckoning", "none"), ("matched", "matched")):
    if matcher is None:
        img = cv2.cvtColor(truth_img, cv2.COLOR_GRAY2BGR)
        path = None
    else:
        r = replay(rec, resolution=cs, matcher=matcher, sensor="utm30lx", pose="matched_gyro")
        g = np.full((h, w), 150, np.uint8)
        ys, xs = np.mgrid[0:r.grid.shape[0], 0:r.grid.shape[1]]
        wx = np.rint(r.origin[0] / cs + xs).astype(int)
        wy = np.rint(h - (r.origin[1] / cs + r.grid.shape[0] - ys)).astype(int)
        ok = (0 <= wx) & (wx < w) & (0 <= wy) & (wy < h)
        g[wy[ok], wx[ok]] = np.where(r.grid[ok] == FREE, 255, np.where(r.grid[ok] == OCCUPIED, 0, 150))
        img = cv2.cvtColor(g, cv2.COLOR_GRAY2BGR)
        path = to_px(r.poses)
        e = np.hypot(*(r.poses[:, :2] - rec.truth[:, :2]).T) / cs
        name += f": {np.sqrt(np.mean(e ** 2)):.2f} px RMS"
    cv2.polylines(img, [to_px(rec.truth).astype(np.int32)], False, (0, 160, 0), 2)
    if path is not None:
        cv2.polylines(img, [path.astype(np.int32)], False, (200, 60, 0), 2)
    crop = img[:, : int(w * 0.52)].copy()
    cv2.putText(crop, name, (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 1.2, (0, 0, 200), 3)
    panels.append(crop)
out = np.hstack([cv2.resize(p, (p.shape[1] // 2, p.shape[0] // 2), interpolation=cv2.INTER_AREA) for p in panels])
cv2.imwrite(args.out, out, [cv2.IMWRITE_PNG_COMPRESSION, 9])
print(f"wrote {args.out}")
