"""People walking through the map: the paper's named limit (Sec. 6, "highly dynamic environments").

The paper leaves dynamic worlds to future work and warns that a marker placed where a moving
obstacle later stands may never be reached. Movers put that to the test (docs/movers.md).

A mover is a disc that walks between waypoints along shortest paths over the truth's free space
and pauses at each, as the pedsim and arena-rosnav scenarios' pedestrians do. The waypoints are
``MoverConfig.waypoints`` cells drawn from the free space the robot starts in, with room for the
disc; each mover walks a route of them drawn ahead from the episode's ``np_random``. A mover keeps
clear of the robot: it waits where its next step would bring it within ``YIELD_MARGIN`` of the
robot's reach (its disc and one pose's drive), steps aside where the robot comes nearer, and takes
its next waypoint after ``GIVE_WAY_POSES`` poses of waiting. Movers pass through one another (no
social forces).

Sizes and speeds are given relative to the robot's (``radius`` in robot radii, speeds in shares of
its top speed), not in metres: the built-in maps carry their own scale (``RobotConfig.m2p``) and the
paper's robot drives 0.02 m per pose in it, so a pedestrian's 1 m/s would cross the map between two
scans. CrowdNav's humans are discs of the robot's radius at the robot's speed (0.3 m, 1 m/s).

The LiDAR sees a mover exactly (``disc_range``: a ray-disc test), the robot's motion is blocked by
one (a collision, counted), and the fused map marks it where it was seen and clears it where later
beams pass (``fusion.fuse``).
"""

from __future__ import annotations

import math
import numbers
from collections import namedtuple
from dataclasses import dataclass

import numpy as np

from ._jit import njit
from .config import named_preset, preset_key, replace_known
from .planning import geodesic_distance
from .raster import largest_component, neighbour
from .robot import collides

__all__ = ["MoverConfig", "MOVER_PRESETS", "mover_preset", "mover_names", "Crowd", "new_crowd", "no_crowd",
           "move_crowd", "disc_range", "touches_crowd", "YIELD_MARGIN", "GIVE_WAY_POSES", "WALL_MARGIN"]

#: a mover waits where its next step would come within this (px) of the robot's disc
YIELD_MARGIN = 1.0
#: ... and gives way (takes its next waypoint) after waiting this many poses
GIVE_WAY_POSES = 30
#: a mover's path keeps this much (px) more than its radius from the walls, so that it has room to
#: step aside from the robot (a person against a wall, met from the side, was run into)
WALL_MARGIN = 1.0
#: the route each mover walks, drawn ahead: this many waypoints, then it starts over
ROUTE_LENGTH = 64


@dataclass(frozen=True)
class MoverConfig:
    """How many people walk through the map, how big and how fast (see the module's docstring).

    ``count`` movers of ``radius`` robot radii walk at a speed drawn per mover from
    [``speed_min``, ``speed_max``] (shares of the robot's top speed) between ``waypoints`` shared
    waypoints, pausing [``pause_min``, ``pause_max``] poses at each. ``retry_blocked`` (off by
    default, the paper's rule) gives a marker abandoned where a mover stood a second chance: once
    the fused map shows its spot reachable again, the marker returns to the list."""

    name: str
    count: int = 0
    radius: float = 1.0
    speed_min: float = 0.5
    speed_max: float = 1.0
    pause_min: int = 0
    pause_max: int = 100
    waypoints: int = 12
    retry_blocked: bool = False

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"movers name must be a non-empty string, got {self.name!r}")
        for f in ("count", "pause_min", "pause_max", "waypoints"):
            value = getattr(self, f)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 0:
                raise ValueError(f"movers {self.name!r}: {f} must be an integer >= 0, got {value!r}")
            object.__setattr__(self, f, int(value))
        for f in ("radius", "speed_min", "speed_max"):
            value = getattr(self, f)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
                raise ValueError(f"movers {self.name!r}: {f} must be a finite number, got {value!r}")
            object.__setattr__(self, f, float(value))
        if not isinstance(self.retry_blocked, (bool, np.bool_)):
            raise ValueError(f"movers {self.name!r}: retry_blocked must be True or False, got {self.retry_blocked!r}")
        object.__setattr__(self, "retry_blocked", bool(self.retry_blocked))
        if not self.radius > 0:
            raise ValueError(f"movers {self.name!r}: radius must be > 0 (robot radii), got {self.radius!r}")
        if not 0 < self.speed_min <= self.speed_max:
            raise ValueError(f"movers {self.name!r}: speeds must satisfy 0 < speed_min <= speed_max, "
                             f"got speed_min={self.speed_min!r}, speed_max={self.speed_max!r}")
        if self.speed_max > 2.0:
            raise ValueError(f"movers {self.name!r}: speed_max must be at most 2 (twice the robot's top speed), "
                             f"got {self.speed_max!r}")
        if self.pause_min > self.pause_max:
            raise ValueError(f"movers {self.name!r}: pauses must satisfy pause_min <= pause_max, "
                             f"got pause_min={self.pause_min!r}, pause_max={self.pause_max!r}")
        if self.count > 0 and self.waypoints < 2:
            raise ValueError(f"movers {self.name!r}: waypoints must be >= 2 to walk between, got {self.waypoints!r}")

    @property
    def static(self) -> bool:
        """No mover: the paper's frozen world."""
        return self.count == 0

    def replace(self, **overrides) -> MoverConfig:
        """A copy with some fields changed; unknown names are an error that lists the known ones."""
        return replace_known(self, "movers", overrides)

    def key(self) -> str:
        """The movers as they go into a run's key: the preset's name, or every changed field."""
        return preset_key(self, MOVER_PRESETS)


#: ``static`` is the paper's world (no mover, the default); ``office`` a few people who stop at
#: desks and doors; ``crowd`` tens of people on the move (pedsim's and arena-rosnav's crowded
#: scenarios run 10-40 pedestrians)
MOVER_PRESETS: dict[str, MoverConfig] = {
    "static": MoverConfig("static"),
    "office": MoverConfig("office", count=4, speed_min=0.5, speed_max=1.0, pause_min=50, pause_max=300),
    "crowd": MoverConfig("crowd", count=30, speed_min=0.5, speed_max=1.0, pause_min=0, pause_max=60,
                         waypoints=24),
}


def mover_names() -> list[str]:
    return list(MOVER_PRESETS)


def mover_preset(name: str | MoverConfig = "static", /, **overrides) -> MoverConfig:
    """The movers preset ``name`` with ``overrides`` applied (``mover_preset("office", count=8)``)."""
    return named_preset(MOVER_PRESETS, name, MoverConfig, "movers preset", overrides)


#: the movers of an episode, column by column: position (px), radius (px, one for all), speed (px
#: per pose), poses left to pause, poses waited for the robot, the route (waypoint indices and the
#: pause at each, ``ROUTE_LENGTH`` per mover) and where each is on it, the waypoints' cells, and per
#: waypoint the next step towards it from every cell (an 8-neighbour index, -1: none)
Crowd = namedtuple("Crowd", "x y radius speed pause waited route pauses leg waypoint_x waypoint_y next_hop")


def no_crowd() -> Crowd:
    """The static world: no mover (the kernels' loops over movers do nothing)."""
    e = np.zeros(0)
    i = np.zeros(0, dtype=np.int64)
    return Crowd(e, e.copy(), 0.0, e.copy(), i, i.copy(), np.zeros((0, 1), np.int64), np.zeros((0, 1), np.int64),
                 i.copy(), i.copy(), i.copy(), np.zeros((0, 1, 1), np.int8))


@njit
def _next_hops(distance, passable):
    """Per cell, the 8-neighbour (``raster.neighbour`` index) whose path distance to the waypoint
    is least, or -1 (the waypoint itself, or no path)."""
    h, w = distance.shape
    hop = np.full((h, w), -1, dtype=np.int8)
    for y in range(h):
        for x in range(w):
            d = distance[y, x]
            if not passable[y, x] or not d < np.inf:
                continue
            best = d
            for nb in range(8):
                nx, ny, inside = neighbour(x, y, nb, w, h)
                if inside and passable[ny, nx] and distance[ny, nx] < best:
                    best = distance[ny, nx]
                    hop[y, x] = nb
    return hop


def new_crowd(config: MoverConfig, free: np.ndarray, edt: np.ndarray, robot_x: float, robot_y: float,
              robot_radius: float, robot_speed: float, rng: np.random.Generator, map_name: str = "map") -> Crowd:
    """The movers of one episode, drawn from ``rng``: waypoints in the free space the robot starts
    in (4-connected, with room for a mover's disc), starts off the robot, routes and speeds.
    More movers than the free space can hold (their discs over a tenth of it) is a ValueError."""
    if config.static:
        return no_crowd()
    radius = config.radius * robot_radius
    # the robot starts in the largest free component; a mover walks where its disc fits with
    # ``WALL_MARGIN`` to spare (room to step aside from the robot), in the part nearest the robot
    room = _component_of(largest_component(free) & (edt > radius + WALL_MARGIN), robot_x, robot_y)
    cells = np.argwhere(room)
    capacity = int(0.1 * cells.shape[0] / (math.pi * radius * radius))
    if config.count > capacity:
        raise ValueError(f"movers {config.name!r}: {config.count} movers of radius {radius:g} px do not fit map "
                         f"{map_name!r} (its free space holds at most {capacity} at a tenth of it covered)")
    if cells.shape[0] < config.waypoints:
        raise ValueError(f"movers {config.name!r}: map {map_name!r} has {cells.shape[0]} cells with room for "
                         f"a mover, fewer than its {config.waypoints} waypoints")
    picks = cells[rng.choice(cells.shape[0], size=config.waypoints, replace=False)]
    wy = picks[:, 0].astype(np.int64)
    wx = picks[:, 1].astype(np.int64)
    hops = np.empty((config.waypoints,) + free.shape, dtype=np.int8)
    for j in range(config.waypoints):
        hops[j] = _next_hops(geodesic_distance(room, int(wx[j]), int(wy[j])), room)
    clear = (robot_radius + radius + YIELD_MARGIN + 2.0 * robot_speed) ** 2
    away = cells[((cells[:, 1] + 0.5 - robot_x) ** 2 + (cells[:, 0] + 0.5 - robot_y) ** 2) > clear]
    if away.shape[0] < config.count:
        raise ValueError(f"movers {config.name!r}: map {map_name!r} has no room for {config.count} movers "
                         "away from the robot's start")
    starts = away[rng.choice(away.shape[0], size=config.count, replace=False)]
    n = config.count
    route = rng.integers(0, config.waypoints, size=(n, ROUTE_LENGTH))
    for i in range(n):  # no leg from a waypoint to itself
        for k in range(1, ROUTE_LENGTH):
            if route[i, k] == route[i, k - 1]:
                route[i, k] = (route[i, k] + 1) % config.waypoints
    pauses = rng.integers(config.pause_min, config.pause_max + 1, size=(n, ROUTE_LENGTH))
    speed = rng.uniform(config.speed_min, config.speed_max, size=n) * robot_speed
    return Crowd(starts[:, 1] + 0.5, starts[:, 0] + 0.5, float(radius), speed, np.zeros(n, np.int64),
                 np.zeros(n, np.int64), route.astype(np.int64), pauses.astype(np.int64), np.zeros(n, np.int64),
                 wx, wy, hops)


def _component_of(mask: np.ndarray, x: float, y: float) -> np.ndarray:
    """The 4-connected component of ``mask`` nearest (x, y) (its own where (x, y) lies in one)."""
    import cv2

    n, labels = cv2.connectedComponents(mask.view(np.uint8), connectivity=4)
    label = labels[int(y), int(x)]
    if label == 0:
        ys, xs = np.nonzero(mask)
        if xs.size == 0:
            return mask
        k = int(np.argmin((xs + 0.5 - x) ** 2 + (ys + 0.5 - y) ** 2))
        label = labels[ys[k], xs[k]]
    return labels == label


@njit
def touches_crowd(crowd_x, crowd_y, crowd_radius, x, y, radius):
    """Whether a disc of ``radius`` at (x, y) overlaps a mover."""
    reach = radius + crowd_radius
    for i in range(crowd_x.shape[0]):
        dx = crowd_x[i] - x
        dy = crowd_y[i] - y
        if dx * dx + dy * dy < reach * reach:
            return True
    return False


@njit
def move_crowd(x, y, radius, speed, pause, waited, route, pauses, leg, waypoint_x, waypoint_y, next_hop, truth, edt,
               robot_x, robot_y, robot_radius, robot_speed):
    """One pose of every mover: a paused one waits; a walking one steps ``speed`` px along the
    shortest path to its waypoint (``next_hop``), pausing on arrival; one whose step would come
    within ``YIELD_MARGIN`` of the robot's reach (its radius and one pose's drive: the robot moves
    after the movers) waits, and takes its next waypoint after ``GIVE_WAY_POSES``; one the robot
    came nearer than that, walking or paused, steps aside (``_step_aside``), at the robot's speed
    where its own is less; one cornered there walks on along its path, paused or not, where that
    takes it farther from the robot (else a robot and a person in a corner would wait on each other
    for ever)."""
    h = next_hop.shape[1]
    w = next_hop.shape[2]
    keep = robot_radius + robot_speed + radius + YIELD_MARGIN
    for i in range(x.shape[0]):
        j = route[i, leg[i]]
        near2 = (x[i] - robot_x) ** 2 + (y[i] - robot_y) ** 2
        cornered = False
        if near2 < keep * keep:  # the robot came near: make room
            # a person the robot comes at hurries aside, as fast as the robot drives if need be
            if _step_aside(x, y, i, max(speed[i], robot_speed), truth, edt, radius, robot_x, robot_y, keep):
                continue
            cornered = True  # no step aside takes it farther off: it walks on if its path does
        if pause[i] > 0 and not cornered:
            pause[i] -= 1
            continue
        gx = waypoint_x[j] + 0.5
        gy = waypoint_y[j] + 0.5
        left = speed[i]
        nx = x[i]
        ny = y[i]
        arrived = False
        for _ in range(4):  # a step may cross a cell centre or two
            cx = int(math.floor(nx))
            cy = int(math.floor(ny))
            hop = next_hop[j, cy, cx] if 0 <= cx < w and 0 <= cy < h else -1
            at_goal = cx == waypoint_x[j] and cy == waypoint_y[j]
            if hop < 0 and not at_goal:
                # a diagonal step grazed a cell with less room than the disc: back to the path
                hop = _back_to_path(next_hop[j], cx, cy, waypoint_x[j], waypoint_y[j])
                if hop < 0:
                    break
            if at_goal:  # in the waypoint's cell: straight for its centre
                tx = gx
                ty = gy
            else:
                hx, hy, _ = neighbour(cx, cy, hop, w, h)
                tx = hx + 0.5
                ty = hy + 0.5
            dx = tx - nx
            dy = ty - ny
            d = math.hypot(dx, dy)
            if d <= left:
                nx = tx
                ny = ty
                left -= d
                if at_goal:
                    arrived = True
                    break
                if left <= 1e-9:
                    break
            else:
                nx += dx / d * left
                ny += dy / d * left
                break
        rdx = nx - robot_x
        rdy = ny - robot_y
        if rdx * rdx + rdy * rdy < keep * keep and not (cornered and rdx * rdx + rdy * rdy > near2):
            waited[i] += 1  # yield to the robot
            if waited[i] >= GIVE_WAY_POSES:
                waited[i] = 0
                leg[i] = (leg[i] + 1) % route.shape[1]
            continue
        waited[i] = 0
        x[i] = nx
        y[i] = ny
        if arrived:
            pause[i] = pauses[i, leg[i]]
            leg[i] = (leg[i] + 1) % route.shape[1]


@njit
def _back_to_path(hops, cx, cy, wx, wy):
    """The 8-neighbour of cell (cx, cy) that lies on a path to the waypoint (wx, wy), or -1."""
    h, w = hops.shape
    for nb in range(8):
        nx, ny, inside = neighbour(cx, cy, nb, w, h)
        if inside and (hops[ny, nx] >= 0 or (nx == wx and ny == wy)):
            return nb
    return -1


#: a mover steps aside in one of this many directions around it
_ASIDE_DIRECTIONS = 16


@njit
def _step_aside(x, y, i, step, truth, edt, radius, robot_x, robot_y, keep):
    """Mover ``i`` stands nearer the robot than ``keep``: it steps by ``step`` in whichever of
    ``_ASIDE_DIRECTIONS`` directions takes it farthest from the robot with its disc clear of the
    walls (no obstacle cell's centre within ``radius``, the robot's own rule: ``robot.collides``),
    so that a person against a wall slides along it rather than stand in the robot's way. Returns
    whether it stepped (a cornered one walks on along its path where that leads away). Off its
    path afterwards, it steps back onto it from a cell beside it (``_back_to_path``)."""
    dx = x[i] - robot_x
    dy = y[i] - robot_y
    best = dx * dx + dy * dy
    if best >= keep * keep or best == 0.0:
        return False
    away = math.atan2(dy, dx)
    bx = x[i]
    by = y[i]
    for k in range(_ASIDE_DIRECTIONS):
        # straight away first, then ever wider to either side: a tie goes to the straighter step
        turn = ((k + 1) // 2) * (2.0 * math.pi / _ASIDE_DIRECTIONS) * (1.0 if k % 2 == 1 else -1.0)
        nx = x[i] + math.cos(away + turn) * step
        ny = y[i] + math.sin(away + turn) * step
        d = (nx - robot_x) ** 2 + (ny - robot_y) ** 2
        if d > best + 1e-12 and not collides(truth, edt, nx, ny, radius):
            best = d
            bx = nx
            by = ny
    moved = bx != x[i] or by != y[i]
    x[i] = bx
    y[i] = by
    return moved


@njit
def disc_range(crowd_x, crowd_y, crowd_radius, x, y, angle, limit):
    """The distance along the ray from (x, y) at ``angle`` to the first mover's disc, if nearer
    than ``limit``; else ``limit`` (exact for a disc: the ray-circle intersection)."""
    dx = math.cos(angle)
    dy = math.sin(angle)
    r2 = crowd_radius * crowd_radius
    best = limit
    for i in range(crowd_x.shape[0]):
        ox = crowd_x[i] - x
        oy = crowd_y[i] - y
        along = ox * dx + oy * dy
        if along <= 0.0 or along - crowd_radius >= best:
            continue
        across2 = ox * ox + oy * oy - along * along
        if across2 >= r2:
            continue
        t = along - math.sqrt(r2 - across2)
        if 0.0 <= t < best:
            best = t
    return best
