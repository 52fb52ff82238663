"""Algorithm 1 (Marker-Assisted Region Scanning) as an explorer loop driven by a selection callback.

One pose, in the paper's order (design §5): choose wheel speeds (A1), move, scan and update G, drop
the target if reached, remove markers (A4), add markers (A2), k = k + 1. The 360 deg initial
rotation runs first and adds markers too. The whole loop runs in one compiled kernel that returns
to Python only at a decision point (no target), at the end (no marker left), at a pose budget, or
to grow a buffer. Decisions — which marker next — are made in Python, by a callback or by the env.
"""

from __future__ import annotations

import functools
import math
from collections import namedtuple
from collections.abc import Callable

import cv2
import numpy as np

from . import state
from ._jit import njit
from .config import RobotConfig, preset
from .controller import Path, choose_wheel_speeds, evade_direction, no_path
from .fusion import HALL_BEAMS, fuse, fuse_exact_scan, hall_beams, hall_reach, new_log_odds
from .knowledge import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    accuracy,
    new_knowledge,
    unknown_block_counts,
)
from .lidar import beam_angles, scan
from .map_quality import map_errors, map_quality, pose_errors
from .markers import (
    MarkerList,
    add_from_scan,
    remove_at,
    remove_known,
    remove_unhostable,
)
from .movers import MoverConfig, move_crowd, mover_preset, new_crowd, no_crowd, touches_crowd
from .odometry import POSE_MODES, PoseConfig, moved_or_turned, odometry_step, pose_preset, propagate_covariance
from .planning import plannable_cells
from .raster import disk_offsets, largest_component, paint_add, paint_disk_at, paint_set
from .robot import collides, step
from .scan_matching import match_scan
from .selection import free_access_all
from .sensor import (
    DEFAULT_CELL_SIZE,
    NORMALS_PER_BEAM,
    UNIFORMS_PER_BEAM,
    SensorConfig,
    check_cell_size,
    sense,
    sensor_preset,
)
from .state import (
    END_ABANDONED,
    END_NONE,
    END_PRUNED,
    END_REACHED,
    END_REMOVED,
    EV_BUDGET,
    EV_DECISION,
    EV_DONE,
    EV_GROW,
    EV_LOST,
)
from .visibility import CROSS, linked_cells, range_offsets, viewpoints_kernel
from .world import MapError, World, load_map, observable_mask, truth_as_knowledge

__all__ = ["Explorer", "MarkerView", "PLANNERS", "PLAN_ON", "check_planning", "default_target_pose_cap"]

PLANNERS = ("a5", "astar")
PLAN_ON = ("knowledge", "truth")


@njit
def _drop_target(st, cfg, markers, near_count, blocked, offsets, end, grid, d2, x, y):
    """The target leaves M (visited or abandoned) and its spot is blocked for new markers
    (``block_spot``); the robot stands at (x, y)."""
    n = st.n_markers
    for i in range(n):
        if markers.id[i] == st.target_id:
            block_spot(blocked, markers.x[i], markers.y[i], offsets.blocked_x, offsets.blocked_y, end,
                       cfg.local_blocks != 0, grid, d2, x, y, cfg.radius)
            st.n_markers = remove_at(i, markers.x, markers.y, markers.born, markers.id, n, near_count,
                                     offsets.gamma_x, offsets.gamma_y)
            break
    _end_target(st, end)


@njit
def block_spot(blocked, mx, my, off_x, off_y, end, local, grid, d2, x, y, radius):
    """No new marker (A2) near a target that left the list, as design §7 says: a reached one
    blocks the disk around it (its spot was visited); an abandoned or pruned one, with ``local``,
    only the cells of that disk that G shows the robot cannot get to from (x, y)
    (``planning.plannable_cells``), unless its own cell is one it can get to: then driving failed
    where planning did not, and the disk is blocked. Without ``local``, every end blocks the disk."""
    if local and end != END_REACHED:
        h, w = grid.shape
        can_get = plannable_cells(grid, d2, x, y, radius)
        if not can_get[my, mx]:
            for i in range(off_x.shape[0]):
                xx = mx + off_x[i]
                yy = my + off_y[i]
                if 0 <= xx < w and 0 <= yy < h and not can_get[yy, xx]:
                    blocked[yy, xx] = 1
            return
    paint_set(blocked, mx, my, off_x, off_y, 1)


@njit
def _start_look(st):
    """A view target (the completion check's) reached its pose: turn 360 deg there, then end."""
    st.look = 2
    st.rotating = 1
    st.rot_accum = 0.0


@njit
def _end_target(st, end):
    """Book the poses the target took under how it ended; no target afterwards."""
    st.target_id = -1
    st.target_end = end
    if end == END_REACHED:
        st.reached += 1
        st.poses_reached += st.target_poses
    elif end == END_REMOVED:
        st.removed_targets += 1
        st.poses_removed += st.target_poses
    elif end == END_PRUNED:
        st.pruned += 1
        st.poses_pruned += st.target_poses
    else:
        st.abandoned += 1
        st.poses_abandoned += st.target_poses
    st.target_poses = 0


#: the rasters of the pose loop: the ground truth and its clearance, G and its squared distance to
#: known obstacles, what the controller plans on (G itself, or the truth for the routes of design §12),
#: markers' gamma-disks painted per cell, and the spots blocked for new markers
Rasters = namedtuple("Rasters", "truth edt grid d2 plan_grid plan_d2 near_count blocked")
#: the marker list, column by column (A2, A4): cell x, cell y, the pose that placed it, its id
MarkerColumns = namedtuple("MarkerColumns", "x y born id")
#: the poses driven so far, P of Algorithm 1
PoseLog = namedtuple("PoseLog", "x y theta")
#: the LiDAR's last scan: readings, end cells, whether each beam ran out of range, and its angles
ScanBuffers = namedtuple("ScanBuffers", "readings end_x end_y beam_free rel_angles")
#: disks of offsets the kernels paint or search: around a new obstacle (with squared lengths), a
#: marker's gamma (A2), a blocked spot (gamma / 2), the cells within reach of a marker
Offsets = namedtuple("Offsets", "obstacle_x obstacle_y obstacle_d2 gamma_x gamma_y blocked_x blocked_y reach_x reach_y")
#: the arrays of an imperfect robot (docs/realism.md): the log-odds belief behind G, the true poses
#: (the believed ones are ``PoseLog``), the noise drawn ahead, which beams returned, and the scan
#: matcher's scratch (a weight and an inlier flag per beam), and the belief's covariance (x, y, theta)
RealRobot = namedtuple("RealRobot", "log_odds qx qy qth normals uniforms returned match_weights match_inlier pose_cov")
#: the halls' map, which only the scan matcher reads (``fusion.hall_reach``): the scans of a hall
#: wider than the robot's range fused out to the return that makes up ``hall_beams``, their far
#: walls drawn (``fusion.hall_beams``, into the scratch ``angles`` ... ``starts``), so that the
#: next scans have walls to match to where G has none (docs/realism.md, fifth pass); its ``grid``
#: is G itself when off. It keeps no clearance raster: ``d2`` is one cell and ``off_x`` ... are
#: empty, so none is painted
Halls = namedtuple("Halls", "grid log_odds d2 off_x off_y off_d2 tally counts blocks angles readings returned starts "
                            "end_x end_y beam_free")
#: a hall's scan is fused into the halls' map where the believed pose has moved or turned this much
#: since the last one (the robot moves a fraction of a pixel per pose; the far walls change little)
HALL_STEP_PX = 1.0
HALL_STEP_RAD = math.radians(5.0)
#: its beams are walked over their last cells only (px; ``fusion.hall_beams``), and not before this
#: far short of mS: the matcher reads a wall's boundary, and G holds the cells before mS
HALL_TAIL_PX = 6.0
HALL_OVERLAP_PX = 3.0
#: noise slots (of ``sensor.NORMALS_PER_BEAM`` normals) one pose's odometry reads
_ODOMETRY_SLOTS = 2
_MATCHED = POSE_MODES.index("matched")
#: the coverage counters the scan keeps (design §9): each cell's observable / reachable tally,
#: the counts, and the unknown cells per block of ``block_size``
Coverage = namedtuple("Coverage", "tally counts unknown_blocks block_size")


@njit
def run_poses(states, configs, rasters, markers, poses, scan_buffers, path, offsets, coverage, real, halls, crowd,
              max_poses):
    """Simulate up to ``max_poses`` poses; returns (event, path).

    ``states`` and ``configs`` hold the episode's state and the robot's settings, one record each
    (``mars_gym.state``; ``st`` and ``cfg`` below). The scan updates G (``rasters.grid``, ``d2``);
    the controller plans on ``plan_grid`` / ``plan_d2``. ``poses`` are the poses the robot believes
    it took, ``real.qx`` ... the true ones (the same arrays when the pose is exact); with
    ``cfg.realism`` the noisy sensor (``sensor.sense``), the odometry, the scan matcher and the
    fused map (``fusion.fuse``) replace the paper's exact scan (``lidar.scan``). ``crowd`` holds
    the movers (``movers.Crowd``; none in the paper's static world): each pose they walk first,
    then the robot moves (blocked by them) and its LiDAR sees them. ``halls`` is the map of the
    halls the matcher reads beside G (``Halls``).
    """
    st = states[0]
    cfg = configs[0]
    truth, edt, grid, d2, plan_grid, plan_d2, near_count, blocked = rasters
    mx, my, mborn, mid = markers
    px, py, pth = poses
    readings, end_x, end_y, beam_free, rel_angles = scan_buffers
    tally, counts, unknown_blocks, block_size = coverage
    log_odds, qx, qy, qth, normals, uniforms, returned, match_weights, match_inlier, pose_cov = real
    n_beams = rel_angles.shape[0]
    radius = cfg.radius
    real_on = cfg.realism != 0
    n_movers = crowd.x.shape[0]
    noise_slots = normals.shape[0] // NORMALS_PER_BEAM
    for _ in range(max_poses):
        k = st.poses
        if k + 2 > px.shape[0] or st.n_markers + n_beams > mx.shape[0]:
            return EV_GROW, path
        if real_on and st.noise_slot + n_beams + _ODOMETRY_SLOTS > noise_slots:
            return EV_GROW, path
        x = px[k]  # the believed pose: all the robot acts on
        y = py[k]
        theta = pth[k]
        cap = cfg.target_pose_cap
        if st.target_id != -1 and cap > 0 and st.target_poses >= cap:
            # Algorithm 1 keeps a target until it ends; one pursued this long is abandoned
            st.capped += 1
            _drop_target(st, cfg, markers, near_count, blocked, offsets, END_ABANDONED, grid, d2, x, y)
            return EV_DECISION, path
        v_left, v_right, end, path = choose_wheel_speeds(st, cfg, plan_grid, plan_d2, grid, x, y, theta, readings,
                                                         rel_angles, px, py, path)
        if end == END_REACHED and st.look == 1:
            _start_look(st)  # a view target's plan ended at its pose: look around before it ends
            v_left, v_right, end = -cfg.speed, cfg.speed, END_NONE
        if end != END_NONE:
            _drop_target(st, cfg, markers, near_count, blocked, offsets, end, grid, d2, x, y)
            return EV_DECISION, path
        # motion and collisions on the true pose and the truth (the same arrays when the pose is exact)
        true_x = qx[k]
        true_y = qy[k]
        true_theta = qth[k]
        if n_movers > 0:  # the world moves first: the people walk (and keep clear of the robot)
            move_crowd(crowd.x, crowd.y, crowd.radius, crowd.speed, crowd.pause, crowd.waited, crowd.route,
                       crowd.pauses, crowd.leg, crowd.waypoint_x, crowd.waypoint_y, crowd.next_hop, truth, edt, true_x,
                       true_y, radius, cfg.speed)
        nqx, nqy, nqth, blocked_step = step(truth, edt, true_x, true_y, true_theta, v_left, v_right, cfg.wheel_base,
                                            radius)
        by_mover = False
        if n_movers > 0 and not blocked_step and touches_crowd(crowd.x, crowd.y, crowd.radius, nqx, nqy, radius):
            nqx = true_x  # a mover stands where the robot would go: the translation is blocked
            nqy = true_y
            blocked_step = True
            by_mover = True
        if blocked_step:
            st.blocked_steps += 1
            if st.was_blocked == 0:
                st.collisions += 1
                if by_mover:
                    st.mover_collisions += 1
            if st.evade_phase != 1 and st.retracing == 0:
                if st.evade_phase == 0:
                    st.evades += 1
                    st.evade_dir = evade_direction(readings, rel_angles, cfg.max_range)
                st.evade_phase = 1
        st.was_blocked = 1 if blocked_step else 0
        k += 1
        if st.target_id != -1:
            st.target_poses += 1
        qx[k] = nqx
        qy[k] = nqy
        qth[k] = nqth
        st.path_px += math.hypot(nqx - true_x, nqy - true_y)
        nx = nqx
        ny = nqy
        ntheta = nqth
        if real_on and cfg.exact_fuse != 0:
            new_obstacles, n_cleared = fuse_exact_scan(
                truth, grid, log_odds, d2, nx, ny, ntheta, rel_angles, cfg.max_range, crowd.x, crowd.y, crowd.radius,
                readings, returned, end_x, end_y, beam_free, offsets.obstacle_x, offsets.obstacle_y,
                offsets.obstacle_d2, tally, counts, unknown_blocks, block_size)
            st.cleared += n_cleared
        elif real_on:
            if cfg.pose_mode != 0:  # the belief integrates the odometry's report of the true motion
                turned = math.atan2(math.sin(nqth - true_theta), math.cos(nqth - true_theta))
                moved = math.hypot(nqx - true_x, nqy - true_y)
                nx, ny, ntheta = odometry_step(
                    x, y, theta, moved, 0.0, turned, cfg.turn_per_turn, cfg.turn_per_px, cfg.forward_per_px,
                    cfg.forward_per_turn, cfg.sideways_per_px, normals, NORMALS_PER_BEAM * st.noise_slot)
                st.noise_slot += _ODOMETRY_SLOTS
                propagate_covariance(pose_cov, theta, moved, turned, cfg.turn_per_turn, cfg.turn_per_px,
                                     cfg.forward_per_px, cfg.forward_per_turn, cfg.sideways_per_px)
            st.noise_slot = sense(truth, edt, nqx, nqy, nqth, rel_angles, cfg.sense_range, cfg.range_sd,
                                  cfg.range_share, cfg.angle_sd, cfg.dropout, cfg.spurious, normals, uniforms,
                                  st.noise_slot, readings, returned, cfg.exact_walk != 0, crowd.x, crowd.y,
                                  crowd.radius)
            if cfg.pose_mode == _MATCHED and k % cfg.match_every == 0 and (
                    cfg.match_px <= 0.0 or st.match_tried == 0
                    or moved_or_turned(nx, ny, ntheta, st.match_x, st.match_y, st.match_theta, cfg.match_px,
                                       cfg.match_rad)):
                nx, ny, ntheta, matched = match_scan(grid, halls.grid, nx, ny, ntheta, rel_angles, readings, returned,
                                                     match_weights, match_inlier, pose_cov, cfg.window_px,
                                                     cfg.window_rad, cfg.step_px, cfg.step_rad, cfg.match_min_returns,
                                                     cfg.match_sigma_px, cfg.range_sd, cfg.range_share,
                                                     cfg.prior_px, cfg.prior_rad)
                if matched:
                    st.scans_matched += 1
                st.match_tried += 1
                st.match_x = nx
                st.match_y = ny
                st.match_theta = ntheta
            if not (0.0 <= nx < truth.shape[1] and 0.0 <= ny < truth.shape[0]):
                px[k] = nx  # the robot believes it has left its map: it is lost
                py[k] = ny
                pth[k] = ntheta
                st.poses = k
                return EV_LOST, path
            new_obstacles, n_cleared = fuse(
                grid, log_odds, d2, nx, ny, ntheta, rel_angles, readings, returned, halls.starts[:0], cfg.max_range,
                cfg.guard_no_returns != 0, cfg.dropout > 0.0, cfg.wrap_beams != 0, cfg.range_sd, cfg.range_share,
                math.sqrt(max(pose_cov[0, 0] + pose_cov[1, 1], 0.0)),
                math.sqrt(max(pose_cov[2, 2], 0.0) + cfg.angle_sd * cfg.angle_sd), end_x, end_y, beam_free,
                offsets.obstacle_x, offsets.obstacle_y, offsets.obstacle_d2, tally, counts, unknown_blocks,
                block_size)
            st.cleared += n_cleared
            if cfg.hall_beams > 0 and (st.hall_scans == 0 or moved_or_turned(
                    nx, ny, ntheta, st.hall_x, st.hall_y, st.hall_theta, HALL_STEP_PX, HALL_STEP_RAD)):
                reach = hall_reach(readings, returned, cfg.max_range, cfg.sense_range, cfg.hall_beams)
                if reach > cfg.max_range:  # a hall: fused further for the matcher, its far walls drawn
                    st.hall_scans += 1
                    st.hall_x = nx
                    st.hall_y = ny
                    st.hall_theta = ntheta
                    # its beams walked over their last cells only, beyond G's
                    m = hall_beams(rel_angles, readings, returned, cfg.sense_range, cfg.max_range - HALL_OVERLAP_PX,
                                   HALL_TAIL_PX, cfg.hall_speckle != 0, halls.angles, halls.readings, halls.returned,
                                   halls.starts)
                    fuse(halls.grid, halls.log_odds, halls.d2, nx, ny, ntheta, halls.angles[:m], halls.readings[:m],
                         halls.returned[:m], halls.starts[:m], reach, cfg.guard_no_returns != 0, cfg.dropout > 0.0,
                         cfg.wrap_beams != 0, cfg.range_sd, cfg.range_share,
                         math.sqrt(max(pose_cov[0, 0] + pose_cov[1, 1], 0.0)),
                         math.sqrt(max(pose_cov[2, 2], 0.0) + cfg.angle_sd * cfg.angle_sd), halls.end_x, halls.end_y,
                         halls.beam_free, halls.off_x, halls.off_y, halls.off_d2, halls.tally, halls.counts,
                         halls.blocks, block_size)
        else:
            new_obstacles = scan(truth, grid, d2, nx, ny, ntheta, rel_angles, cfg.max_range, readings, end_x,
                                 end_y, beam_free, offsets.obstacle_x, offsets.obstacle_y, offsets.obstacle_d2, tally,
                                 counts, unknown_blocks, block_size)
        px[k] = nx
        py[k] = ny
        pth[k] = ntheta
        reached = math.hypot(st.tx - nx, st.ty - ny) <= st.target_reach
        if st.target_id != -1 and reached and st.rotating == 0:
            if st.look == 1:
                _start_look(st)
            else:
                _drop_target(st, cfg, markers, near_count, blocked, offsets, END_REACHED, grid, d2, nx, ny)
        n, removed = remove_known(grid, mx, my, mborn, mid, st.n_markers, near_count, offsets.gamma_x,
                                  offsets.gamma_y, st.target_id, nx, ny, cfg.max_range + 3.0)
        if removed:
            _end_target(st, END_REMOVED)
        n2, next_id = add_from_scan(grid, end_x, end_y, beam_free, k, mx, my, mborn, mid, n, st.next_id,
                                    near_count, blocked, offsets.gamma_x, offsets.gamma_y)
        st.created += n2 - n
        for i in range(n, n2):
            if tally[my[i], mx[i]] & 2 == 0:  # no free cell of the truth that the start reaches
                st.false_markers += 1
        if cfg.prune_unreachable != 0 and (new_obstacles > 0 or n2 > n):
            # only new obstacles can make a spot unreachable, and only near the scan
            n2, dropped, count = remove_unhostable(
                grid, d2, mx, my, mborn, mid, n2, near_count, offsets.gamma_x, offsets.gamma_y, blocked,
                offsets.blocked_x, offsets.blocked_y, st.target_id, nx, ny,
                cfg.max_range + cfg.reach + cfg.obstacle_dist + 3.0,
                offsets.reach_x, offsets.reach_y, radius * radius - 0.5)  # d2 is integral: clearance >= radius
            st.pruned += count
            if dropped:
                st.pruned -= 1  # counted again as the target's end
                _end_target(st, END_PRUNED)
        st.n_markers = n2
        st.next_id = next_id
        st.poses = k
        if st.rotating != 0:
            st.rot_accum += abs(v_right - v_left) / cfg.wheel_base
            if st.rot_accum < 2.0 * math.pi - 1e-9:
                continue
            st.rotating = 0
            if st.look == 2 and st.target_id != -1:  # a view target looked around from its pose
                _drop_target(st, cfg, markers, near_count, blocked, offsets, END_REACHED, grid, d2, nx, ny)
        if n2 == 0 and cfg.end_on_empty != 0:
            return EV_DONE, path
        if st.target_id == -1:
            return EV_DECISION, path
    return EV_BUDGET, path


#: the pruning rule's default (``prune_unreachable``); see docs/design.md
PRUNE_DEFAULT = False
#: what an abandoned target blocks for new markers (design §7): ``local``, the cells near it that G
#: shows the robot cannot get to; ``disk``, every cell within gamma / 2 (the rule before)
BLOCK_RULES = ("local", "disk")
#: the ghosts' peak is counted at a decision this many poses after the last count at most
GHOST_SAMPLE_POSES = 1000
#: a ghost within this (px) of a mover's disc is the mover as the LiDAR shows it now, not a ghost left
#: behind (``Explorer.stale_ghosts``): its disc's edge and the hit a cell beyond it
STANDING_MARGIN = 1.5
#: a view target (the completion check's) is reached this close to its cell's centre (px)
VIEW_REACH = 1.0
#: poses of noise an imperfect robot draws at a time
NOISE_POSES_AHEAD = 256
#: poses a wedged robot's retrace reads at a time, going back (any number of chunks)
RETRACE_CHUNK = 20_000
#: the pose cap per target, in poses to drive this many times the map's half-perimeter
CAP_HALF_PERIMETERS = 4.0


def check_planning(planner: str, plan_on: str) -> None:
    """The path finder (``PLANNERS``) and what it plans on (``PLAN_ON``), or a ValueError naming them."""
    if planner not in PLANNERS:
        raise ValueError(f"unknown planner {planner!r}; known: {list(PLANNERS)}")
    if plan_on not in PLAN_ON:
        raise ValueError(f"unknown plan_on {plan_on!r}; known: {list(PLAN_ON)}")


def default_target_pose_cap(shape: tuple[int, int], config: RobotConfig) -> int:
    """Poses one target may take before it is abandoned: the poses to drive
    ``CAP_HALF_PERIMETERS`` x (H + W) at top speed (sized from measured runs: see docs)."""
    h, w = shape
    return int(math.ceil(CAP_HALF_PERIMETERS * (h + w) / config.speed_px))


class MarkerView:
    """A read-only snapshot of the whole marker list, in id order, as seen from the robot.

    ``free_access`` (design §6) costs a segment walk per marker, so it is computed on first use;
    ``free_access_of(indices)`` computes it for some markers only (the rules use it to stop at
    the first free marker in their order).
    """

    def __init__(self, explorer: Explorer):
        n = explorer.n_markers
        m = explorer.marker_list
        x, y = explorer.position
        self._explorer = explorer
        self._poses = explorer.poses
        self._cx = m.x[:n].copy()
        self._cy = m.y[:n].copy()
        self.ids = _frozen_copy(m.id[:n])
        self.x = _frozen_copy(self._cx + 0.5)
        self.y = _frozen_copy(self._cy + 0.5)
        self.born = _frozen_copy(m.born[:n])  # pose index that placed it
        self.age = _frozen_copy(explorer.poses - m.born[:n])  # poses since then
        self.distance = _frozen_copy(np.hypot(self.x - x, self.y - y))  # Euclidean, robot to marker (px)
        self._theta = explorer.pose[2]
        self._free = np.zeros(n, dtype=np.int8) - 1  # -1 unknown, 0 / 1

    # computed on first use: most rules read only the distance
    @functools.cached_property
    def bearing(self) -> np.ndarray:
        """Angle from the robot's heading to the marker (rad, in [-pi, pi])."""
        x, y = self._explorer.position
        b = np.arctan2(self.y - y, self.x - x) - self._theta
        return _frozen_copy(np.arctan2(np.sin(b), np.cos(b)))

    @functools.cached_property
    def drive_poses(self) -> np.ndarray:
        """Poses to drive the straight line to the marker at top speed."""
        return _frozen_copy(self.distance / self._explorer.config.speed_px)

    @functools.cached_property
    def turn_poses(self) -> np.ndarray:
        """Poses to turn in place until the robot faces the marker."""
        return _frozen_copy(np.abs(self.bearing) / self._explorer.config.turn_rate)

    def time_to_reach(self, turn_weight: float) -> np.ndarray:
        """Driving plus weighted turning poses per marker: what the ``ttr`` rule minimises."""
        return self.drive_poses + float(turn_weight) * self.turn_poses

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    def free_access_of(self, indices) -> np.ndarray:
        """Free access of the markers at these indices (bool array)."""
        ex = self._explorer
        if ex.poses != self._poses:
            raise RuntimeError("this MarkerView is stale: the explorer has moved since it was taken")
        idx = np.asarray(indices, dtype=np.int64)
        todo = idx[self._free[idx] < 0]
        if todo.size:
            cfg = ex.config
            x, y = ex.position
            fa = free_access_all(ex.grid, ex.d2, x, y, self._cx[todo], self._cy[todo], todo.size,
                                 cfg.reach_px, cfg.obstacle_dist, cfg.radius)
            self._free[todo] = fa
        return self._free[idx] > 0

    @property
    def free_access(self) -> np.ndarray:
        return _frozen_copy(self.free_access_of(np.arange(len(self))))


def _loop_erased(xs: np.ndarray, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The poses in order with every loop cut out: where the walk comes back to a cell it
    passed, what it did in between is dropped (a wedged robot circles for thousands of poses)."""
    cells = ys.astype(np.int64) * (1 << 32) + xs.astype(np.int64)
    keep: list[int] = []
    where: dict[int, int] = {}
    for i, c in enumerate(cells.tolist()):
        j = where.get(c)
        if j is not None:
            for dropped in keep[j + 1:]:
                where.pop(int(cells[dropped]), None)
            del keep[j + 1:]
            continue
        where[c] = len(keep)
        keep.append(i)
    idx = np.array(keep, dtype=np.int64)
    return xs[idx], ys[idx]


def _frozen_copy(a: np.ndarray) -> np.ndarray:
    """A read-only copy: a MarkerView must not change when the marker list does."""
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


class Explorer:
    """MARS-SLAM on one map with one robot (Algorithm 1).

    Use ``reset`` (draws or takes the start pose and runs the initial rotation), then, while not
    ``done``: read ``markers()``, ``set_target(id)``, ``advance(n)``. Or ``run(choose)`` with a
    callback that returns a marker id. ``completion_check`` turns on the shadow-effect check: when
    the list empties, a marker goes to every unknown cell that a cell the robot can get to sees,
    and the robot looks from there, before the map is declared complete (off by default, the
    paper's behaviour; ``_add_frontier_markers``). ``blocks`` is what an abandoned target blocks
    for new markers (``BLOCK_RULES``, design §7); ``retrace`` lets a wedged robot drive back along
    its poses (design §7; False: the build before it). ``follow_replan`` makes a target that stalled
    follow its A* replan even where it has free access (design §7; off: the paper's free access).
    """

    def __init__(self, world: World | str, config: RobotConfig | str = "map1", planner: str = "a5",
                 completion_check: bool = False, plan_on: str = "knowledge", end_on_empty: bool = True,
                 target_pose_cap: int | None = None, prune_unreachable: bool = PRUNE_DEFAULT,
                 blocks: str = "local", retrace: bool = True, follow_replan: bool = False,
                 sensor: SensorConfig | str = "ideal",
                 pose: PoseConfig | str = "exact", cell_size: float | None = None,
                 movers: MoverConfig | str = "static"):
        self.world = load_map(world)
        self.movers_config = mover_preset(movers) if isinstance(movers, str) else movers
        if not isinstance(self.movers_config, MoverConfig):
            raise TypeError(f"movers must be a preset name or a MoverConfig, got {type(movers).__name__}")
        self.sensor = sensor_preset(sensor) if isinstance(sensor, str) else sensor
        if not isinstance(self.sensor, SensorConfig):
            raise TypeError(f"sensor must be a preset name or a SensorConfig, got {type(sensor).__name__}")
        self.pose_config = pose_preset(pose) if isinstance(pose, str) else pose
        if not isinstance(self.pose_config, PoseConfig):
            raise TypeError(f"pose must be a setting's name or a PoseConfig, got {type(pose).__name__}")
        #: metres per pixel for the sensor's and the odometry's figures (a ROS map's resolution)
        self.cell_size = check_cell_size(cell_size if cell_size is not None else
                                         self.world.resolution or DEFAULT_CELL_SIZE)
        #: the sensor or the odometry draws noise
        self.noisy = not (self.sensor.ideal and self.pose_config.exact)
        #: the noisy sensor, the fused map and the believed pose run (else the paper's exact loop);
        #: movers need the fused map too, which clears what later beams see through
        self.realism = self.noisy or not self.movers_config.static
        self.config = preset(config) if isinstance(config, str) else config
        if not isinstance(self.config, RobotConfig):
            raise TypeError(f"config must be a preset name or a RobotConfig, got {type(config).__name__}")
        check_planning(planner, plan_on)
        if target_pose_cap is not None and (isinstance(target_pose_cap, bool) or not isinstance(
                target_pose_cap, (int, np.integer)) or target_pose_cap < 1):
            raise ValueError(f"target_pose_cap must be an integer >= 1 or None, got {target_pose_cap!r}")
        self.planner = planner
        self.plan_on = plan_on
        self.prune_unreachable = bool(prune_unreachable)
        if blocks not in BLOCK_RULES:
            raise ValueError(f"unknown blocks rule {blocks!r}; known: {list(BLOCK_RULES)}")
        self.blocks = blocks
        self.retrace = bool(retrace)
        self.follow_replan = bool(follow_replan)
        self.target_pose_cap = int(target_pose_cap) if target_pose_cap is not None else default_target_pose_cap(
            self.world.shape, self.config)
        self.end_on_empty = bool(end_on_empty)
        self.completion_check = bool(completion_check)
        cfg = self.config
        self.rel_angles = beam_angles(cfg.n_beams, cfg.scan_deg)
        paint_r = max(cfg.obstacle_dist, cfg.radius + 1.0) + 1.0
        gx, gy, gd2 = disk_offsets(cfg.gamma_px)
        strict = gd2 < cfg.gamma_px ** 2  # A2: a marker closer than gamma blocks a proposal
        rx, ry, rd2 = disk_offsets(cfg.reach_px)
        nearest_first = np.argsort(rd2, kind="stable")
        ox, oy, od2 = disk_offsets(paint_r)
        by_length = np.argsort(od2, kind="stable")  # nearest first: fusion.repair_clearance searches so
        self.offsets = Offsets(ox[by_length], oy[by_length], od2[by_length], gx[strict], gy[strict],
                               *disk_offsets(cfg.gamma_px / 2.0)[:2], rx[nearest_first], ry[nearest_first])
        #: side (px) of the squares whose unknown cells ``unknown_blocks`` counts: a third of mS
        self.block_size = max(1, int(math.ceil(cfg.max_range / 3.0)))
        self._loop_config = cfg.loop_config(planner_index=PLANNERS.index(planner), end_on_empty=self.end_on_empty,
                                           target_pose_cap=self.target_pose_cap, prune=self.prune_unreachable,
                                           local_blocks=blocks == "local", follow_replan=self.follow_replan)
        self._fill_realism()
        self._range_offsets = range_offsets(cfg.max_range)
        #: (n, fn): fn(explorer) is called after every n-th pose (recording, live view); the
        #: kernel then runs in chunks of n poses, which changes nothing in the poses themselves
        self.pose_hook: tuple[int, Callable[[Explorer], None]] | None = None
        self._started = False

    def _fill_realism(self) -> None:
        """The sensor's, the odometry's and the matcher's settings in px and rad, into the loop's
        config record."""
        cfg = state.fields_of(self._loop_config)
        sensor, pose, cell = self.sensor, self.pose_config, self.cell_size
        cfg.realism = 1 if self.realism else 0
        # the paper's cell-by-cell walk, so that the ideal robot's fused G is the paper's bit for bit;
        # a world with movers differs from the paper's anyway, and leaps (``sensor.cast_on_truth``)
        cfg.exact_walk = 1 if sensor.ideal and self.movers_config.static else 0
        cfg.exact_fuse = 1 if not self.noisy and not self.movers_config.static else 0
        cfg.forward_on_seen = 1 if self.plan_on == "truth" and not self.movers_config.static else 0
        # a person is a disc, not cells: the scan's returns show where one stands to the sub-pixel
        cfg.forward_on_returns = 0 if self.movers_config.static else 1
        cfg.sense_range = max(cfg.max_range, sensor.max_range_m / cell)
        cfg.range_sd = sensor.range_sd / cell
        cfg.range_share = sensor.range_share
        cfg.angle_sd = math.radians(sensor.angle_sd_deg)
        cfg.dropout = sensor.dropout
        cfg.spurious = sensor.spurious
        cfg.guard_no_returns = 1 if sensor.guard_no_returns else 0
        cfg.wrap_beams = 1 if self.config.scan_deg >= 360.0 else 0
        cfg.pose_mode = POSE_MODES.index(pose.mode)
        cfg.turn_per_turn = pose.turn_per_turn
        cfg.turn_per_px = pose.turn_per_metre * cell
        cfg.forward_per_px = pose.forward_per_metre
        cfg.forward_per_turn = pose.forward_per_turn / cell
        cfg.sideways_per_px = pose.sideways_per_metre
        cfg.match_every = pose.match_every
        cfg.window_px = pose.window_px
        cfg.window_rad = math.radians(pose.window_deg)
        cfg.step_px = pose.step_px
        cfg.step_rad = math.radians(pose.step_deg)
        cfg.match_min_returns = 3
        cfg.prior_px = pose.prior_px
        cfg.prior_rad = math.radians(pose.prior_deg)
        cfg.match_sigma_px = pose.match_sigma_px
        cfg.match_px = pose.match_px
        cfg.hall_speckle = 1 if pose.hall_speckle else 0
        cfg.match_rad = math.radians(pose.match_deg)
        n = self.rel_angles.shape[0]
        # the halls' map only where the matcher runs and the sensor reaches beyond the robot's range
        far = pose.mode == "matched" and cfg.sense_range > cfg.max_range
        cfg.hall_beams = int(math.ceil(pose.hall_share * n)) if far else 0
        self._match_weights = np.zeros(n)
        self._match_inlier = np.zeros(n, dtype=np.bool_)

    # --- set-up ---------------------------------------------------------------------------------
    def start_candidates(self) -> np.ndarray:
        """Cells (y, x) of the largest free component with clearance >= radius + mOd (Sec. 4.2)."""
        largest = largest_component(self.world.free)
        clearance = self.config.radius + self.config.obstacle_dist
        cells = np.argwhere(largest & (self.world.edt >= clearance))
        if cells.size == 0:
            raise MapError(
                f"map {self.world.name!r}: no free cell has clearance {clearance:g} px (radius + mOd)"
                f" for preset {self.config.name!r}; use a smaller preset or a larger map"
            )
        return cells

    def reset(self, rng: np.random.Generator | None = None, start: tuple | None = None) -> None:
        """Start a new episode: start pose drawn from ``rng`` (or given as (x, y, theta)), all of G
        unknown, then the initial 360 deg rotation."""
        cfg = self.config
        if start is None:
            if rng is None:
                raise ValueError("reset needs an rng to draw the start pose, or an explicit start")
            cells = self.start_candidates()
            cy, cx = cells[int(rng.integers(cells.shape[0]))]
            x, y = float(cx) + 0.5, float(cy) + 0.5
            theta = float(rng.uniform(-math.pi, math.pi))
        else:
            if len(start) != 3 or not all(np.isfinite(v) for v in start):
                raise ValueError(f"start must be (x, y, theta) with finite values, got {start!r}")
            x, y, theta = (float(v) for v in start)
            h, w = self.world.shape
            if not (0 <= x < w and 0 <= y < h):
                raise MapError(f"start ({x:g}, {y:g}) lies outside map {self.world.name!r} ({w}x{h})")
            if collides(self.world.truth_u8, self.world.edt, x, y, cfg.radius):
                raise MapError(
                    f"start ({x:g}, {y:g}) is inside or within radius {cfg.radius:g} px of an obstacle"
                    f" in map {self.world.name!r}"
                )
        self._observable = observable_mask(self.world, cfg.radius, cfg.max_range, x, y)
        self._reachable = self.world.reachable_from(x, y)
        self._tally = self._observable.astype(np.uint8) | (self._reachable.astype(np.uint8) << 1)
        self._n_observable = int(self._observable.sum())
        self._n_reachable = int(self._reachable.sum())
        self.counts = np.zeros(3, dtype=np.int64)  # known cells, known-free observable, reachable
        self._accuracy = 100.0
        self._quality = {"occupied_precision": 1.0, "occupied_recall": 1.0, "false_free": 0.0}
        self._pose_errors = pose_errors(np.zeros((1, 3)), np.zeros((1, 3)), 1.0)
        self.grid, self.d2 = new_knowledge(self.world.shape)
        self.unknown_blocks = unknown_block_counts(self.world.shape, self.block_size)
        self.near_count = np.zeros(self.world.shape, dtype=np.int16)
        self.blocked = np.zeros(self.world.shape, dtype=np.uint8)
        self.marker_list = MarkerList(max(256, 2 * cfg.n_beams))
        cap = 4096
        self.px = np.zeros(cap)
        self.py = np.zeros(cap)
        self.pth = np.zeros(cap)
        self.px[0], self.py[0], self.pth[0] = x, y, math.atan2(math.sin(theta), math.cos(theta))
        self.qx = None  # the true poses start where the believed ones do
        self._alias_true_poses()
        if self.realism:
            if rng is None:
                raise ValueError("an imperfect robot (sensor or pose not ideal) or a world with movers needs an "
                                 "rng for its noise and its movers: reset(rng=..., start=...)")
            # its own stream, one draw from the episode's: the scans do not shift what else draws
            self._noise_rng = np.random.default_rng(int(rng.integers(2 ** 63))) if self.noisy else None
            self.log_odds = new_log_odds(self.world.shape)
        else:
            self._noise_rng = None
            self.log_odds = new_log_odds((1, 1))  # unused by the paper's kernel
        self._halls = self._new_halls()
        n_slots = (cfg.n_beams + _ODOMETRY_SLOTS) * NOISE_POSES_AHEAD if self.realism else 0
        self._normals = np.zeros(NORMALS_PER_BEAM * n_slots)
        self._uniforms = np.zeros(UNIFORMS_PER_BEAM * n_slots)
        self._draw_noise()
        #: the believed pose's covariance (px and rad): zero at the start, which defines the map's frame
        self.pose_covariance = np.zeros((3, 3))
        #: the people walking through the map (``movers``), drawn from the episode's rng
        self.crowd = no_crowd() if self.movers_config.static else new_crowd(
            self.movers_config, self.world.free, self.world.edt, x, y, cfg.radius, cfg.speed_px, rng, self.world.name)
        #: ghost cells (G occupied, the static truth free), their most at a decision so far; targets
        #: abandoned where a mover's ghost stood; their spots waiting for a retry (``retry_blocked``)
        self.ghost_cells_peak = 0
        self.abandoned_by_movers = 0
        self.movers_retried = 0
        self._ghost_cells = 0
        self._stale_ghost_cells = 0
        self._next_ghost_count = 0
        self._retry_spots: list[tuple[int, int, np.ndarray, np.ndarray]] = []
        n_beams = self.rel_angles.shape[0]
        self.readings = np.full(n_beams, cfg.max_range, dtype=np.float64)
        self.end_x = np.zeros(n_beams, dtype=np.int64)
        self.end_y = np.zeros(n_beams, dtype=np.int64)
        self.beam_free = np.zeros(n_beams, dtype=np.bool_)
        self.returned = np.ones(n_beams, dtype=np.bool_)
        self._loop_state = state.new_loop_state()
        self._st = state.fields_of(self._loop_state)
        self.path = no_path()
        self.completion_markers = 0
        #: the completion check's view targets: marker id -> (the cell to look from, the unknown
        #: cell it looks into); and the unknown cells it gave up on (looked at, never seen)
        self._views: dict[int, tuple[int, int, int, int]] = {}
        self.unobservable = np.zeros(self.world.shape, dtype=np.uint8)
        self._plannable: np.ndarray | None = None  # where A* plans to the start from, as _wedged last found it
        self._last_target_xy: tuple[float, float] | None = None
        self._done = False
        #: the believed pose left the map (an imperfect robot's episode ends there)
        self.lost = False
        self._started = True
        self.last_event = self.advance(10 * int(math.ceil(2 * math.pi / cfg.turn_rate)) + 10)
        if self._st.rotating:
            raise RuntimeError("the initial rotation did not complete")  # cannot happen: no budget left

    def _new_halls(self) -> Halls:
        """The halls' map (``Halls``), all unknown; where it is off (``hall_beams`` 0), G itself
        stands in and the arrays are of one cell."""
        on = state.fields_of(self._loop_config).hall_beams > 0
        shape = self.world.shape if on else (1, 1)
        beams = self.rel_angles.shape[0] * HALL_BEAMS if on else 1
        grid = new_knowledge(shape)[0] if on else self.grid
        no = np.zeros(0, dtype=np.int32)
        return Halls(grid, new_log_odds(shape), np.zeros((1, 1), dtype=np.int32), no, no, no,
                     np.zeros(shape, dtype=np.uint8), np.zeros(3, dtype=np.int64),
                     unknown_block_counts(shape, self.block_size), np.zeros(beams), np.zeros(beams),
                     np.zeros(beams, dtype=np.bool_), np.zeros(beams), np.zeros(beams, dtype=np.int64),
                     np.zeros(beams, dtype=np.int64), np.zeros(beams, dtype=np.bool_))

    # --- the loop -------------------------------------------------------------------------------
    def _alias_true_poses(self) -> None:
        """With the exact pose the true poses are the believed ones: the same arrays."""
        if self.pose_config.exact:
            self.qx, self.qy, self.qth = self.px, self.py, self.pth
        elif self.qx is None or self.qx.shape != self.px.shape:
            self.qx, self.qy, self.qth = self.px.copy(), self.py.copy(), self.pth.copy()

    def _draw_noise(self) -> None:
        """The next block of the sensor's and the odometry's noise, from the episode's stream."""
        if self._noise_rng is not None:
            self._noise_rng.standard_normal(out=self._normals)
            self._noise_rng.random(out=self._uniforms)

    def _grow(self) -> None:
        k = self.poses
        if k + 2 > self.px.shape[0]:
            size = 2 * self.px.shape[0]
            names = ("px", "py", "pth") if self.pose_config.exact else ("px", "py", "pth", "qx", "qy", "qth")
            for name in names:
                old = getattr(self, name)
                new = np.zeros(size)
                new[: old.shape[0]] = old
                setattr(self, name, new)
            self._alias_true_poses()
        self.marker_list.ensure(self.n_markers + self.rel_angles.shape[0] + 1)
        if self.realism and (self._st.noise_slot + self.rel_angles.shape[0] + _ODOMETRY_SLOTS
                             > self._normals.shape[0] // NORMALS_PER_BEAM):
            self._draw_noise()
            self._st.noise_slot = 0

    def advance(self, max_poses: int) -> int:
        """Simulate until a decision is needed, the map is done, or ``max_poses`` poses passed.

        Returns the event (``state.EV_DECISION``, ``EV_DONE`` or ``EV_BUDGET``)."""
        if not self._started:
            raise RuntimeError("call reset() first")
        if self._done:
            return state.EV_DONE
        remaining = int(max_poses)
        target_before = self.target_id
        while True:
            k0 = self.poses
            chunk = remaining
            if self.pose_hook is not None:  # stop at every n-th pose for the observer
                chunk = min(remaining, self.pose_hook[0] - k0 % self.pose_hook[0])
            m = self.marker_list
            event, self.path = run_poses(
                self._loop_state, self._loop_config,
                Rasters(self.world.truth_u8, self.world.edt, self.grid, self.d2, *self._plan_maps(), self.near_count,
                        self.blocked),
                MarkerColumns(m.x, m.y, m.born, m.id), PoseLog(self.px, self.py, self.pth),
                ScanBuffers(self.readings, self.end_x, self.end_y, self.beam_free, self.rel_angles),
                self.path, self.offsets,
                Coverage(self._tally, self.counts, self.unknown_blocks, self.block_size),
                RealRobot(self.log_odds, self.qx, self.qy, self.qth, self._normals, self._uniforms, self.returned,
                          self._match_weights, self._match_inlier, self.pose_covariance), self._halls, self.crowd,
                chunk)
            remaining -= self.poses - k0
            if self.pose_hook is not None and self.poses != k0 and self.poses % self.pose_hook[0] == 0:
                self.pose_hook[1](self)
            if event == state.EV_BUDGET and remaining > 0:
                continue  # only the observer's chunk ended
            if event == state.EV_GROW:
                self._grow()
                continue
            if event == EV_LOST:
                self.lost = True
                event = state.EV_DONE
            if not self.movers_config.static:
                event = self._after_movers(event, target_before)
            # a lost robot's episode is over: its belief is off the map, nothing is left to check
            if event == state.EV_DONE and self.completion_check and not self.lost \
                    and self._add_frontier_markers() > 0:
                event = state.EV_DECISION
            if (event == state.EV_DECISION and self.end_on_empty and self.target_id == -1
                    and self.n_markers == 0):
                event = state.EV_DONE  # the last target was dropped and nothing is left
                if self.completion_check and self._add_frontier_markers() > 0:
                    event = state.EV_DECISION
            if event == state.EV_DONE:
                self._done = True
            self.last_event = event
            return event

    def ghosts(self) -> np.ndarray:
        """Ghost cells as a mask: G calls them occupied, the static truth has them free (where a
        mover was seen and no later beam has passed; noise leaves some too)."""
        return (self.grid == OCCUPIED) & self.world.free

    def stale_ghosts(self, ghosts: np.ndarray | None = None) -> np.ndarray:
        """The ghosts no mover stands on now (beyond ``STANDING_MARGIN`` px of every mover's
        disc): obstacles left where a person was, the trails that mapping stacks never clear. A
        person the LiDAR shows where they stand is a ghost of the static truth but mapped right.
        ``ghosts``: the mask of ``ghosts()`` where the caller has it (it is cleared in place)."""
        ghosts = self.ghosts() if ghosts is None else ghosts
        crowd = self.crowd
        if crowd.x.shape[0] == 0 or not ghosts.any():
            return ghosts
        ys, xs = np.nonzero(ghosts)
        reach = crowd.radius + STANDING_MARGIN
        near = ((xs[:, None] + 0.5 - crowd.x[None]) ** 2 + (ys[:, None] + 0.5 - crowd.y[None]) ** 2
                <= reach * reach).any(axis=1)
        ghosts[ys[near], xs[near]] = False
        return ghosts

    def _after_movers(self, event: int, target_before: int) -> int:
        """The movers' books at a return of the pose loop: the ghosts' peak (counted every
        ``GHOST_SAMPLE_POSES`` poses at most); a target abandoned with
        a ghost near its spot (``abandoned_by_movers``: within mOd + r of it), whose spot the retry
        rule keeps; and the rule's retries. Returns the event (a retry turns ``EV_DONE`` back into
        a decision)."""
        if event not in (state.EV_DECISION, state.EV_DONE) or self.lost:
            return event
        if self.poses >= self._next_ghost_count:  # a pass over the map: sampled, not at every decision
            self._next_ghost_count = self.poses + GHOST_SAMPLE_POSES
            self.ghost_cells_peak = max(self.ghost_cells_peak, int(np.count_nonzero(self.ghosts())))
        cfg = self.config
        if target_before != -1 and self.target_id == -1 and self.target_end == state.END_ABANDONED:
            sx, sy = (int(v) for v in self._last_target_xy)
            near = self._disk_cells(sx, sy, cfg.obstacle_dist + cfg.radius)
            if ((self.grid[near] == OCCUPIED) & self.world.free[near]).any():
                self.abandoned_by_movers += 1
                if self.movers_config.retry_blocked and target_before >= 0:
                    seen = near[0][self.grid[near] == OCCUPIED], near[1][self.grid[near] == OCCUPIED]
                    self._retry_spots.append((sx, sy, seen[0], seen[1]))
        if self._retry_spots and self._retry() and event == state.EV_DONE:
            event = state.EV_DECISION
        return event

    def _disk_cells(self, cx: int, cy: int, r: float) -> tuple[np.ndarray, np.ndarray]:
        """The cells (ys, xs) of the map within ``r`` of cell (cx, cy)."""
        h, w = self.world.shape
        ri = int(math.ceil(r))
        ys, xs = np.mgrid[max(cy - ri, 0):min(cy + ri + 1, h), max(cx - ri, 0):min(cx + ri + 1, w)]
        inside = (xs - cx) ** 2 + (ys - cy) ** 2 <= r * r
        return ys[inside], xs[inside]

    def _retry(self) -> int:
        """The retry rule (``MoverConfig.retry_blocked``, off by default): a spot abandoned where a
        mover's ghost stood gets its marker back once G shows a cell free that was an obstacle
        near it then (the robot has seen through where the mover stood). Returns markers added."""
        added = 0
        keep = []
        for sx, sy, ys, xs in self._retry_spots:
            if not (self.grid[ys, xs] == FREE).any():
                keep.append((sx, sy, ys, xs))
                continue
            paint_set(self.blocked, sx, sy, self.offsets.blocked_x, self.offsets.blocked_y, 0)
            if self.grid[sy, sx] == OCCUPIED or self.near_count[sy, sx] > 0:
                continue  # an obstacle there after all, or a marker near it already
            m = self.marker_list
            n = self.n_markers
            m.ensure(n + 1)
            m.x[n], m.y[n], m.born[n], m.id[n] = sx, sy, self.poses, int(self._st.next_id)
            paint_add(self.near_count, sx, sy, self.offsets.gamma_x, self.offsets.gamma_y, 1)
            self._st.n_markers += 1
            self._st.next_id += 1
            self._st.created += 1
            added += 1
        self._retry_spots = keep
        self.movers_retried += added
        return added

    @property
    def mover_positions(self) -> np.ndarray:
        """Where the movers stand now, (n, 2) px (a copy; empty in a static world)."""
        return np.stack([self.crowd.x, self.crowd.y], axis=1) if self.crowd.x.size else np.zeros((0, 2))

    def _plan_maps(self) -> tuple[np.ndarray, np.ndarray]:
        """What the controller plans on: G, or the ground truth for routes that know the map."""
        if self.plan_on == "knowledge":
            return self.grid, self.d2
        return truth_as_knowledge(self.world)

    def _add_frontier_markers(self) -> int:
        """The completion check (design §5), run when the list empties: a marker for each unknown
        cell of G beside known free space that a cell the robot can get to sees (``visibility``,
        ``planning.plannable_cells``: the oracle's rules, on G), gamma apart. The marker sits on the
        free cell before the unknown one; choosing it sends the robot to look from the cell that
        sees it (a view target: driven to, then a 360 deg turn). An unknown cell that a view target
        looked at and did not see is given up (``unobservable``), so no spot is tried twice; the
        spots blocked for A2 do not hide a frontier from the check."""
        self._retire_views()
        cfg = self.config
        x, y = self.position
        # from the start too: A5's paths need only the robot's radius clear, so the robot may
        # stand where A* plans nothing (it retraces its poses to get out: set_target)
        stand = plannable_cells(self.grid, self.d2, float(self.px[0]), float(self.py[0]), cfg.radius)
        stand |= plannable_cells(self.grid, self.d2, x, y, cfg.radius)
        born = self.poses
        free = (self.grid == FREE).view(np.uint8)
        beside_free = cv2.dilate(free, CROSS) > 0  # beside known free space
        ty, tx = np.nonzero((self.grid == UNKNOWN) & beside_free & (self.unobservable == 0))
        # the robot stands at ease where no obstacle of G lies within mOd: its cone evasion fires
        # nearer a wall, and a view target there may never be reached within VIEW_REACH
        at_ease = stand.view(np.uint8) + (stand & (self.d2 > cfg.obstacle_dist ** 2)).view(np.uint8)
        vx, vy, fx, fy = viewpoints_kernel(free, tx.astype(np.int64), ty.astype(np.int64), at_ease,
                                           linked_cells(free, at_ease),
                                           *self._range_offsets, self.offsets.gamma_x, self.offsets.gamma_y)
        m = self.marker_list
        added = 0
        for j in np.flatnonzero(vx >= 0):
            n = self.n_markers
            m.ensure(n + 1)
            marker_id = int(self._st.next_id)
            m.x[n], m.y[n], m.born[n], m.id[n] = fx[j], fy[j], born, marker_id
            paint_add(self.near_count, int(fx[j]), int(fy[j]), self.offsets.gamma_x, self.offsets.gamma_y, 1)
            self._views[marker_id] = (int(vx[j]), int(vy[j]), int(tx[j]), int(ty[j]))
            if not self._tally[fy[j], fx[j]] & 2:
                self._st.false_markers += 1
            self._st.n_markers += 1
            self._st.next_id += 1
            added += 1
        self.completion_markers += added
        self._st.created += added
        return added

    def _retire_views(self) -> None:
        """The view targets of the last check have all left the list: give up the unknown cells
        near those whose cell stayed unknown (looked at from where it is seen, or abandoned)."""
        r = self.config.gamma_px / 2.0
        for _, _, ux, uy in self._views.values():
            if self.grid[uy, ux] == UNKNOWN:
                paint_disk_at(self.unobservable, ux + 0.5, uy + 0.5, r * r, 1)
        self._views.clear()

    def _marker_index(self, marker_id: int) -> int:
        """Where the marker with this id stands in the list, or -1."""
        where = np.flatnonzero(self.marker_list.id[: self.n_markers] == int(marker_id))
        return int(where[0]) if where.size else -1

    def has_marker(self, marker_id: int) -> bool:
        """Whether a marker with this id is in the list now."""
        return self._marker_index(marker_id) >= 0

    def set_target(self, marker_id: int) -> None:
        """Make the marker with this id the target (Algorithm 1, line 14).

        Choosing the current target again keeps its plan, stall count and replans, so a target
        that cannot be reached is still abandoned after ``max_plans`` replans however often an
        agent insists on it."""
        if self._done:
            raise RuntimeError("the map is complete: there is no marker to choose")
        if int(marker_id) == self.target_id:
            return  # the current target again (a step's pose budget ran out): carry on, plans and all
        i = self._marker_index(marker_id)
        if i < 0:
            raise ValueError(f"no marker with id {marker_id} in the list ({self.n_markers} markers alive)")
        m = self.marker_list
        view = self._views.get(int(marker_id))
        if view is not None:  # the completion check's: look from the cell that sees it
            self._aim(int(marker_id), int(m.born[i]), view[0] + 0.5, view[1] + 0.5, reach=VIEW_REACH, look=True)
        else:
            self._aim(int(marker_id), int(m.born[i]), m.x[i] + 0.5, m.y[i] + 0.5)

    def set_goal(self, x: float, y: float) -> None:
        """Drive to a point that is no marker (frontier and route agents), with the same controller.

        A point goal is planned with A*; it ends when reached (within the reach radius) or
        abandoned, never by A4."""
        if self._done:
            raise RuntimeError("the episode is over")
        h, w = self.world.shape
        if not (np.isfinite(x) and np.isfinite(y) and 0 <= x < w and 0 <= y < h):
            raise ValueError(f"goal ({x}, {y}) lies outside the map ({w}x{h})")
        self._aim(state.GOAL_ID, self.poses, float(x), float(y))

    def _aim(self, target_id: int, born: int, x: float, y: float, reach: float | None = None,
             look: bool = False) -> None:
        st = self._st
        st.target_reach = self.config.reach_px if reach is None else reach
        st.look = 1 if look else 0
        if st.target_id != -1:  # a target was alive: the core allows a switch, the env never asks for one
            st.poses_switched += st.target_poses
        st.target_poses = 0
        self._last_target_xy = (float(x), float(y))
        st.target_id = target_id
        st.target_born = born
        st.tx = x
        st.ty = y
        st.best_dist = np.inf
        for field in ("path_pos", "path_ends_at_target", "direct", "plans", "stall", "force_astar", "routes"):
            setattr(st, field, 0)
        wedged = self.retrace and (st.target_end == state.END_ABANDONED or look) and self._wedged()
        st.target_end = state.END_NONE  # the new target has not ended
        st.decisions += 1
        self.path = self._retrace() if wedged else no_path()
        st.retracing = 1 if self.path.x.shape[0] else 0
        if st.retracing:
            st.evade_phase = 0

    def _wedged(self) -> bool:
        """The robot stands where A* plans no way back to the start (``plannable_cells``): A5's
        segments and evasions need only its radius, and a target abandoned there is often one
        the robot could not drive away from."""
        x, y = self.position
        self._plannable = plannable_cells(self.grid, self.d2, float(self.px[0]), float(self.py[0]),
                                          self.config.radius)
        return not bool(self._plannable[int(y), int(x)])

    def _retrace(self) -> Path:
        """Waypoints back along the poses driven, to the last one from where A* plans to the
        start (a roomy pocket inside a wedge is no way out): each was a pose the robot stood on,
        so the way out is the way in (then the target's own plan)."""
        k = self.poses
        if self._plannable is None:
            self._wedged()
        plannable = self._plannable
        hi = k + 1
        while hi > 0:  # back in chunks: a robot wedged for long has many poses on one spot
            lo = max(0, hi - RETRACE_CHUNK)
            out = plannable[self.py[lo:hi].astype(np.int64), self.px[lo:hi].astype(np.int64)]
            if out.any():
                lo += int(np.flatnonzero(out)[-1])
                break
            hi = lo
        else:
            return no_path()
        xs, ys = _loop_erased(self.px[lo: k + 1][::-1], self.py[lo: k + 1][::-1])
        step = np.hypot(np.diff(xs), np.diff(ys))
        along = np.concatenate([[0.0], np.cumsum(step)])
        keep = np.unique(np.searchsorted(along, np.arange(1.0, along[-1] + 1.0)))  # about 1 px apart
        keep = keep[keep < xs.shape[0]]
        if keep.size == 0 or keep[-1] != xs.shape[0] - 1:
            keep = np.append(keep, xs.shape[0] - 1)
        return Path(np.ascontiguousarray(xs[keep]), np.ascontiguousarray(ys[keep]))

    def finish(self) -> None:
        """End the episode at the agent's word (goal-driven agents that find nothing left to do)."""
        self._done = True

    def run(self, choose: Callable[[Explorer], int], max_poses: int = 1_000_000) -> dict:
        """Algorithm 1 to the end: ``choose(explorer)`` returns the next target's id."""
        while not self._done and self.poses < max_poses:
            if self.target_id == -1:
                self.set_target(choose(self))
            self.advance(max_poses - self.poses)
        return self.metrics()

    # --- read-only views ------------------------------------------------------------------------
    @property
    def loop_state(self) -> state.RecordFields:
        """The episode's scalar state as the pose loop keeps it, by field (``state.LOOP_STATE``:
        ``loop_state.target_id``, ``loop_state.poses``). Tests may set a field; agents only read."""
        return self._st

    @property
    def loop_config(self) -> state.RecordFields:
        """The robot's settings as the pose loop reads them (``state.LOOP_CONFIG``)."""
        return state.fields_of(self._loop_config)

    @property
    def done(self) -> bool:
        return self._done

    @property
    def poses(self) -> int:
        return int(self._st.poses)

    @property
    def n_markers(self) -> int:
        return int(self._st.n_markers)

    @property
    def target_id(self) -> int:
        return int(self._st.target_id)

    @property
    def target_end(self) -> int:
        """How the last target ended: a ``state.END_*`` code (``END_NONE``: not yet)."""
        return int(self._st.target_end)

    @property
    def target_xy(self) -> tuple[float, float] | None:
        return (float(self._st.tx), float(self._st.ty)) if self.target_id != -1 else None

    @property
    def previous_target_xy(self) -> tuple[float, float] | None:
        """Where the most recent target (or goal) was, alive or ended; None before the first."""
        return self._last_target_xy

    @property
    def sense_range(self) -> float:
        """How far the LiDAR reaches (px): the sensor's datasheet range where it exceeds the robot's
        ``max_range`` (only the scan matcher reads beyond that), else the robot's."""
        return float(self._loop_config[0]["sense_range"])

    @property
    def position(self) -> tuple[float, float]:
        k = self.poses
        return float(self.px[k]), float(self.py[k])

    @property
    def pose(self) -> tuple[float, float, float]:
        k = self.poses
        return float(self.px[k]), float(self.py[k]), float(self.pth[k])

    @property
    def trajectory(self) -> np.ndarray:
        """Poses P[0..k] as the robot believes it took them, an (k+1, 3) array of x, y, theta (a copy)."""
        k = self.poses
        return np.stack([self.px[: k + 1], self.py[: k + 1], self.pth[: k + 1]], axis=1)

    @property
    def true_pose(self) -> tuple[float, float, float]:
        """Where the robot really is (``pose`` is where it believes it is; the same when exact)."""
        k = self.poses
        return float(self.qx[k]), float(self.qy[k]), float(self.qth[k])

    @property
    def true_trajectory(self) -> np.ndarray:
        """The true poses P[0..k], (k+1, 3)."""
        k = self.poses
        return np.stack([self.qx[: k + 1], self.qy[: k + 1], self.qth[: k + 1]], axis=1)

    @property
    def observable(self) -> np.ndarray:
        return self._observable

    @property
    def reachable(self) -> np.ndarray:
        return self._reachable

    @property
    def plan(self) -> np.ndarray:
        """The waypoints still to drive, (n, 2)."""
        pos = int(self._st.path_pos)
        return np.stack([self.path.x[pos:], self.path.y[pos:]], axis=1)

    def markers(self) -> MarkerView:
        """The whole marker list as a read-only view (valid until the next pose)."""
        return MarkerView(self)

    @property
    def observable_unknown(self) -> int:
        """Observable free cells not yet known free, from the kernel's counters (design §9)."""
        return self._n_observable - int(self.counts[1])

    @property
    def completeness(self) -> float:
        """MC %, from the counters the LiDAR kernel keeps: free to read at every pose."""
        return 100.0 * int(self.counts[1]) / max(1, self._n_observable)

    def map_errors(self) -> tuple[np.ndarray, np.ndarray]:
        """G's mistakes against the truth as masks: (false free, missed obstacles); see
        ``map_quality.map_errors``."""
        return map_errors(self.grid, self.world.free, self._observable)

    def _mover_metrics(self, exact: bool) -> dict:
        """The movers' figures (docs/movers.md): ghost cells now and at their peak, their share of
        the truth's free space the robot starts in, collisions with movers, targets abandoned by
        movers and the retry rule's retries."""
        if exact:
            if self.realism:
                ghosts = self.ghosts()
                self._ghost_cells = int(np.count_nonzero(ghosts))
                self._stale_ghost_cells = int(np.count_nonzero(self.stale_ghosts(ghosts)))
            else:
                self._ghost_cells = self._stale_ghost_cells = 0
        self.ghost_cells_peak = max(self.ghost_cells_peak, self._ghost_cells)
        free = max(1, self._n_reachable)
        return {"ghost_cells": self._ghost_cells, "ghost_share": self._ghost_cells / free,
                "stale_ghost_cells": self._stale_ghost_cells, "stale_ghost_share": self._stale_ghost_cells / free,
                "ghost_cells_peak": self.ghost_cells_peak, "mover_collisions": int(self._st.mover_collisions),
                "abandoned_by_movers": self.abandoned_by_movers, "movers_retried": self.movers_retried}

    def metrics_known_fraction(self) -> float:
        """Share of G that is known (what the robot can tell of its progress)."""
        return int(self.counts[0]) / self.grid.size

    def metrics(self, exact: bool = True) -> dict:
        """design §9: NP, completeness (observable and reachable), accuracy and the counters.

        Completeness comes from counters the LiDAR kernel keeps (and the completion check), so it
        costs nothing per step. Accuracy needs a pass over the map against the ground truth: with
        ``exact=False`` the last exact value is reported (the env does so between reset and the
        last step): with the ideal robot G only ever takes values read from the ground truth, so
        accuracy, precision and false free cannot change (recall only grows). An imperfect robot's
        map and pose can be wrong and change: between exact calls its figures are the last exact
        ones (a pass over the map and the poses costs more than a step; docs/realism.md)."""
        st = self._st
        if exact:
            self._accuracy = accuracy(self.grid, self.world.free)
            self._quality = map_quality(self.grid, self.world.free, self._observable)
            self._pose_errors = pose_errors(self.trajectory, self.true_trajectory, self.cell_size)
        known = int(self.counts[0])
        return {
            "poses": self.poses,
            "completeness": self.completeness,
            "completeness_reachable": 100.0 * int(self.counts[2]) / max(1, self._n_reachable),
            "accuracy": self._accuracy,
            "known_fraction": known / self.grid.size,
            "path_px": float(st.path_px),
            "markers_created": int(st.created),
            "markers_abandoned": int(st.abandoned),
            "targets_capped": int(st.capped),
            "markers_pruned": int(st.pruned),
            "poses_reached": int(st.poses_reached),
            "poses_removed": int(st.poses_removed),
            "poses_abandoned": int(st.poses_abandoned),
            "poses_pruned": int(st.poses_pruned),
            "poses_switched": int(st.poses_switched),
            "markers_reached": int(st.reached),
            "targets_removed": int(st.removed_targets),
            "markers_alive": self.n_markers,
            "completion_markers": int(self.completion_markers),
            "decisions": int(st.decisions),
            "blocked_steps": int(st.blocked_steps),
            "evasions": int(st.evades),
            "a5_plans": int(st.a5_plans),
            "astar_plans": int(st.astar_plans),
            "done": bool(self._done),
            "lost": bool(self.lost),
            **self._quality,
            **self._pose_errors,
            "collisions": int(st.collisions),
            **self._mover_metrics(exact),
            "false_markers": int(st.false_markers),
            "scans_matched": int(st.scans_matched),
            "obstacles_cleared": int(st.cleared),
        }
