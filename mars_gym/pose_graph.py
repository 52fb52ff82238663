"""Loop closure for a replay: a pose graph over the scan matcher's keyframes (docs/replay.md).

The scan matcher (``scan_matching``) holds the pose against the map fused so far, but a map that
drifted with it stays drifted: where a robot comes back to a place it mapped long before, nothing
pulls the two together. This back end does, as the graph SLAM of Karto and slam_toolbox and
Cartographer's global optimisation do (Grisetti et al. 2010, "A tutorial on graph-based SLAM"):

- **keyframes**: a scan each ``key_px`` driven or ``key_rad`` turned; each a node, at the matched pose;
- **submaps**: the scans of ``submap_nodes`` consecutive keyframes fused at the matched poses into
  a map of their own (``fusion.FusedMap``: the same kernel and settings as the replay's), and the
  likelihood field of its obstacles (a return scores ``exp(-d^2 / 2)``, d its distance in pixels
  to the nearest);
- **loop closures**: a keyframe's scan matched against the older submaps that passed near it: a
  branch-and-bound search (Olson 2009) over ``window_px`` and ``window_rad`` on the field, kept
  where its returns score ``min_score`` on average and no pose ``unique_px`` away scores
  ``ambiguity`` x as well, then the scan matcher's own fit on the submap's G (``matcher_fit``),
  whose covariance weighs the closure;
- **optimisation**: the sequential edges (the matched relative poses, weighted by the matcher's own
  sds) and the closures, by Gauss-Newton on SE(2) with a Cauchy loss on the closures; a closure
  the solution cannot explain (chi2 above ``gate``) is left out and the graph solved again. After
  every ``solve_every`` closures it is solved as the search goes, where more than ``solve_share``
  of them disagree with the estimate, so that the next keyframes are looked for where the graph
  puts them;
- every scan moves with the keyframe before it.

Opt-in (``replay(loop_closure=True)``): on generated logs it halves a drift of 20 px, and where the
matcher held the pose it adds up to 0.3 px (docs/replay.md).

The poses are in cells and radians (y down), as in ``replay``.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass

import cv2
import numpy as np
import scipy.sparse
import scipy.sparse.linalg
from scipy.spatial import cKDTree

from ._jit import njit
from .knowledge import OCCUPIED
from .scan_matching import match_scan

__all__ = ["LoopClosureConfig", "keyframes", "close_loops", "matcher_fit", "compose", "relative"]


@dataclass(frozen=True)
class LoopClosureConfig:
    """The back end's settings (cells and radians)."""

    key_px: float = 10.0
    key_rad: float = math.radians(20.0)
    submap_nodes: int = 15
    #: a submap closes with a keyframe no sooner than this many keyframes after its last
    gap_nodes: int = 30
    #: a keyframe tries the submaps with a keyframe within this of it (px)
    near_px: float = 60.0
    #: at most this many submaps (the nearest) per keyframe
    max_tries: int = 2
    #: closures are tried from every try_every-th keyframe
    try_every: int = 1
    window_px: float = 32.0
    window_rad: float = math.radians(4.0)
    min_score: float = 0.55
    #: a match is kept only where no pose ``unique_px`` or more from it scores ``ambiguity`` x as well
    unique_px: float = 3.0
    ambiguity: float = 0.9
    #: the sequential edges' sds: a fixed part and a share of the distance between the keyframes
    seq_px: float = 0.03
    seq_share: float = 0.005
    seq_rad: float = math.radians(0.02)
    #: a closure's sd is its fit's (``scan_matching.match_scan``'s covariance) widened by these
    loop_px: float = 0.05
    loop_rad: float = math.radians(0.03)
    cauchy: float = 3.0
    #: a closure whose chi2 at the solution is above this is left out, and the graph solved again
    gate: float = 11.3
    rounds: int = 3
    #: after this many new closures the graph is solved again, and the search goes on from its
    #: solution, if more than ``solve_share`` of them disagree with the estimate (chi2 above the gate)
    solve_every: int = 50
    solve_share: float = 0.1
    iterations: int = 10

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            integral = f.type in (int, "int")
            if isinstance(value, bool) or not isinstance(value, numbers.Integral if integral else numbers.Real) \
                    or not (math.isfinite(value) and value > 0):
                kind = "an integer >= 1" if integral else "a number > 0"
                raise ValueError(f"LoopClosureConfig.{f.name} must be {kind}, got {value!r}")
        for name, what in (("min_score", "a score"), ("ambiguity", "a share of the best score"),
                           ("solve_share", "a share of the new closures")):
            if getattr(self, name) > 1:
                raise ValueError(f"LoopClosureConfig.{name} is {what}, at most 1, got {getattr(self, name)!r}")


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a (+) b for poses (..., 3)."""
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    return np.stack([a[..., 0] + c * b[..., 0] - s * b[..., 1], a[..., 1] + s * b[..., 0] + c * b[..., 1],
                     a[..., 2] + b[..., 2]], axis=-1)


def relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """b seen from a: inv(a) (+) b, the heading wrapped."""
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    dth = np.arctan2(np.sin(b[..., 2] - a[..., 2]), np.cos(b[..., 2] - a[..., 2]))
    return np.stack([c * dx + s * dy, -s * dx + c * dy, dth], axis=-1)


def keyframes(poses: np.ndarray, key_px: float, key_rad: float) -> np.ndarray:
    """Indices of the scans that are keyframes: the first, then each ``key_px`` driven or ``key_rad``
    turned since the last one."""
    keys = [0]
    lx, ly, lth = poses[0]
    for i in range(1, poses.shape[0]):
        x, y, th = poses[i]
        if math.hypot(x - lx, y - ly) >= key_px or abs(math.atan2(math.sin(th - lth), math.cos(th - lth))) >= key_rad:
            keys.append(i)
            lx, ly, lth = x, y, th
    return np.asarray(keys, dtype=np.int64)


@njit
def _score(field, ox, oy, px, py, x, y, c, s):
    """The mean field value of the points (px, py) (robot frame) at pose (x, y, angle with cos c and
    sin s), the field's cell (0, 0) at (ox, oy): each point reads the cell it lies in."""
    h, w = field.shape
    total = 0.0
    for i in range(px.shape[0]):
        iu = int(math.floor(x + c * px[i] - s * py[i] - ox))
        iv = int(math.floor(y + s * px[i] + c * py[i] - oy))
        if 0 <= iu < w and 0 <= iv < h:
            total += field[iv, iu]
    return total / max(px.shape[0], 1)


@njit
def _bnb_search(field, bounds, ox, oy, px, py, x0, y0, th0, half_px, half_rad, step_rad, floor, first_only,
                ex, ey, exclude):
    """The best pose at 1 px and ``step_rad`` within the window around (x0, y0, th0) that scores
    above ``floor``, by depth-first branch and bound (Olson 2009; Hess et al. 2016, as Cartographer's
    loop closure): ``bounds[l - 1]`` is the field's max over the 2^l x 2^l cells from each cell on, so
    a block of 2^l x 2^l positions scores at most its corner's score there (``bounds`` start 2^L
    cells before the field on both axes, so that a corner outside the field still bounds). Positions within
    ``exclude`` of (ex, ey) are left out; ``first_only`` stops at the first pose above ``floor``
    (the ambiguity test asks only whether one exists). Returns the score (``floor`` where none is
    above it) and the pose."""
    top = bounds.shape[0]
    size = 1 << top
    bx0, by0 = ox - size, oy - size
    span = int(2.0 * half_px)  # positions 0 .. span from the window's corner
    nb = span // size + 1
    nth = int(round(half_rad / step_rad))
    nt = 2 * nth + 1
    cs = np.empty(nt)
    sn = np.empty(nt)
    for t in range(nt):
        th = th0 + (t - nth) * step_rad
        cs[t] = math.cos(th)
        sn[t] = math.sin(th)
    cx, cy = x0 - half_px, y0 - half_px
    m = nt * nb * nb
    cap = m + 4 * top + 4
    si = np.empty(cap, np.int64)
    sj = np.empty(cap, np.int64)
    st = np.empty(cap, np.int64)
    sl = np.empty(cap, np.int64)
    sb = np.empty(cap)
    ub = np.empty(m)
    c = 0
    for t in range(nt):
        for j in range(nb):
            for i in range(nb):
                ub[c] = _score(bounds[top - 1], bx0, by0, px, py, cx + i * size, cy + j * size, cs[t], sn[t])
                c += 1
    order = np.argsort(ub)  # ascending: the best block is pushed last, popped first
    n = 0
    for o in range(m):
        q = order[o]
        if ub[q] <= floor:
            continue
        t, rest = q // (nb * nb), q % (nb * nb)
        si[n], sj[n], st[n], sl[n], sb[n] = (rest % nb) * size, (rest // nb) * size, t, top, ub[q]
        n += 1
    best = floor
    bx, by, bth = x0, y0, th0
    ci = np.empty(4, np.int64)
    cj = np.empty(4, np.int64)
    cb = np.empty(4)
    while n > 0:
        n -= 1
        i, j, t, lev, b = si[n], sj[n], st[n], sl[n], sb[n]
        if b <= best:
            continue
        if lev == 0:
            x, y = cx + i, cy + j
            if math.hypot(x - ex, y - ey) < exclude:
                continue
            best = b
            bx, by, bth = x, y, th0 + (t - nth) * step_rad
            if first_only:
                break
            continue
        half = 1 << (lev - 1)
        k = 0
        for dj in range(2):
            for di in range(2):
                ii, jj = i + di * half, j + dj * half
                if ii > span or jj > span:
                    continue
                if lev == 1:
                    v = _score(field, ox, oy, px, py, cx + ii, cy + jj, cs[t], sn[t])
                else:
                    v = _score(bounds[lev - 2], bx0, by0, px, py, cx + ii, cy + jj, cs[t], sn[t])
                if v > best:
                    ci[k], cj[k], cb[k] = ii, jj, v
                    k += 1
        # the children in ascending order of their bound, so the best is popped next
        for a in range(1, k):
            for z in range(a, 0, -1):
                if cb[z] < cb[z - 1]:
                    ci[z], ci[z - 1] = ci[z - 1], ci[z]
                    cj[z], cj[z - 1] = cj[z - 1], cj[z]
                    cb[z], cb[z - 1] = cb[z - 1], cb[z]
        for a in range(k):
            si[n], sj[n], st[n], sl[n], sb[n] = ci[a], cj[a], t, lev - 1, cb[a]
            n += 1
    return best, bx, by, bth


class _Submap:
    """Some consecutive scans fused at their matched poses into a map of their own (``fusion.FusedMap``,
    cells offset by (ox, oy)), and the likelihood field of its obstacles for the search."""

    #: the search starts from blocks of 2^LEVELS x 2^LEVELS positions
    LEVELS = 4

    def __init__(self, poses, readings, returned, rel_angles, blur, margin, make_map):
        ends_x = poses[:, 0:1] + readings * np.cos(poses[:, 2:3] + rel_angles)
        ends_y = poses[:, 1:2] + readings * np.sin(poses[:, 2:3] + rel_angles)
        lo_x = math.floor(min(ends_x.min(), poses[:, 0].min()) - margin)
        lo_y = math.floor(min(ends_y.min(), poses[:, 1].min()) - margin)
        hi_x = math.ceil(max(ends_x.max(), poses[:, 0].max()) + margin)
        hi_y = math.ceil(max(ends_y.max(), poses[:, 1].max()) + margin)
        self.ox, self.oy = float(lo_x), float(lo_y)
        fused = make_map((hi_y - lo_y + 1, hi_x - lo_x + 1))
        for i in range(poses.shape[0]):
            fused.fuse(poses[i, 0] - self.ox, poses[i, 1] - self.oy, poses[i, 2], rel_angles, readings[i], returned[i],
                       *blur[i])
        self.grid = fused.grid
        walls = (self.grid != OCCUPIED).astype(np.uint8)
        self.walls = int(walls.size - np.count_nonzero(walls))
        d = cv2.distanceTransform(walls, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        self.field = np.exp(-0.5 * d * d).astype(np.float64)
        # the bounds for blocks of 2, 4, ... 2^LEVELS positions: the max over the block's cells from
        # each cell on (a dilation anchored at its corner), rounded up to float32 (half the memory)
        pad = 1 << self.LEVELS
        padded = np.zeros((self.field.shape[0] + pad, self.field.shape[1] + pad))
        padded[pad:, pad:] = self.field
        self.bounds = np.empty((self.LEVELS,) + padded.shape, np.float32)
        for lev in range(1, self.LEVELS + 1):
            k = 1 << lev
            b = cv2.dilate(padded, np.ones((k, k), np.uint8), anchor=(0, 0), borderType=cv2.BORDER_CONSTANT,
                           borderValue=0.0)
            b32 = b.astype(np.float32)
            self.bounds[lev - 1] = np.where(b32 < b, np.nextafter(b32, np.float32(np.inf)), b32)

    def match(self, px, py, readings, returned, rel_angles, pose, cfg: LoopClosureConfig, refine):
        """The best pose of the scan near ``pose`` and its score: branch and bound at 1 px and 0.5 deg
        on the likelihood field, unless ambiguous, then the scan matcher's own fit on the submap's G
        (``refine``: ``scan_matching.match_scan`` with its settings)."""
        x0, y0, th0 = pose
        step = math.radians(0.5)
        floor = np.nextafter(cfg.min_score, -np.inf)
        sc, bx, by, bth = _bnb_search(self.field, self.bounds, self.ox, self.oy, px, py, x0, y0, th0, cfg.window_px,
                                      cfg.window_rad, step, floor, False, 0.0, 0.0, 0.0)
        if sc < cfg.min_score:
            return sc, None, None
        # an ambiguous scan (a corridor, a row of shelves) scores as well somewhere else: no closure
        floor = np.nextafter(cfg.ambiguity * sc, -np.inf)
        other, _, _, _ = _bnb_search(self.field, self.bounds, self.ox, self.oy, px, py, x0, y0, th0, cfg.window_px,
                                     cfg.window_rad, step, floor, True, bx, by, cfg.unique_px)
        if other > floor:
            return 0.0, None, None
        fitted = refine(self.grid, bx - self.ox, by - self.oy, bth, readings, returned)
        if fitted is None:
            return 0.0, None, None
        return sc, np.array([fitted[0] + self.ox, fitted[1] + self.oy, fitted[2]]), fitted[3]


#: a return is scored this far beyond its range (px): an exact range ends on its wall's face, and
#: half a cell on it lies in the wall's cell from whichever side the beam came
_BEYOND_PX = 0.5


def matcher_fit(rel_angles: np.ndarray, pose, range_sd: float, range_share: float):
    """The scan matcher's own fit (``scan_matching.match_scan`` with the settings of ``pose``, an
    ``odometry.PoseConfig``) as a closure's last step: ``fit(grid, x, y, theta, readings,
    returned)`` gives the pose and the fit's covariance, or None where it found no fit. It starts
    again from where it ended (its returns near a boundary are chosen at the start) until the pose
    stays, at most three times."""
    beams = rel_angles.shape[0]
    weights, inlier = np.zeros(beams), np.zeros(beams, dtype=np.bool_)
    window_rad, step_rad = math.radians(pose.window_deg), math.radians(pose.step_deg)

    def fit(grid, x, y, th, readings, returned):
        matched = False
        fit_cov = np.eye(3)
        for _ in range(3):
            cov = np.diag([1.0, 1.0, math.radians(1.0) ** 2])  # the prior: a pixel and a degree
            nx, ny, nth, ok = match_scan(grid, grid, x, y, th, rel_angles, readings, returned, weights, inlier, cov,
                                         pose.window_px, window_rad, pose.step_px, step_rad, 20, pose.match_sigma_px,
                                         range_sd, range_share, 0.0, 0.0)
            if not ok:
                break
            moved = math.hypot(nx - x, ny - y) + 50.0 * abs(nth - th)
            x, y, th, matched, fit_cov = nx, ny, nth, True, cov.copy()
            if moved < 0.01:
                break
        return (x, y, th, fit_cov) if matched else None

    return fit


def _points(readings, returned, rel_angles, max_px):
    """The returns (out to ``max_px``) as points in the robot's frame, each ``_BEYOND_PX`` beyond its range."""
    got = returned & (readings < max_px)
    r, a = readings[got] + _BEYOND_PX, rel_angles[got]
    return r * np.cos(a), r * np.sin(a)


def _optimise(nodes: np.ndarray, edges_i, edges_j, z, info, robust, cfg: LoopClosureConfig) -> np.ndarray:
    """Gauss-Newton over the nodes (the first held fixed) on the edges' relative poses ``z`` with
    information ``info`` (m, 3, 3); ``robust`` marks the edges under the Cauchy loss."""
    x = nodes.copy()
    n = x.shape[0]
    m = edges_i.shape[0]
    zc, zs = np.cos(z[:, 2]), np.sin(z[:, 2])
    rz_t = np.stack([np.stack([zc, zs], -1), np.stack([-zs, zc], -1)], -2)  # R_z^T (m, 2, 2)
    # the Hessian's sparsity is the edges': its 3 x 3 blocks (i, i), (i, j), (j, i), (j, j) per edge,
    # then the first node's prior, which holds the frame
    r3, c3 = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")

    def block_index(p, q):
        return (3 * p[:, None, None] + r3).ravel(), (3 * q[:, None, None] + c3).ravel()

    pairs = [block_index(edges_i, edges_i), block_index(edges_i, edges_j), block_index(edges_j, edges_i),
             block_index(edges_j, edges_j)]
    rows = np.concatenate([r for r, _ in pairs] + [np.arange(3)])
    cols = np.concatenate([c for _, c in pairs] + [np.arange(3)])
    for _ in range(cfg.iterations):
        xi, xj = x[edges_i], x[edges_j]
        ci, si = np.cos(xi[:, 2]), np.sin(xi[:, 2])
        ri_t = np.stack([np.stack([ci, si], -1), np.stack([-si, ci], -1)], -2)
        dri_t = np.stack([np.stack([-si, ci], -1), np.stack([-ci, -si], -1)], -2)
        dt = (xj[:, :2] - xi[:, :2])[..., None]
        e = np.empty((m, 3))
        e[:, :2] = (rz_t @ (ri_t @ dt - z[:, :2, None]))[..., 0]
        e[:, 2] = np.arctan2(np.sin(xj[:, 2] - xi[:, 2] - z[:, 2]), np.cos(xj[:, 2] - xi[:, 2] - z[:, 2]))
        a = np.zeros((m, 3, 3))
        b = np.zeros((m, 3, 3))
        a[:, :2, :2] = -(rz_t @ ri_t)
        a[:, :2, 2] = (rz_t @ (dri_t @ dt))[..., 0]
        a[:, 2, 2] = -1.0
        b[:, :2, :2] = rz_t @ ri_t
        b[:, 2, 2] = 1.0
        w = info.copy()
        chi2 = np.einsum("mi,mij,mj->m", e, info, e)
        w[robust] /= (1.0 + chi2[robust] / cfg.cauchy ** 2)[:, None, None]
        h_ij = np.einsum("mki,mkl,mlj->mij", a, w, b)
        vals = np.concatenate([np.einsum("mki,mkl,mlj->mij", a, w, a).ravel(), h_ij.ravel(),
                               h_ij.transpose(0, 2, 1).ravel(), np.einsum("mki,mkl,mlj->mij", b, w, b).ravel(),
                               np.full(3, 1e9)])
        gi = np.einsum("mki,mkl,ml->mi", a, w, e)
        gj = np.einsum("mki,mkl,ml->mi", b, w, e)
        h = scipy.sparse.coo_matrix((vals, (rows, cols)), shape=(3 * n, 3 * n)).tocsc()
        g = np.zeros(3 * n)
        np.add.at(g, (3 * edges_i[:, None] + np.arange(3)).ravel(), gi.ravel())
        np.add.at(g, (3 * edges_j[:, None] + np.arange(3)).ravel(), gj.ravel())
        # H is symmetric positive definite: a symmetric ordering without pivoting keeps its factor
        # sparse (a long log's graph of 1,239 keyframes: 0.02 s against SuperLU's default 0.36 s)
        lu = scipy.sparse.linalg.splu(h, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                      options={"SymmetricMode": True})
        dx = lu.solve(-g).reshape(n, 3)
        x += dx
        if np.abs(dx).max() < 1e-3:
            break
    return x


def close_loops(poses: np.ndarray, readings: np.ndarray, returned: np.ndarray, rel_angles: np.ndarray,
                blur: np.ndarray, sds: np.ndarray, map_px: float, make_map, refine,
                cfg: LoopClosureConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The matched poses (n, 3) corrected by loop closure, and the closures kept: one row each of
    the submap's first keyframe's scan, the keyframe's scan, the relative pose measured (x, y,
    theta) and its score. ``readings`` (n, beams) in px, ``returned`` where a beam returned,
    ``blur`` each scan's pose and heading sds for the fusion, ``sds`` the front end's own (the
    sequential edges' weights); ``make_map(shape)`` a
    ``fusion.FusedMap`` with the sensor's settings, ``refine(grid, x, y, theta, readings, returned)``
    the scan matcher's fit on a submap's G (None where it finds no fit)."""
    cfg = LoopClosureConfig() if cfg is None else cfg
    keys = keyframes(poses, cfg.key_px, cfg.key_rad)
    nodes = poses[keys]
    n = keys.shape[0]
    scans = [_points(readings[k], returned[k], rel_angles, map_px) for k in keys]
    # the submaps: the scans from one keyframe in submap_nodes to the next, in the matched frame
    submaps, members = [], []
    for first in range(0, n, cfg.submap_nodes):
        idx = np.arange(first, min(first + cfg.submap_nodes, n))
        a, b = keys[idx[0]], (keys[idx[-1] + 1] if idx[-1] + 1 < n else poses.shape[0])
        clipped = np.minimum(readings[a:b], map_px)
        sub = _Submap(poses[a:b], clipped, returned[a:b] & (readings[a:b] < map_px), rel_angles, blur[a:b],
                      cfg.window_px + 4.0, make_map)
        submaps.append(sub if sub.walls >= 20 else None)
        members.append(idx)
    last_member = np.array([idx[-1] for idx in members], dtype=np.int64)
    usable = np.array([sub is not None for sub in submaps], dtype=bool)
    seq_z = relative(nodes[:-1], nodes[1:])
    seq_info = np.zeros((max(n - 1, 0), 3, 3))
    for e, d in enumerate(seq_z):
        # the front end's own sd at the later keyframe (its fit's, or the odometry's where it had none)
        pose_sd, angle_sd = sds[keys[e + 1]]
        sd = math.hypot(cfg.seq_px + cfg.seq_share * math.hypot(d[0], d[1]), pose_sd)
        sd_rad = math.hypot(cfg.seq_rad, angle_sd)
        seq_info[e] = np.diag([1 / sd ** 2, 1 / sd ** 2, 1 / sd_rad ** 2])
    loop_i, loop_j, loop_z, loop_info, rows = [], [], [], [], []
    # the graph's estimate as the search goes: the front end's increments from the last keyframe
    # solved, so that once a closure has pulled the graph back, the next keyframes are looked for
    # where they now are (a drift wider than the window closes step by step)
    estimate = nodes.copy()
    solved_at = 0
    tree, tree_size = None, 0
    for i in range(n):
        if i > 0:
            estimate[i] = compose(estimate[i - 1], seq_z[i - 1])
        px, py = scans[i]
        if px.shape[0] < 20 or i % cfg.try_every or i < cfg.gap_nodes:
            continue
        if tree is None or i - tree_size >= cfg.submap_nodes:
            tree_size = i
            tree = cKDTree(estimate[:i, :2])
        # the older submaps with a keyframe near this one, nearest first, at most max_tries
        js = np.asarray(tree.query_ball_point(estimate[i, :2], cfg.near_px), dtype=np.int64)
        their_submap = js // cfg.submap_nodes
        ok = (last_member[their_submap] + cfg.gap_nodes <= i) & usable[their_submap]
        js, their_submap = js[ok], their_submap[ok]
        d = np.hypot(estimate[js, 0] - estimate[i, 0], estimate[js, 1] - estimate[i, 1])
        by_submap = np.lexsort((d, their_submap))  # each submap's nearest keyframe first
        first = np.ones(by_submap.shape[0], dtype=bool)
        first[1:] = their_submap[by_submap][1:] != their_submap[by_submap][:-1]
        nearest = by_submap[first]
        for s_idx in their_submap[nearest][np.argsort(d[nearest], kind="stable")][:cfg.max_tries]:
            anchor = members[s_idx][0]
            k = keys[i]
            # where the estimate puts this keyframe, in the submap's own frame (the front end's then)
            predicted = compose(nodes[anchor], relative(estimate[anchor], estimate[i]))
            score, matched, fit_cov = submaps[s_idx].match(px, py, readings[k], returned[k], rel_angles, predicted,
                                                           cfg, refine)
            if matched is None:
                continue
            loop_i.append(anchor)
            loop_j.append(i)
            loop_z.append(relative(nodes[anchor], matched))
            # the fit's own covariance (the scan matcher's, as the sequential edges' is), widened by the
            # floor, turned from the map's frame into the anchor's
            c = fit_cov + np.diag([cfg.loop_px ** 2, cfg.loop_px ** 2, cfg.loop_rad ** 2])
            ca, sa = math.cos(nodes[anchor, 2]), math.sin(nodes[anchor, 2])
            rot = np.array([[ca, sa, 0.0], [-sa, ca, 0.0], [0.0, 0.0, 1.0]])
            loop_info.append(np.linalg.inv(rot @ c @ rot.T))
            rows.append((keys[anchor], keys[i], *loop_z[-1], score))
        if len(rows) - solved_at >= cfg.solve_every:
            new = slice(solved_at, len(rows))
            solved_at = len(rows)
            li, lj = np.asarray(loop_i[new]), np.asarray(loop_j[new])
            e = relative(compose(estimate[li], np.asarray(loop_z[new])), estimate[lj])
            chi2 = np.einsum("mi,mij,mj->m", e, np.asarray(loop_info[new]), e)
            if np.mean(chi2 > cfg.gate) <= cfg.solve_share:
                continue  # the estimate already explains them: a solve would hardly move it
            m = i + 1
            sel = np.asarray(loop_j) < m
            solution, _ = _solve_gated(estimate[:m], seq_z[:m - 1], seq_info[:m - 1], np.asarray(loop_i)[sel],
                                       np.asarray(loop_j)[sel], np.asarray(loop_z)[sel], np.asarray(loop_info)[sel],
                                       cfg)
            estimate[:m] = solution
            tree = None
    closures = np.asarray(rows, dtype=np.float64).reshape(-1, 6)
    if closures.shape[0] == 0:
        return poses.copy(), closures
    optimised, keep = _solve_gated(estimate, seq_z, seq_info, np.asarray(loop_i), np.asarray(loop_j),
                                   np.asarray(loop_z), np.asarray(loop_info), cfg)
    if not keep.any():
        return poses.copy(), closures[:0]
    closures = closures[keep]
    # every scan moves with the keyframe at or before it
    owner = np.searchsorted(keys, np.arange(poses.shape[0]), side="right") - 1
    out = compose(optimised[owner], relative(nodes[owner], poses))
    out[:, 2] = np.arctan2(np.sin(out[:, 2]), np.cos(out[:, 2]))
    return out, closures


def _solve_gated(start, seq_z, seq_info, loop_i, loop_j, loop_z, loop_info, cfg: LoopClosureConfig):
    """The graph of ``start``'s nodes (the sequential edges between neighbours, the closures) solved
    from ``start``; then the closures the solution cannot explain (chi2 above the gate) are left
    out and it is solved again, at most ``cfg.rounds`` times. Returns the nodes and which closures
    were kept."""
    n = start.shape[0]
    seq_i, seq_j = np.arange(n - 1), np.arange(1, n)
    keep = np.ones(loop_i.shape[0], dtype=bool)
    solution = start
    for _ in range(cfg.rounds):
        if not keep.any():
            return start.copy(), keep
        ei = np.concatenate([seq_i, loop_i[keep]])
        ej = np.concatenate([seq_j, loop_j[keep]])
        z = np.concatenate([seq_z, loop_z[keep]])
        info = np.concatenate([seq_info, loop_info[keep]])
        robust = np.arange(ei.shape[0]) >= n - 1
        solution = _optimise(start, ei, ej, z, info, robust, cfg)
        e = relative(compose(solution[loop_i], loop_z), solution[loop_j])
        chi2 = np.einsum("mi,mij,mj->m", e, loop_info, e)
        fits = chi2 <= cfg.gate
        if np.array_equal(fits & keep, keep):
            break
        keep &= fits
    return solution, keep
