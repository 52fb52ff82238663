"""Where the robot believes it is: exact, dead-reckoned from noisy wheel odometry, or odometry
corrected by scan matching (docs/realism.md; the paper's robot knows its pose exactly).

The odometry error is Probabilistic Robotics' odometry motion model (Thrun, Burgard, Fox 2005,
Table 5.6) with standard deviations linear in the motion, as GMapping's srr/srt/str/stt are: one
pose's true motion, a turn ``rot1`` onto the direction driven, a translation ``trans`` and a turn
``rot2``, is reported as

    rot1' = rot1 + N(0, turn_per_turn |rot1| + turn_per_metre trans)
    trans' = trans + N(0, forward_per_metre trans + forward_per_turn (|rot1| + |rot2|))
    rot2' = rot2 + N(0, turn_per_turn |rot2| + turn_per_metre trans)

with a sideways slip N(0, sideways_per_metre trans) across the direction driven, and the belief
integrates the reported motion. The error of each pose is independent, so the belief drifts as a
random walk (its spread grows with the square root of the distance) and its heading error turns
into a position error that grows faster still. A translation blocked by an obstacle is not
reported: the wheels stall. The true motion is the commanded one, as before.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass

import numpy as np

from ._jit import njit
from .config import named_preset, preset_key, replace_known

__all__ = ["PoseConfig", "POSE_MODES", "POSE_PRESETS", "pose_preset", "pose_names", "odometry_step",
           "propagate_covariance", "moved_or_turned", "NORMALS_PER_POSE"]

#: how the robot knows its pose: the truth; dead reckoning; odometry corrected by scan matching
POSE_MODES = ("exact", "odometry", "matched")
#: the noise one pose's odometry draws
NORMALS_PER_POSE = 4


@dataclass(frozen=True)
class PoseConfig:
    """How the robot's believed pose is kept (``mode``, one of ``POSE_MODES``), the odometry's
    error (see the module docstring; metres and radians, per metre driven and per radian turned)
    and the scan matcher's (``scan_matching``): every ``match_every`` poses (and, where
    ``match_px`` and ``match_deg`` are > 0, only once the belief has moved or turned that much
    since the last match, as Karto's minimum travel does), Gauss-Newton on the
    returns' distances to G's boundary, each of sd ``match_sigma_px`` (the map's own, a cell's
    quantisation) on top of the sensor's; the prior is the odometry's covariance widened by
    ``prior_px`` / ``prior_deg``; a poor fit falls back to a lattice over +-``window_px`` and
    +-``window_deg`` at ``step_px`` / ``step_deg``. A scan with fewer than ``hall_share`` of its
    beams returning within the robot's range (a hall) is also fused, for the matcher alone, out to
    the return that makes up the share, its far walls drawn (``fusion.hall_reach``; 0: never);
    with ``hall_speckle`` a return with no neighbour on its wall is left out of it (the simulator's
    halls' map only: a replay walks a hall's beams from the pose, so later beams clear a speck)."""

    name: str
    mode: str = "exact"
    turn_per_turn: float = 0.05  # rad per rad turned (alpha1)
    turn_per_metre: float = 0.02  # rad per m driven (alpha2)
    forward_per_metre: float = 0.05  # m per m driven (alpha3)
    forward_per_turn: float = 0.0  # m per rad turned (alpha4)
    sideways_per_metre: float = 0.01  # m per m driven
    match_every: int = 1
    window_px: float = 1.0
    window_deg: float = 1.0
    step_px: float = 0.5
    step_deg: float = 0.25
    match_sigma_px: float = 0.3
    prior_px: float = 0.01
    prior_deg: float = 0.03  # chosen on generated maps (docs/realism.md, fourth pass)
    hall_share: float = 0.5  # chosen on generated maps (docs/realism.md, fifth pass)
    hall_speckle: bool = False  # tried on generated maps, not the default (docs/realism.md, seventh pass)
    match_px: float = 0.0  # (with match_deg) tried on generated maps, not the default (seventh pass)
    match_deg: float = 0.0

    def __post_init__(self):
        if self.mode not in POSE_MODES:
            raise ValueError(f"pose {self.name!r}: mode must be one of {list(POSE_MODES)}, got {self.mode!r}")
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name in ("name", "mode"):
                continue
            if f.name == "hall_speckle":
                if not isinstance(value, (bool, np.bool_)):
                    raise ValueError(f"pose {self.name!r}: hall_speckle must be True or False, got {value!r}")
                object.__setattr__(self, f.name, bool(value))
                continue
            if f.name == "match_every":
                if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
                    raise ValueError(f"pose {self.name!r}: match_every must be an integer >= 1, got {value!r}")
                object.__setattr__(self, f.name, int(value))
                continue
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value) or value < 0:
                raise ValueError(f"pose {self.name!r}: {f.name} must be a number >= 0, got {value!r}")
            object.__setattr__(self, f.name, float(value))
        if self.hall_share > 1.0:
            raise ValueError(f"pose {self.name!r}: hall_share must be a share of a scan's beams in [0, 1] (0: never), "
                             f"got {self.hall_share!r}")
        if (self.match_px > 0) != (self.match_deg > 0):
            raise ValueError(f"pose {self.name!r}: match_px and match_deg gate the matcher together: give both > 0, "
                             f"or both 0 to match every scan; got match_px={self.match_px!r}, "
                             f"match_deg={self.match_deg!r}")
        for f in ("step_px", "step_deg", "match_sigma_px", "prior_px", "prior_deg"):
            if getattr(self, f) <= 0:
                raise ValueError(f"pose {self.name!r}: {f} must be > 0, got {getattr(self, f)!r}")

    @property
    def exact(self) -> bool:
        return self.mode == "exact"

    def replace(self, **overrides) -> PoseConfig:
        return replace_known(self, "pose", overrides)

    def key(self) -> str:
        """The pose setting as it goes into a run's key: the preset's name, or the fields changed."""
        return preset_key(self, POSE_PRESETS)


#: a gyro's heading error, per radian turned (the ``*_gyro`` presets)
GYRO_TURN_PER_TURN = 0.005
#: the odometry figures (ours: 5 % of distance, 5 % of turn, 0.02 rad per metre) are those the
#: replay issue names; Stage's default odom_error is 3 % / 3 % / 5 % of x, y and heading
POSE_PRESETS: dict[str, PoseConfig] = {
    "exact": PoseConfig("exact"),
    "odometry": PoseConfig("odometry", mode="odometry"),
    "matched": PoseConfig("matched", mode="matched"),
    # the heading from a gyro instead of the wheels, as a TurtleBot3's firmware takes it from its
    # IMU: 0.5 % of each turn (ours: a calibrated MEMS gyro's scale error; an uncalibrated one's
    # datasheet tolerance is a few per cent), the rest as above
    "odometry_gyro": PoseConfig("odometry_gyro", mode="odometry", turn_per_turn=GYRO_TURN_PER_TURN),
    "matched_gyro": PoseConfig("matched_gyro", mode="matched", turn_per_turn=GYRO_TURN_PER_TURN),
}


def pose_names() -> list[str]:
    return list(POSE_PRESETS)


def pose_preset(name: str | PoseConfig = "exact", /, **overrides) -> PoseConfig:
    """The pose preset ``name`` (``POSE_MODES``) with ``overrides`` applied."""
    return named_preset(POSE_PRESETS, name, PoseConfig, "pose setting", overrides)


@njit(inline="always")
def moved_or_turned(x, y, theta, x0, y0, theta0, px, rad):
    """Whether the pose (x, y, theta) lies ``px`` or more from (x0, y0), or has turned ``rad`` or
    more from theta0: the gate of a scan fused into the halls' map and of a match (``PoseConfig``)."""
    return (math.hypot(x - x0, y - y0) >= px
            or abs(math.atan2(math.sin(theta - theta0), math.cos(theta - theta0))) >= rad)


@njit
def odometry_step(bx, by, btheta, trans, rot1, rot2, turn_per_turn, turn_per_px, forward_per_px,
                  forward_per_turn_px, sideways_per_px, normals, first):
    """The believed pose after one pose's motion (``rot1``, ``trans`` px, ``rot2``) is reported with
    the error of the module docstring; ``normals[first:first + NORMALS_PER_POSE]`` is its noise."""
    i = first
    a1 = abs(rot1)
    a2 = abs(rot2)
    r1 = rot1 + (turn_per_turn * a1 + turn_per_px * trans) * normals[i]
    t = trans + (forward_per_px * trans + forward_per_turn_px * (a1 + a2)) * normals[i + 1]
    r2 = rot2 + (turn_per_turn * a2 + turn_per_px * trans) * normals[i + 2]
    s = sideways_per_px * trans * normals[i + 3]
    heading = btheta + r1
    nx = bx + t * math.cos(heading) - s * math.sin(heading)
    ny = by + t * math.sin(heading) + s * math.cos(heading)
    nth = heading + r2
    return nx, ny, math.atan2(math.sin(nth), math.cos(nth))


@njit
def propagate_covariance(cov, btheta, trans, rot, turn_per_turn, turn_per_px, forward_per_px, forward_per_turn_px,
                         sideways_per_px):
    """The belief's covariance ``cov`` (3 x 3: x, y, theta; px and rad) after one pose's motion of
    ``trans`` px and a turn ``rot`` from heading ``btheta``, in place: ``F cov F^T + Q`` with the
    motion's Jacobian F and the model's own variances Q (the module docstring), as an EKF's
    prediction step. The scan matcher reads it as its prior (``scan_matching.match_scan``)."""
    c = math.cos(btheta)
    s = math.sin(btheta)
    fx = -trans * s  # d(x)/d(theta)
    fy = trans * c  # d(y)/d(theta)
    # F cov F^T, F = [[1, 0, fx], [0, 1, fy], [0, 0, 1]]
    c02 = cov[0, 2] + fx * cov[2, 2]
    c12 = cov[1, 2] + fy * cov[2, 2]
    c00 = cov[0, 0] + 2.0 * fx * cov[0, 2] + fx * fx * cov[2, 2]
    c11 = cov[1, 1] + 2.0 * fy * cov[1, 2] + fy * fy * cov[2, 2]
    c01 = cov[0, 1] + fx * cov[1, 2] + fy * cov[0, 2] + fx * fy * cov[2, 2]
    a = abs(rot)
    var_forward = (forward_per_px * trans + forward_per_turn_px * a) ** 2
    var_side = (sideways_per_px * trans) ** 2
    # the turn before the translation (rot1 = 0 here) and the one after it, as odometry_step draws them
    var_turn = (turn_per_px * trans) ** 2 + (turn_per_turn * a + turn_per_px * trans) ** 2
    cov[0, 0] = c00 + c * c * var_forward + s * s * var_side
    cov[1, 1] = c11 + s * s * var_forward + c * c * var_side
    cov[0, 1] = c01 + c * s * (var_forward - var_side)
    cov[1, 0] = cov[0, 1]
    cov[0, 2] = c02
    cov[2, 0] = c02
    cov[1, 2] = c12
    cov[2, 1] = c12
    cov[2, 2] = cov[2, 2] + var_turn
