"""Robot presets of the paper's Table 3, as dataclasses with overrides (design §3, §10).

Lengths are in pixels, speeds in m/s (the paper's units) and converted with ``m2p``; one pose
lasts ``dt`` seconds. Values marked *default* (docs/design.md: *ours*) are ours, not the paper's: they are named
fields so that a run can change them.

Table 3's initial wheel speed (vL = vR = 0.01 m/s) is not a field: the simulated robot drives at
vM or turns in place from its first pose, so nothing would read it. The selection rules' own
parameters (the tournament size rho, A3's mu, ttr's turn weight) belong to the agents, not here.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass

import numpy as np

from . import state

__all__ = ["RobotConfig", "PRESETS", "DEFAULT_PRESET", "preset", "preset_names", "default_preset_name",
           "parse_overrides", "parse_value"]

#: the preset of every map that is not one of the built-in map1-3 (see ``default_preset_name``)
DEFAULT_PRESET = "map2"
#: parameters of the selection rules, which the agents hold (``agents.make("mst", rho=5)``); the
#: robot has none of them, and a robot override of one is refused with a pointer to the agent
AGENT_PARAMETERS = ("rho", "mu", "turn_weight")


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
    v_max: float = 0.02  # vM (m/s): cruise speed and in-place rotation speed
    dt: float = 1.0  # seconds per pose, *default*
    wheel_base: float = 0.0  # L (px); 0 means 2 x radius
    gamma: float = 0.0  # minimum marker spacing (px); 0 means max_range / 4 *default*
    reach_radius: float = 0.0  # target reached within this (px); 0 means 2 x mOd *default*
    search_step: int = 10  # s of Algorithm A5 *default*
    obstacle_cone_deg: float = 25.0  # Sec. 4.4: readings within +-25 deg are checked
    turn_in_place_deg: float = 30.0  # heading error above which the robot turns in place
    max_plans: int = 3  # replans per target before it is abandoned, and 3x as many paths (design §7)
    stall_poses: int = 0  # poses without progress before replanning; 0 means derived

    def __post_init__(self):
        # numpy scalars are welcome (they come from arrays and sweeps); they are stored as Python
        # numbers, so that the config prints, compares and hashes as plain values
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "name" or isinstance(value, bool):
                continue
            if isinstance(value, numbers.Integral) and f.type in ("int", int):
                object.__setattr__(self, f.name, int(value))
            elif isinstance(value, numbers.Real) and f.type in ("float", float):
                object.__setattr__(self, f.name, float(value))
        for field in ("max_range", "obstacle_dist", "m2p", "radius", "scan_deg", "v_max", "dt"):
            value = getattr(self, field)
            if not (isinstance(value, float) and math.isfinite(value) and value > 0):
                raise ValueError(f"preset {self.name!r}: {field} must be a positive number, got {value!r}")
        for field in ("wheel_base", "gamma", "reach_radius", "turn_in_place_deg", "obstacle_cone_deg"):
            value = getattr(self, field)
            if not (isinstance(value, float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"preset {self.name!r}: {field} must be a number >= 0, got {value!r}")
        for field in ("n_beams", "search_step", "max_plans"):
            value = getattr(self, field)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"preset {self.name!r}: {field} must be an integer >= 1, got {value!r}")
        if not isinstance(self.stall_poses, int) or isinstance(self.stall_poses, bool) or self.stall_poses < 0:
            raise ValueError(f"preset {self.name!r}: stall_poses must be an integer >= 0, got {self.stall_poses!r}")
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

    def loop_config(self, planner_index: int, end_on_empty: bool, target_pose_cap: int,
                    prune: bool, local_blocks: bool = True, follow_replan: bool = False) -> np.ndarray:
        """The robot's settings in px and poses as the pose-loop kernels read them (a
        ``state.LOOP_CONFIG`` record: ``cfg.max_range``, ``cfg.radius``, ...), with the explorer's
        options that the loop reads; an array of one record, ``[0]`` the record."""
        records = state.new_loop_config()
        cfg = records[0]
        cfg["max_range"] = self.max_range
        cfg["obstacle_dist"] = self.obstacle_dist
        cfg["radius"] = self.radius
        cfg["speed"] = self.speed_px
        cfg["wheel_base"] = self.wheel_base_px
        cfg["reach"] = self.reach_px
        cfg["turn_in_place"] = math.radians(self.turn_in_place_deg)
        cfg["cone"] = math.radians(self.obstacle_cone_deg)
        cfg["stall_limit"] = self.stall_limit
        cfg["max_plans"] = self.max_plans
        cfg["search_step"] = self.search_step
        cfg["planner"] = planner_index
        cfg["waypoint_reach"] = max(1.0, 2.0 * self.speed_px)
        cfg["evade_poses"] = math.ceil(self.obstacle_dist / self.speed_px)
        cfg["end_on_empty"] = 1 if end_on_empty else 0
        cfg["target_pose_cap"] = target_pose_cap
        cfg["prune_unreachable"] = 1 if prune else 0
        cfg["local_blocks"] = 1 if local_blocks else 0
        cfg["follow_replan"] = 1 if follow_replan else 0
        return records

    def replace(self, **overrides) -> RobotConfig:
        """A copy with some fields changed; unknown names are an error that lists the known ones."""
        known = {f.name for f in dataclasses.fields(self)} - {"name"}
        if "name" in overrides:
            raise ValueError(f"'name' is the preset's own name, not a robot setting: choose a preset by name "
                             f"(--preset, preset=...; known: {preset_names()}) and change its settings, "
                             f"one of {sorted(known)}")
        unknown = sorted(set(overrides) - known)
        agent_side = [k for k in unknown if k in AGENT_PARAMETERS]
        if agent_side:
            raise ValueError(f"{agent_side} belong to the agent, not the robot: give them to the agent, "
                             f"e.g. agents.make('mst', rho=5) or eval.py --agents mst:rho=5")
        if unknown:
            raise ValueError(f"unknown preset parameter(s) {unknown}; known: {sorted(known)}")
        return dataclasses.replace(self, **overrides)


PRESETS: dict[str, RobotConfig] = {
    "map1": RobotConfig(name="map1", max_range=150, obstacle_dist=15, m2p=30, radius=6),
    "map2": RobotConfig(name="map2", max_range=70, obstacle_dist=8, m2p=15, radius=4),
    "map3": RobotConfig(name="map3", max_range=25, obstacle_dist=6, m2p=5, radius=2),
}


def preset_names() -> list[str]:
    return sorted(PRESETS)


def named_preset(presets: dict, name, kind: type, what: str, overrides: dict):
    """``presets[name]`` (or ``name`` itself where it is a ``kind`` already) with ``overrides``
    applied by its ``replace``; an unknown name is a ValueError that names it as ``what`` and lists
    the known ones. The robot's, the sensor's and the pose's presets are looked up so."""
    if isinstance(name, kind):
        base = name
    else:
        if name not in presets:
            raise ValueError(f"unknown {what} {name!r}; known: {sorted(presets)}")
        base = presets[name]
    return base.replace(**overrides) if overrides else base


def replace_known(config, what: str, overrides: dict):
    """A copy of the dataclass ``config`` with ``overrides``; a name it has no field of (or its own
    ``name``) is a ValueError that lists the known ones."""
    known = {f.name for f in dataclasses.fields(config)} - {"name"}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"unknown {what} parameter(s) {unknown}; known: {sorted(known)}")
    return dataclasses.replace(config, **overrides)


def preset_key(config, presets: dict, value=str) -> str:
    """A config as it goes into a run's key: its preset's name where it is that preset, else the
    name with every field that differs from it (each written by ``value``). The sensor's, the
    pose's and the movers' settings are keyed so."""
    base = presets.get(config.name)
    if base == config:
        return config.name
    changed = [f"{f.name}={value(getattr(config, f.name))}" for f in dataclasses.fields(config)
               if f.name != "name" and (base is None or getattr(base, f.name) != getattr(config, f.name))]
    return f"{config.name}(" + ",".join(changed) + ")"


def preset(name: str | RobotConfig = "map1", /, **overrides) -> RobotConfig:
    """The preset ``name`` (map1, map2, map3) with ``overrides`` applied."""
    return named_preset(PRESETS, name, RobotConfig, "preset", overrides)


def default_preset_name(builtin_name: str | None) -> str:
    """The one rule that gives a map its robot: a built-in map (recognised by its pixels, whatever
    its file is called: ``World.builtin_name``) takes its own preset of Table 3; every other map
    takes ``DEFAULT_PRESET`` (map2, the middle robot: 70 px range, 4 px radius), which suits maps
    of a few hundred pixels a side. The env, the run CLI and eval.py all use it."""
    return builtin_name if builtin_name in PRESETS else DEFAULT_PRESET


def parse_value(text: str) -> int | float | str:
    """A command-line value as an int, else a float, else the string itself."""
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            continue
    return text


def parse_overrides(items: list[str], option: str = "--set") -> dict:
    """``["max_range=70", "radius=3"]`` from a command line as a dict of numbers (or strings)."""
    out: dict = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"{option} expects KEY=VALUE, got {item!r}")
        if key in out:
            raise ValueError(f"{option}: {key!r} given twice")
        out[key] = parse_value(value)
    return out
