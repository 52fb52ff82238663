"""The pose loop's scalar state and settings, by name (Algorithm 1's k, target, counters).

The pose loop runs in one compiled kernel. Its scalar state is one numpy record of dtype
``LOOP_STATE`` and the robot's settings one record of dtype ``LOOP_CONFIG``; numba compiles a
record's field access to a load at a fixed offset and passes records by reference, so the kernels
read and write ``st.target_id``, ``st.poses``, ``cfg.max_range`` and every change is seen by the
caller, with nothing boxed between poses. ``new_loop_state`` and ``RobotConfig.loop_config`` make
them, each an array of one record (an array dispatches ten times faster than a record and pickles
whole); Python code reads the same fields by the same names through ``fields_of``
(``explorer.loop_state.poses``). The arrays of the loop
travel in named bundles (``explorer.Rasters``, ``MarkerColumns``, ``PoseLog``, ``ScanBuffers``,
``Offsets``, ``Coverage``).

How a target ends is one code set, ``END_*``: the controller returns it (``END_NONE``: keep
driving) and the explorer books it.
"""

import numpy as np

__all__ = ["LOOP_STATE", "LOOP_CONFIG", "new_loop_state", "new_loop_config", "RecordFields", "fields_of", "GOAL_ID",
           "END_NONE", "END_REACHED", "END_REMOVED", "END_ABANDONED", "END_PRUNED",
           "EV_DECISION", "EV_DONE", "EV_BUDGET", "EV_GROW", "EV_LOST"]

_I = np.int64
_F = np.float64

#: the episode's scalar state (one record per explorer)
LOOP_STATE = np.dtype([
    ("poses", _I),  # k: the index of the current pose (poses taken so far)
    ("n_markers", _I),
    ("next_id", _I),
    ("target_id", _I),  # -1: no target; GOAL_ID: a point goal that is no marker
    ("target_born", _I),  # pose index that saw the target (z of A5)
    ("tx", _F),  # the target's position (px)
    ("ty", _F),
    ("target_end", _I),  # how the last target ended: an END_* code
    ("target_poses", _I),  # poses spent on the current target so far
    ("target_reach", _F),  # the current target counts as reached within this distance (px)
    ("retracing", _I),  # 1: the path is a wedged robot's way back along its poses (no cone evasion)
    ("look", _I),  # 1: look around once on reaching the target (a view target), 2: looking or looked
    ("rotating", _I),  # a 360 deg rotation is running (the initial one, or a view target's look)
    ("rot_accum", _F),  # heading turned so far in it (rad)
    # following a plan
    ("path_pos", _I),  # next waypoint
    ("path_ends_at_target", _I),  # the path's end counts as reaching the target (A*)
    ("direct", _I),  # a planned path was driven: go straight to the target
    ("force_astar", _I),  # the next plan uses A* (after a stall)
    ("plans", _I),  # replans forced by a stall or a failed plan, for the current target
    ("routes", _I),  # paths planned for the current target, of any outcome
    ("stall", _I),  # poses without progress towards the current goal
    ("best_dist", _F),  # closest the robot has come to the current goal (px)
    # evasion (Sec. 4.4)
    ("evade_phase", _I),  # 0 none, 1 turning away, 2 driving along the free side
    ("evade_timer", _I),
    ("evade_dir", _I),
    # counters for metrics()
    ("path_px", _F),  # distance driven (px)
    ("created", _I),
    ("reached", _I),
    ("removed_targets", _I),  # targets removed by A4 before they were reached
    ("abandoned", _I),
    ("capped", _I),  # targets abandoned because they were pursued for the pose cap
    ("pruned", _I),  # markers dropped as unreachable (the pruning rule), targets or not
    ("poses_reached", _I),  # poses spent on targets that ended reached ...
    ("poses_removed", _I),  # ... removed by A4 ...
    ("poses_abandoned", _I),  # ... abandoned (replans, paths or the pose cap) ...
    ("poses_pruned", _I),  # ... dropped as unreachable by the pruning rule ...
    ("poses_switched", _I),  # ... or given up by set_target choosing another while they lived
    ("blocked_steps", _I),
    ("decisions", _I),
    ("a5_plans", _I),
    ("astar_plans", _I),
    ("evades", _I),
    # an imperfect robot (docs/realism.md)
    ("collisions", _I),  # times the true robot ran into the truth (a run of blocked steps is one)
    ("mover_collisions", _I),  # of those, times it ran into a mover
    ("was_blocked", _I),  # the last step was blocked
    ("false_markers", _I),  # markers placed where the truth has no reachable free space
    ("noise_slot", _I),  # the next unread slot of the noise drawn ahead
    ("scans_matched", _I),  # scans the matcher corrected the pose with
    ("cleared", _I),  # obstacle cells of G that later beams cleared
    ("hall_scans", _I),  # scans fused into the halls' map (``explorer.Halls``)
    ("hall_x", _F),  # the believed pose the last of them was fused at
    ("hall_y", _F),
    ("hall_theta", _F),
    ("match_tried", _I),  # scans handed to the matcher
    ("match_x", _F),  # the believed pose after the last of them
    ("match_y", _F),
    ("match_theta", _F),
], align=True)

#: the robot's settings in px and poses, with the explorer's options that the loop reads
LOOP_CONFIG = np.dtype([
    ("max_range", _F),  # mS (px)
    ("obstacle_dist", _F),  # mOd (px)
    ("radius", _F),
    ("speed", _F),  # px per pose at vM
    ("wheel_base", _F),
    ("reach", _F),  # a target within this distance is reached (px)
    ("turn_in_place", _F),  # heading error above which the robot turns in place (rad)
    ("cone", _F),  # half-angle of the obstacle cone (rad)
    ("stall_limit", _I),  # poses without progress before a replan
    ("max_plans", _I),
    ("search_step", _I),  # A5's pose step
    ("planner", _I),  # 0 A5 (A* fallback), 1 A*
    ("waypoint_reach", _F),
    ("evade_poses", _I),  # poses driven along the free side after an evasion turn
    ("end_on_empty", _I),  # an empty marker list ends the episode (MARS); 0 for goal-driven agents
    ("target_pose_cap", _I),  # poses one target may take before it is abandoned (0: no cap)
    ("prune_unreachable", _I),  # 1: drop markers that G shows the robot cannot reach (beyond the paper)
    ("local_blocks", _I),  # 1: an abandoned target blocks what G shows unreachable; 0: a disk (design §7)
    ("follow_replan", _I),  # 1: after a stall the A* replan is followed even with free access (design §7)
    # an imperfect robot (docs/realism.md): 0 is the paper's (ideal sensor, exact pose)
    ("realism", _I),  # 1: the noisy sensor, the fused map and the believed pose run
    ("sense_range", _F),  # the sensor's own range (px, >= max_range): the scan matcher reads returns out to it
    ("range_sd", _F),  # px
    ("range_share", _F),
    ("angle_sd", _F),  # rad
    ("dropout", _F),
    ("spurious", _F),
    ("guard_no_returns", _I),
    ("exact_walk", _I),  # the ideal sensor walks cell by cell (sensor.sense)
    ("exact_fuse", _I),  # the ideal sensor at the exact pose among movers: one walk (fusion.fuse_exact_scan)
    ("forward_on_seen", _I),  # routes planned on the truth among movers: a step into G's obstacles is refused too
    ("forward_on_returns", _I),  # among movers: a step that would put a return inside the robot's disc is refused
    ("wrap_beams", _I),  # the beams close a circle (a beam's neighbours wrap around)
    ("pose_mode", _I),  # index into odometry.POSE_MODES
    ("turn_per_turn", _F),
    ("turn_per_px", _F),
    ("forward_per_px", _F),
    ("forward_per_turn", _F),  # px per rad
    ("sideways_per_px", _F),
    ("match_every", _I),
    ("window_px", _F),
    ("window_rad", _F),
    ("step_px", _F),
    ("step_rad", _F),
    ("match_min_returns", _I),
    ("match_sigma_px", _F),
    ("prior_px", _F),
    ("prior_rad", _F),
    ("match_px", _F),  # a scan is matched once the belief has moved this far or turned match_rad (0: every scan)
    ("match_rad", _F),
    ("hall_speckle", _I),  # 1: a return with no neighbour on its wall is left out of the halls' map
    ("hall_beams", _I),  # a scan with fewer returns than this within max_range is fused into the halls' map (0: none)
], align=True)


def _records(dtype: np.dtype) -> np.ndarray:
    """One zeroed record in an array of one: what the kernels take (``[0]`` of it, inside the
    kernel, is the record they read by attribute) and what is kept and pickled."""
    return np.zeros(1, dtype=dtype)


def new_loop_state() -> np.ndarray:
    """A fresh episode state: no target, no marker, the initial rotation to run."""
    states = _records(LOOP_STATE)
    states[0]["target_id"] = -1
    states[0]["rotating"] = 1
    return states


def new_loop_config() -> np.ndarray:
    """Settings all zero, to fill; ``RobotConfig.loop_config`` fills one."""
    return _records(LOOP_CONFIG)


class RecordFields:
    """Python's view of the one record of ``records`` by attribute, as the kernels read it:
    ``fields.target_id`` reads and ``fields.poses = 0`` writes the record. ``fields_of`` makes one
    with a property per field over a one-element view of the array: numpy's own record attribute
    access costs ~2 us a read, and a decision makes dozens. A pickled one views its unpickled
    array again."""

    __slots__ = ("records", "_views")

    def __init__(self, records: np.ndarray):
        self.records = records
        self._views = tuple(records[name] for name in records.dtype.names)

    def __reduce__(self):
        return (fields_of, (self.records,))

    def __repr__(self) -> str:
        return f"{type(self).__name__}({dict((k, getattr(self, k).item()) for k in self.records.dtype.names)})"


def _field(i: int) -> property:
    def get(self):
        return self._views[i][0]

    def put(self, value):
        self._views[i][0] = value

    return property(get, put)


_FIELDS_CLASSES: dict[np.dtype, type] = {}


def fields_of(records: np.ndarray) -> RecordFields:
    """The ``RecordFields`` of an array of one record (``new_loop_state()``, ``loop_config``)."""
    if records.ndim != 1 or records.shape[0] != 1 or records.dtype.names is None:
        raise ValueError(f"fields_of needs an array of one record, got shape {records.shape} of {records.dtype}")
    cls = _FIELDS_CLASSES.get(records.dtype)
    if cls is None:
        props = {name: _field(i) for i, name in enumerate(records.dtype.names)}
        cls = type("LoopStateFields" if records.dtype == LOOP_STATE else "RecordFieldsOf", (RecordFields,),
                   {"__slots__": (), **props})
        _FIELDS_CLASSES[records.dtype] = cls
    return cls(records)


GOAL_ID = -2

# how a target ends (returned by the controller, booked by the explorer)
END_NONE = 0  # it has not (yet): keep driving
END_REACHED = 1
END_REMOVED = 2  # by A4: its region was seen before it was reached
END_ABANDONED = 3
END_PRUNED = 4  # G shows that the robot cannot reach it (the pruning rule)

# events returned by the pose loop
EV_DECISION = 0  # no target: a marker must be chosen
EV_DONE = 1  # the marker list is empty after the initial rotation
EV_BUDGET = 2  # the pose budget of this call ran out
EV_GROW = 3  # a buffer needs to grow before the next pose
EV_LOST = 4  # the believed pose left the map: the robot is lost (an imperfect robot only)
