"""Observation builders: what a marker selector sees (in the manner of HighwayEnv's
``KinematicObservation``: fixed rows, a presence flag, features scaled to [-1, 1]).

Kept apart from the env so that variants can be swapped in by one keyword (``observation=``):

- ``"v2"`` (``MarkerObservation``, the default): features in the robot's units, poses and sensor
  ranges, never fractions of the map, so that what is learned on one map size and preset carries
  to another (design §14). Slots hold the K markers the robot reaches soonest.
- ``"v1"`` (``MarkerListObservation``): the first build's features (x and y divided by the map
  diagonal); kept because the shipped model was trained on it.
- ``"none"`` (``NoObservation``): a constant, for agents that never read the observation
  (the scripted rules read ``marker_view()``); they then pay nothing for building one.

``CriticTruth`` is not an observation of the robot's: it summarises the truth's unexplored free
space for a critic that trains beside the actor (``MarsExploreEnv(critic_truth=True)`` adds it as
the key ``"truth"``; the actor never reads it, so a trained policy decides without it).
"""

from __future__ import annotations

import functools
import math
import time

import numpy as np
from gymnasium import spaces

from ._jit import njit
from .knowledge import UNKNOWN
from .markers import cluster_labels
from .selection import soonest_first

__all__ = ["OBSERVATIONS", "make_observation", "feature_names", "ObservationType", "Slots", "MarkerObservation",
           "MarkerListObservation", "NoObservation", "V2_FEATURES", "V2_EXTRAS", "V2_ROBOT", "BASE_FEATURES",
           "EXTRA_FEATURES", "ROBOT_FEATURES", "CriticTruth", "TRUTH_FEATURES", "TRUTH_KEY"]

OBSERVATIONS = ("v2", "v1", "none")

# --- v1 (the shipped model's) -------------------------------------------------------------------
BASE_FEATURES = ("presence", "x_robot", "y_robot", "distance", "distance_local", "age", "free_access")
EXTRA_FEATURES = ("unknown_around", "path_distance")
ROBOT_FEATURES = ("x", "y", "cos_theta", "sin_theta", "known", "markers_alive", "budget_used")
AGE_SCALE_TURNS = 20  # age is divided by the poses of this many full turns in place


class ObservationType:
    """What a marker selector sees (HighwayEnv's ``ObservationType``): its space, the order in
    which markers fill the K slots, and the observation of one step."""

    name = ""
    features: tuple[str, ...] = ()

    def __init__(self, max_markers: int, extra: tuple[str, ...] = ()):
        self.max_markers = int(max_markers)

    def space(self) -> spaces.Dict:
        raise NotImplementedError

    def slot_order(self, view) -> np.ndarray:
        """Indices into ``view`` (a ``MarkerView``) of the markers in the slots, slot by slot: the
        K reached soonest (driving plus ``TURN_WEIGHT`` x turning poses), ties by id."""
        return soonest_first(view)[: self.max_markers]

    def observe(self, explorer, max_episode_poses: int, slots: Slots | None = None) -> dict[str, np.ndarray]:
        """The observation now; ``slots`` is the step's slot order (made here when not given)."""
        raise NotImplementedError


class Slots:
    """The markers of one step's slots: the env makes one per step and hands it to the observer
    and the action type, so the order is computed once (on first use: the scripted agents' envs
    never ask for it)."""

    def __init__(self, explorer, observer: ObservationType):
        self._explorer = explorer
        self._observer = observer

    @functools.cached_property
    def view(self):
        """The ``MarkerView`` the order indexes."""
        return self._explorer.markers()

    @functools.cached_property
    def order(self) -> np.ndarray:
        """Indices into ``view``, slot by slot."""
        return self._observer.slot_order(self.view)

    @functools.cached_property
    def ids(self) -> np.ndarray:
        """Marker ids, slot by slot (read-only)."""
        ids = self.view.ids[self.order]
        ids.setflags(write=False)
        return ids


class MarkerListObservation(ObservationType):
    """Observation ``"v1"``: the K nearest markers (ties by id) as rows of features, a mask and
    robot state; positions divided by the map diagonal.

    The rows always hold ``BASE_FEATURES``; ``extra`` adds any of ``EXTRA_FEATURES``:
    ``unknown_around``, the unknown share of G in a square of side 2 gamma around the marker (how
    much a visit may reveal), and ``path_distance``, the robot's path length to it over the cells
    A* may use (divided by the diagonal; 1 when unreachable), which costs a distance field per step.
    """

    name = "v1"

    def __init__(self, max_markers: int, extra: tuple[str, ...] = ()):
        unknown = sorted(set(extra) - set(EXTRA_FEATURES))
        if unknown:
            raise ValueError(f"unknown marker feature(s) {unknown}; known extras: {list(EXTRA_FEATURES)}")
        super().__init__(max_markers)
        self.extra = tuple(f for f in EXTRA_FEATURES if f in extra)
        self.features = BASE_FEATURES + self.extra
        self.n_features = len(self.features)

    def space(self) -> spaces.Dict:
        k, f = self.max_markers, self.n_features
        return spaces.Dict({
            "markers": spaces.Box(-1.0, 1.0, shape=(k * f,), dtype=np.float32),
            "mask": spaces.Box(0.0, 1.0, shape=(k,), dtype=np.float32),
            "robot": spaces.Box(-1.0, 1.0, shape=(len(ROBOT_FEATURES),), dtype=np.float32),
        })

    def slot_order(self, view) -> np.ndarray:
        """The K nearest markers, ties by id."""
        return np.lexsort((view.ids, view.distance))[: self.max_markers]

    def observe(self, explorer, max_episode_poses: int, slots: Slots | None = None) -> dict[str, np.ndarray]:
        slots = slots or Slots(explorer, self)
        k = self.max_markers
        cfg = explorer.config
        view, order = slots.view, slots.order
        x, y, theta = explorer.pose
        h, w = explorer.world.shape
        diag = math.hypot(h, w)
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
    return _window_min(field, xs, ys, int(math.ceil(cfg.reach_px)), math.hypot(*field.shape))


# --- v2: the robot's units ------------------------------------------------------------------------
V2_FEATURES = ("presence", "drive", "turn", "cos_bearing", "sin_bearing", "free_access", "unknown_near",
               "markers_near", "cluster_size", "age", "angle_to_previous")
V2_EXTRAS = ("path_distance",)
V2_ROBOT = ("cos_theta", "sin_theta", "observable_known", "markers_alive", "budget_used", "half_turn")
DRIVE_RANGES = 8.0  # drive and path distance: sensor ranges, divided by this (clipped at 1)
AGE_RANGES = 40.0  # age: poses per sensor range driven, divided by this (clipped at 1)
NEAR_SCALE = 16.0  # markers within mS of a marker, divided by this (clipped at 1)
CLUSTER_SCALE = 32.0  # markers in a marker's cluster, divided by this (clipped at 1)
CLUSTER_LINK_GAMMAS = 1.5  # two markers closer than this many gamma belong to one cluster
UNKNOWN_BLOCKS = 3  # unknown_near counts the blocks (of side ~mS/3) within this many of the marker's
PATH_REUSE_PX = 2.0  # the path distance field is reused while the robot has moved less than this


@njit
def _unknown_near(blocks, block_size, height, width, xs, ys, reach):
    """Share of unknown cells in the blocks within ``reach`` blocks of each point's block (edge
    blocks hold fewer cells: the share is of the cells the window really covers)."""
    bh, bw = blocks.shape
    out = np.empty(xs.shape[0])
    for i in range(xs.shape[0]):
        bx = int(xs[i]) // block_size
        by = int(ys[i]) // block_size
        y0, y1 = max(0, by - reach), min(bh, by + reach + 1)
        x0, x1 = max(0, bx - reach), min(bw, bx + reach + 1)
        unknown = 0
        for yy in range(y0, y1):
            for xx in range(x0, x1):
                unknown += blocks[yy, xx]
        cells = (min(height, y1 * block_size) - y0 * block_size) * (min(width, x1 * block_size) - x0 * block_size)
        out[i] = unknown / max(1, cells)
    return out


@njit
def _near_counts(xs, ys, all_x, all_y, radius):
    """How many other markers lie within ``radius`` of each of the points (a marker itself excluded)."""
    r2 = radius * radius
    out = np.zeros(xs.shape[0])
    for i in range(xs.shape[0]):
        c = 0
        for j in range(all_x.shape[0]):
            dx = all_x[j] - xs[i]
            dy = all_y[j] - ys[i]
            if dx * dx + dy * dy <= r2:
                c += 1
        out[i] = c - 1
    return out


class MarkerObservation(ObservationType):
    """Observation ``"v2"``: the K markers with the lowest time to reach (driving plus
    ``TURN_WEIGHT`` x turning poses, ties by id) as rows of features in the robot's units, a mask,
    and robot state. Every value lies in [-1, 1]; empty slots are all zero. T below is the poses
    to drive one sensor range at top speed (mS / speed), the time unit that makes presets alike.

    Per marker (``V2_FEATURES``, then the extras asked for):

    | feature | what | unit and scale |
    |---|---|---|
    | presence | 1 for a marker | - |
    | drive | straight-line driving time | T / 8 (distance / mS / 8), clipped at 1 |
    | turn | poses to turn in place to face it | T, clipped at 1 |
    | cos_bearing, sin_bearing | its bearing from the heading | - |
    | free_access | 1 with free access (design §6), else 0 | - |
    | unknown_near | share of unknown cells around it | blocks of side mS/3 within 3 blocks: a square of ~2.3 mS |
    | markers_near | other markers within mS of it | count / 16, clipped at 1 |
    | cluster_size | markers chained to it by links under 1.5 gamma | count / 32, clipped at 1 |
    | age | poses since it was placed | T / 40, clipped at 1 |
    | angle_to_previous | angle at the robot between it and the previous target | / pi; -1 with no previous target |
    | path_distance (extra) | path over A*'s passable cells of G | T / 8; 1 if unreachable or beyond 8 mS |

    Robot (``V2_ROBOT``): cos and sin of the heading; the known share of the observable free
    space (the completeness of design §9), markers alive / K and the episode's pose budget used, each
    scaled to [-1, 1]; the poses of a half turn in place in T (clipped at 1), which tells presets
    apart by how dear turning is.

    ``path_distance`` costs a search bounded at 8 mS that stops once the slots' markers are settled
    (``planning.PathSearch``), kept and resumed while the robot has moved less than
    ``PATH_REUSE_PX``; the rest costs well under 1 ms per decision on map3
    (``python -m mars_gym.simulator_speed --decisions``).
    """

    name = "v2"

    def __init__(self, max_markers: int, extra: tuple[str, ...] = ()):
        unknown = sorted(set(extra) - set(V2_EXTRAS))
        if unknown:
            raise ValueError(f"unknown marker feature(s) {unknown} for observation 'v2'; known extras: "
                             f"{list(V2_EXTRAS)}")
        super().__init__(max_markers)
        self.extra = tuple(f for f in V2_EXTRAS if f in extra)
        self.features = V2_FEATURES + self.extra
        self.n_features = len(self.features)
        self.column = {name: i for i, name in enumerate(self.features)}
        self._field = None  # (x, y, PathSearch, grid) of the last path distance search

    def space(self) -> spaces.Dict:
        k, f = self.max_markers, self.n_features
        return spaces.Dict({
            "markers": spaces.Box(-1.0, 1.0, shape=(k * f,), dtype=np.float32),
            "mask": spaces.Box(0.0, 1.0, shape=(k,), dtype=np.float32),
            "robot": spaces.Box(-1.0, 1.0, shape=(len(V2_ROBOT),), dtype=np.float32),
        })

    def observe(self, explorer, max_episode_poses: int, slots: Slots | None = None,
                timings: dict | None = None) -> dict[str, np.ndarray]:
        """The observation now; ``timings``, when given, accumulates seconds per feature (the bench)."""
        clock = _Clock(timings)
        slots = slots or Slots(explorer, self)
        k = self.max_markers
        cfg = explorer.config
        view, order = slots.view, slots.order
        n_all = len(view)
        col = self.column
        clock.lap("slots")
        n = order.shape[0]
        rows = np.zeros((k, self.n_features), dtype=np.float64)
        range_poses = cfg.max_range / cfg.speed_px  # T
        if n:
            xs, ys = view.x[order], view.y[order]
            previous = explorer.previous_target_xy
            x, y = explorer.position
            to_prev = 0.0 if previous is None else math.atan2(previous[1] - y, previous[0] - x)
            free = view.free_access_of(order)
            clock.lap("free_access")
            h, w = explorer.grid.shape
            labels = cluster_labels(view.x, view.y, CLUSTER_LINK_GAMMAS * cfg.gamma_px)
            _slot_rows(rows, order, view.distance, view.turn_poses, view.bearing, view.age, free, xs, ys,
                       view.x, view.y, labels, explorer.unknown_blocks, explorer.block_size, h, w,
                       cfg.max_range, range_poses, previous is not None, x, y, to_prev)
            clock.lap("the rest of the rows")
            if "path_distance" in self.extra:
                rows[:n, col["path_distance"]] = self._path_distance(explorer, xs, ys) / cfg.max_range / DRIVE_RANGES
                clock.lap("path_distance")
        mask = np.zeros(k, dtype=np.float32)
        mask[:n] = 1.0
        theta = explorer.pose[2]
        robot = np.array([
            math.cos(theta),
            math.sin(theta),
            2.0 * explorer.completeness / 100.0 - 1.0,  # the kernel's counters, not metrics()' dict
            2.0 * min(1.0, n_all / k) - 1.0,
            2.0 * min(1.0, explorer.poses / max_episode_poses) - 1.0,
            min(1.0, math.pi / cfg.turn_rate / range_poses),
        ])
        clock.lap("robot")
        return {
            "markers": np.clip(rows.ravel(), -1.0, 1.0).astype(np.float32),
            "mask": mask,
            "robot": np.clip(robot, -1.0, 1.0).astype(np.float32),
        }

    def _path_distance(self, explorer, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Path length (px) to each point, the bound (8 mS) where unreachable or farther. The search
        (``planning.PathSearch``) is kept and goes on while the robot has moved less than
        PATH_REUSE_PX (G may have grown meanwhile: a slightly stale field, for a thousandfold less
        work); it stops once the points asked for are settled."""
        from .planning import PathSearch

        cfg = explorer.config
        x, y = explorer.position
        cached = self._field
        moved = math.inf if cached is None else math.hypot(cached[0] - x, cached[1] - y)
        if cached is None or cached[3] is not explorer.grid or moved >= PATH_REUSE_PX:
            search = PathSearch(explorer.grid, explorer.d2, x, y, cfg.radius, DRIVE_RANGES * cfg.max_range)
            self._field = cached = (x, y, search, explorer.grid)
        return cached[2].distances(xs, ys, int(math.ceil(cfg.reach_px)))


@njit
def _slot_rows(rows, order, distance, turn_poses, bearing, age, free, xs, ys, all_x, all_y, labels, blocks,
               block_size, height, width, max_range, range_poses, has_previous, x, y, to_previous):
    """The first ``len(order)`` rows of ``V2_FEATURES`` (their columns 0-10) in one pass: the
    arithmetic of each feature as ``MarkerObservation`` documents it, in the order numpy would do
    it, so that every value is the same to the bit (a dozen small numpy calls cost more than the
    features). ``xs``, ``ys`` are the slots' marker centres, ``all_x``, ``all_y`` and ``labels``
    every marker's."""
    n = order.shape[0]
    unknown = _unknown_near(blocks, block_size, height, width, xs, ys, UNKNOWN_BLOCKS)
    near = _near_counts(xs, ys, all_x, all_y, max_range)
    sizes = np.zeros(all_x.shape[0], dtype=np.int64)
    for j in range(labels.shape[0]):
        sizes[labels[j]] += 1
    for i in range(n):
        o = order[i]
        b = bearing[o]
        rows[i, 0] = 1.0
        rows[i, 1] = distance[o] / max_range / DRIVE_RANGES
        rows[i, 2] = turn_poses[o] / range_poses
        rows[i, 3] = math.cos(b)
        rows[i, 4] = math.sin(b)
        rows[i, 5] = 1.0 if free[i] else 0.0
        rows[i, 6] = unknown[i]
        rows[i, 7] = near[i] / NEAR_SCALE
        rows[i, 8] = sizes[labels[o]] / CLUSTER_SCALE
        rows[i, 9] = age[o] / range_poses / AGE_RANGES
        if has_previous:
            diff = math.atan2(ys[i] - y, xs[i] - x) - to_previous
            rows[i, 10] = abs(math.atan2(math.sin(diff), math.cos(diff))) / math.pi
        else:
            rows[i, 10] = -1.0


@njit
def _window_min(field, xs, ys, reach, bound, x0=0, y0=0):
    """A marker borders unknown space: the nearest passable cell within the reach radius stands
    for it (its distance plus the reach), capped at ``bound``. ``field`` covers the map from cell
    (x0, y0) on; cells outside it are unreached."""
    h, w = field.shape
    out = np.empty(xs.shape[0])
    for i in range(xs.shape[0]):
        mx = int(xs[i]) - x0
        my = int(ys[i]) - y0
        best = np.inf
        for yy in range(max(0, my - reach), min(h, my + reach + 1)):
            for xx in range(max(0, mx - reach), min(w, mx + reach + 1)):
                if field[yy, xx] < best:
                    best = field[yy, xx]
        out[i] = min(bound, best + reach)
    return out


class _Clock:
    """Accumulates the seconds between laps under their names (nothing when ``timings`` is None)."""

    def __init__(self, timings: dict | None):
        self.timings = timings
        self.t = time.perf_counter() if timings is not None else 0.0

    def lap(self, name: str) -> None:
        if self.timings is not None:
            now = time.perf_counter()
            self.timings[name] = self.timings.get(name, 0.0) + now - self.t
            self.t = now


class NoObservation(ObservationType):
    """Observation ``"none"``: one constant zero, for agents that never read it. Slot actions
    still work: the slots hold the markers in ``"v2"``'s order, computed when a slot is asked for."""

    name = "none"

    def __init__(self, max_markers: int, extra: tuple[str, ...] = ()):
        if extra:
            raise ValueError(f"observation 'none' takes no marker features, got {list(extra)}")
        super().__init__(max_markers)
        self._zero = np.zeros(1, dtype=np.float32)

    def space(self) -> spaces.Dict:
        # [0, 1], not [0, 0]: Gymnasium warns of a Box whose bounds are equal
        return spaces.Dict({"none": spaces.Box(0.0, 1.0, shape=(1,), dtype=np.float32)})

    def observe(self, explorer, max_episode_poses: int, slots: Slots | None = None) -> dict[str, np.ndarray]:
        return {"none": self._zero.copy()}


#: the observation key of ``CriticTruth``'s values
TRUTH_KEY = "truth"
#: octants of the bearing from the heading (counter-clockwise), near (within TRUTH_NEAR_RANGES mS) and far
TRUTH_FEATURES = (("unknown_area",) + tuple(f"near_{k}" for k in range(8)) + tuple(f"far_{k}" for k in range(8))
                  + ("mean_distance", "nearest_distance"))
TRUTH_NEAR_RANGES = 4.0
#: areas are counted in mS^2 and scaled by log1p(area) / log1p(cap): the caps of the whole and of a part
TRUTH_AREA_CAP, TRUTH_NEAR_AREA_CAP = 256.0, 64.0


class CriticTruth:
    """What the actor cannot see, for the critic alone while training: where the observable free
    space that is still unknown lies (the truth's, design §9's denominator), around the robot.

    A marker list tells the actor where to look next but not how much is left behind the markers,
    which is what the return depends on; a critic given the truth predicts it better, and its
    advantages are less noisy (the ground-truth critic of marmotlab's large-scale exploration,
    Cao et al. 2023). ``TRUTH_FEATURES``, each in [-1, 1], areas in mS^2 on a log scale:

    - ``unknown_area``: all of it;
    - ``near_k`` / ``far_k``: the part within / beyond 4 mS in octant k of the bearing from the
      heading (k = 0 straight ahead, counter-clockwise);
    - ``mean_distance`` and ``nearest_distance`` of it, in 8 mS (as v2's ``drive``), clipped.

    The cells are sampled on a lattice of half a block (block = mS / 3), fixed per episode by
    ``reset``, so a decision costs microseconds. All -1 when nothing is left.
    """

    def __init__(self):
        self.stride = 1
        self.samples_x = np.zeros(0, dtype=np.int64)
        self.samples_y = np.zeros(0, dtype=np.int64)

    @staticmethod
    def space() -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(len(TRUTH_FEATURES),), dtype=np.float32)

    def reset(self, explorer) -> None:
        """Sample the episode's observable free cells (the explorer's truth, fixed by its start)."""
        self.stride = max(1, int(explorer.block_size) // 2)
        s = self.stride
        ys, xs = np.nonzero(explorer.observable[s // 2 :: s, s // 2 :: s])
        self.samples_x = (xs * s + s // 2).astype(np.int64)
        self.samples_y = (ys * s + s // 2).astype(np.int64)

    def observe(self, explorer) -> np.ndarray:
        cfg = explorer.config
        x, y, theta = explorer.pose
        out = np.empty(len(TRUTH_FEATURES), dtype=np.float32)
        _truth_features(out, explorer.grid, self.samples_x, self.samples_y, float(self.stride) ** 2, x, y, theta,
                        float(cfg.max_range), TRUTH_NEAR_RANGES, TRUTH_AREA_CAP, TRUTH_NEAR_AREA_CAP)
        return out


@njit
def _octant(rx, ry):
    """Octant 0-7 (counter-clockwise from +x) of the vector (rx, ry), without atan2."""
    if ry >= 0.0:
        if rx > 0.0:
            return 0 if ry < rx else 1
        return 2 if ry > -rx else 3
    if rx < 0.0:
        return 4 if -ry < -rx else 5
    return 6 if -ry > rx else 7


@njit
def _truth_features(out, grid, xs, ys, cell_area, x, y, theta, max_range, near_ranges, area_cap, near_cap):
    near = np.zeros(8)
    far = np.zeros(8)
    total = 0.0
    weighted = 0.0
    nearest = np.inf
    c, s = math.cos(theta), math.sin(theta)
    for i in range(xs.shape[0]):
        if grid[ys[i], xs[i]] != UNKNOWN:
            continue
        dx = xs[i] + 0.5 - x
        dy = ys[i] + 0.5 - y
        ranges = math.sqrt(dx * dx + dy * dy) / max_range
        k = _octant(dx * c + dy * s, dy * c - dx * s)  # in the robot's frame
        if ranges < near_ranges:
            near[k] += cell_area
        else:
            far[k] += cell_area
        total += cell_area
        weighted += cell_area * ranges
        nearest = min(nearest, ranges)
    unit = max_range * max_range
    out[0] = 2.0 * min(1.0, math.log1p(total / unit) / math.log1p(area_cap)) - 1.0
    for k in range(8):
        out[1 + k] = 2.0 * min(1.0, math.log1p(near[k] / unit) / math.log1p(near_cap)) - 1.0
        out[9 + k] = 2.0 * min(1.0, math.log1p(far[k] / unit) / math.log1p(area_cap)) - 1.0
    if total > 0.0:
        out[17] = 2.0 * min(1.0, weighted / total / 8.0) - 1.0
        out[18] = 2.0 * min(1.0, nearest / 8.0) - 1.0
    else:
        out[17] = -1.0
        out[18] = -1.0


def feature_names(extra) -> tuple[str, ...]:
    """Extra per-marker feature names as a tuple: one name alone (``"path_distance"``) is one
    feature, not a sequence of letters."""
    if isinstance(extra, str):
        return (extra,)
    names = tuple(extra)
    bad = [n for n in names if not isinstance(n, str)]
    if bad:
        raise ValueError(f"marker_features: names must be strings, got {bad!r}")
    return names


def make_observation(name: str, max_markers: int, extra: tuple[str, ...] | str = ()):
    """The observation builder called ``name`` (one of ``OBSERVATIONS``)."""
    builders = {"v2": MarkerObservation, "v1": MarkerListObservation, "none": NoObservation}
    if name not in builders:
        raise ValueError(f"unknown observation {name!r}; known: {list(OBSERVATIONS)}")
    return builders[name](max_markers, feature_names(extra))
