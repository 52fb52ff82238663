"""Index names of the explorer's state vectors, shared by the controller and explorer kernels.

The pose loop runs in one compiled kernel; its scalar state lives in two small arrays, ``ints``
(int64: pose index, target, counters) and ``floats`` (float64: target position, distances), and
the robot's parameters in a third, ``params`` (packed by ``RobotConfig.kernel_params``), so that a
call carries everything across poses without a Python object: ``ints[state.TARGET_ID]`` is the
current target. Python code reads them through ``Explorer``'s properties. The arrays of the
loop travel in named bundles (``explorer.Rasters``, ``MarkerColumns``, ``PoseLog``,
``ScanBuffers``, ``Offsets``, ``Coverage``).
"""

# int64 state
K = 0  # index of the current pose (poses taken so far)
N_MARKERS = 1
NEXT_ID = 2
TARGET_ID = 3  # -1: no target; GOAL_ID: a point goal that is no marker
TARGET_BORN = 4  # pose index that saw the target (z of A5)
PATH_POS = 5  # next waypoint
PATH_ENDS_AT_TARGET = 6  # the path's end counts as reaching the target (A*)
DIRECT = 7  # a planned path was driven: go straight to the target
EVADE_PHASE = 8  # 0 none, 1 turning away, 2 driving along the free side
EVADE_TIMER = 9
EVADE_DIR = 10
PLANS = 11  # replans forced by a stall or a failed plan, for the current target
STALL = 12  # poses without progress towards the current goal
ROTATING = 13  # the initial 360 deg rotation is running
CREATED = 14
ABANDONED = 15
REACHED = 16
REMOVED_TARGETS = 17  # targets removed by A4 before they were reached
BLOCKED_STEPS = 18
DECISIONS = 19
FORCE_ASTAR = 20  # the next plan uses A* (after a stall)
A5_PLANS = 21
ASTAR_PLANS = 22
EVADES = 23
TARGET_END = 24  # how the last target ended: 1 reached, 2 removed by A4, 3 abandoned
ROUTES = 25  # paths planned for the current target, of any outcome
TARGET_POSES = 26  # poses spent on the current target so far
CAPPED = 27  # targets abandoned because they were pursued for the pose cap
POSES_REACHED = 28  # poses spent on targets that ended reached ...
POSES_REMOVED = 29  # ... removed by A4 ...
POSES_ABANDONED = 30  # ... abandoned (replans, paths or the pose cap) ...
POSES_PRUNED = 31  # ... dropped as unreachable by the pruning rule ...
POSES_SWITCHED = 32  # ... or given up by set_target choosing another while they lived
PRUNED = 33  # markers dropped as unreachable (the pruning rule), targets or not
N_INT = 34

# float64 state
TX = 0
TY = 1
BEST_DIST = 2
ROT_ACCUM = 3
PATH_PX = 4
N_FLOAT = 5

# float64 parameters
P_RANGE = 0
P_OBSTACLE = 1
P_RADIUS = 2
P_SPEED = 3  # px per pose at vM
P_WHEEL_BASE = 4
P_REACH = 5
P_TURN_IN_PLACE = 6  # rad
P_CONE = 7  # rad
P_STALL = 8
P_MAX_PLANS = 9
P_SEARCH_STEP = 10
P_PLANNER = 11  # 0 A5 (A* fallback), 1 A*
P_WAYPOINT_REACH = 12
P_EVADE_POSES = 13
P_STOP_EMPTY = 14  # an empty marker list ends the episode (MARS); 0 for goal-driven agents
P_TARGET_CAP = 15  # poses one target may take before it is abandoned (Algorithm 1's commitment)
P_PRUNE = 16  # 1: drop markers that G shows the robot cannot reach (beyond the paper)
N_PARAM = 17

GOAL_ID = -2

# target ends
END_NONE = 0  # no target has ended (yet)
END_REACHED = 1
END_REMOVED = 2
END_ABANDONED = 3
END_PRUNED = 4  # G shows that the robot cannot reach it (the pruning rule)

# events returned by the pose loop
EV_DECISION = 0  # no target: a marker must be chosen
EV_DONE = 1  # the marker list is empty after the initial rotation
EV_BUDGET = 2  # the pose budget of this call ran out
EV_GROW = 3  # a buffer needs to grow before the next pose
