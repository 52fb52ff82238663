"""Robot presets of the paper's Table 3, as dataclasses with overrides (SPEC §3, §10).

Lengths are in pixels, speeds in m/s (the paper's units) and converted with ``m2p``; one pose
lasts ``dt`` seconds. Values marked *default* in SPEC are ours, not the paper's: they are named
fields so that a run can change them.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

__all__ = ["RobotConfig", "PRESETS", "preset", "preset_names", "parse_overrides"]


@dataclass(frozen=True)
class RobotConfig:
    """Everything that defines the robot, its LiDAR and its MARS parameters."""

    name: str
    max_range: float  # mS, LiDAR range (px)
    obstacle_dist: float  # mOd, obstacle detection distance (px)
    m2p: float  # pixels per metre
    radius: float  # robot disk radius (px), *default*
    scan_deg: float = 180.0  # sR, field of view (deg)
    n_beams: int = 181  # nM
    v_initial: float = 0.01  # vL = vR of Table 3 (m/s), the wheels' speed at start
    v_max: float = 0.02  # vM (m/s): cruise speed and in-place rotation speed
    dt: float = 1.0  # seconds per pose, *default*
    wheel_base: float = 0.0  # L (px); 0 means 2 x radius
    gamma: float = 0.0  # minimum marker spacing (px); 0 means max_range / 4 *default*
    reach_radius: float = 0.0  # target reached within this (px); 0 means 2 x mOd *default*
    search_step: int = 10  # s of Algorithm A5 *default*
    obstacle_cone_deg: float = 25.0  # Sec. 4.4: readings within +-25 deg are checked
    turn_in_place_deg: float = 30.0  # heading error above which the robot turns in place
    max_plans: int = 3  # replans per target before it is abandoned, and 3x as many paths (SPEC §7)
    stall_poses: int = 0  # poses without progress before replanning; 0 means derived
    rho: int = 3  # tournament size *default*
    mu: float = 2.0  # A3 balance parameter *default*

    def __post_init__(self):
        for field in ("max_range", "obstacle_dist", "m2p", "radius", "scan_deg", "v_max", "dt"):
            value = getattr(self, field)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"preset {self.name!r}: {field} must be a positive number, got {value!r}")
        for field in ("v_initial", "wheel_base", "gamma", "reach_radius", "stall_poses", "mu"):
            value = getattr(self, field)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"preset {self.name!r}: {field} must be >= 0, got {value!r}")
        for field in ("n_beams", "search_step", "max_plans", "rho"):
            value = getattr(self, field)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"preset {self.name!r}: {field} must be an integer >= 1, got {value!r}")
        if self.scan_deg > 360:
            raise ValueError(f"preset {self.name!r}: scan_deg must be <= 360, got {self.scan_deg!r}")
        if self.radius >= self.obstacle_dist:
            raise ValueError(
                f"preset {self.name!r}: radius ({self.radius}) must be below obstacle_dist ({self.obstacle_dist})"
            )

    # Derived quantities, in pixels and poses.
    @property
    def speed_px(self) -> float:
        """Distance driven in one pose at vM (px)."""
        return self.v_max * self.m2p * self.dt

    @property
    def wheel_base_px(self) -> float:
        return self.wheel_base or 2.0 * self.radius

    @property
    def turn_rate(self) -> float:
        """Heading change in one pose when turning in place (rad): w = (vR - vL) / L."""
        return 2.0 * self.speed_px / self.wheel_base_px

    @property
    def gamma_px(self) -> float:
        return self.gamma or self.max_range / 4.0

    @property
    def reach_px(self) -> float:
        return self.reach_radius or 2.0 * self.obstacle_dist

    @property
    def stall_limit(self) -> int:
        """Poses without progress before a replan: three full turns plus driving 3 mOd."""
        if self.stall_poses:
            return int(self.stall_poses)
        return int(math.ceil(3 * 2 * math.pi / self.turn_rate + 3 * self.obstacle_dist / self.speed_px))

    def replace(self, **overrides) -> RobotConfig:
        """A copy with some fields changed; unknown names are an error that lists the known ones."""
        known = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"unknown preset parameter(s) {unknown}; known: {sorted(known)}")
        return dataclasses.replace(self, **overrides)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


PRESETS: dict[str, RobotConfig] = {
    "map1": RobotConfig(name="map1", max_range=150, obstacle_dist=15, m2p=30, radius=6),
    "map2": RobotConfig(name="map2", max_range=70, obstacle_dist=8, m2p=15, radius=4),
    "map3": RobotConfig(name="map3", max_range=25, obstacle_dist=6, m2p=5, radius=2),
}


def preset_names() -> list[str]:
    return sorted(PRESETS)


def preset(name: str | RobotConfig = "map1", **overrides) -> RobotConfig:
    """The preset ``name`` (map1, map2, map3) with ``overrides`` applied."""
    if isinstance(name, RobotConfig):
        base = name
    else:
        if name not in PRESETS:
            raise ValueError(f"unknown preset {name!r}; known presets: {preset_names()}")
        base = PRESETS[name]
    return base.replace(**overrides) if overrides else base


def parse_overrides(items: list[str]) -> dict:
    """``["max_range=70", "radius=3"]`` from a command line as a dict of numbers (or strings)."""
    out: dict = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        for cast in (int, float):
            try:
                out[key] = cast(value)
                break
            except ValueError:
                continue
        else:
            out[key] = value
    return out
