"""The LiDAR as a real one is: range noise, beam-angle jitter, dropouts, spurious short returns
(docs/realism.md; the paper's Sec. 4.2 LiDAR is ``ideal``).

``SensorConfig`` holds the noise in metres and degrees, as datasheets give it; ``cell_size`` (metres
per pixel: a ROS map's ``resolution``, else ``DEFAULT_CELL_SIZE``) turns it into pixels. ``sense``
casts each beam on the ground truth from the *true* pose and returns what the sensor reports: a
range, or no return. What the map makes of a no-return beam is ``fusion``'s business.

The noise is drawn ahead by the explorer from the episode's generator (``noise_block``), so a seed
gives the same scans whatever else runs in the process.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass

import numpy as np

from ._jit import njit
from .config import named_preset, preset_key, replace_known
from .lidar import cast_ray, dda_next, dda_start_dir
from .movers import disc_range

__all__ = ["SensorConfig", "SENSOR_PRESETS", "sensor_preset", "sensor_names", "DEFAULT_CELL_SIZE",
           "check_cell_size", "sense", "cast_on_truth", "NORMALS_PER_BEAM", "UNIFORMS_PER_BEAM"]

#: metres per pixel of a map that carries none (a PNG), as map_server maps commonly have
DEFAULT_CELL_SIZE = 0.05
#: the noise one beam draws, whatever happens to it, so that the streams stay aligned
NORMALS_PER_BEAM = 2
UNIFORMS_PER_BEAM = 3


@dataclass(frozen=True)
class SensorConfig:
    """What the LiDAR gets wrong (design: docs/realism.md). All zero is ``ideal``: the paper's sensor.

    - ``range_sd`` (m) and ``range_share``: a return's range error is Gaussian with sd
      ``range_sd + range_share * range`` (Stage's ranger: a constant and a proportional part);
    - ``angle_sd_deg``: each beam leaves at its nominal angle plus Gaussian jitter; the map is
      built at the nominal angle, as a real driver reports it;
    - ``dropout``: the chance that a beam returns nothing (dark, glancing or shiny surfaces);
    - ``spurious``: the chance that a beam returns a short range uniform in (0, true range)
      (dust, a mixed pixel on an edge);
    - ``guard_no_returns``: the mapper's rule for a beam that returned nothing (``fusion``): on,
      a no-return beam clears no cell of a known wall and, when the sensor drops beams, none past
      its neighbours' returns, and places no marker then; off, every no-return is taken as out of
      range (what MARS assumes), to measure the trap;
    - ``max_range_m``: the datasheet's range (m; 0: the robot's ``max_range``). Only the scan
      matcher reads a return beyond the robot's range, as any SLAM front end would; the fused map,
      the markers (A2: at the range limit mS) and the controller keep the robot's range, so that
      MARS explores as the paper's robot does. Where it is shorter than the robot's range the
      robot's range rules (the preset is then the noise model alone).
    """

    name: str
    range_sd: float = 0.0
    range_share: float = 0.0
    angle_sd_deg: float = 0.0
    dropout: float = 0.0
    spurious: float = 0.0
    max_range_m: float = 0.0
    guard_no_returns: bool = True

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "name":
                if not isinstance(value, str) or not value:
                    raise ValueError(f"sensor name must be a non-empty string, got {value!r}")
                continue
            if f.name == "guard_no_returns":
                if not isinstance(value, (bool, np.bool_)):
                    raise ValueError(f"sensor {self.name!r}: guard_no_returns must be True or False, got {value!r}")
                object.__setattr__(self, f.name, bool(value))
                continue
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
                raise ValueError(f"sensor {self.name!r}: {f.name} must be a finite number, got {value!r}")
            object.__setattr__(self, f.name, float(value))
            if value < 0:
                what = "metres; 0: the robot's range" if f.name == "max_range_m" else "an sd or a chance"
                raise ValueError(f"sensor {self.name!r}: {f.name} must be >= 0 ({what}), got {value!r}")
        for f in ("dropout", "spurious"):
            if not getattr(self, f) < 1.0:
                raise ValueError(f"sensor {self.name!r}: {f} must lie in [0, 1), got {getattr(self, f)!r}")
        if self.range_share >= 1.0:
            raise ValueError(f"sensor {self.name!r}: range_share must lie in [0, 1), got {self.range_share!r}")

    @property
    def ideal(self) -> bool:
        """Exact ranges at exact angles, every beam returned: the paper's LiDAR."""
        return (self.range_sd == 0 and self.range_share == 0 and self.angle_sd_deg == 0 and self.dropout == 0
                and self.spurious == 0)

    def replace(self, **overrides) -> SensorConfig:
        """A copy with some fields changed; unknown names are an error that lists the known ones."""
        return replace_known(self, "sensor", overrides)

    def key(self) -> str:
        """The sensor as it goes into a run's key: the preset's name, or every field when changed."""
        return preset_key(self, SENSOR_PRESETS, lambda v: str(v) if isinstance(v, bool) else f"{v:g}")


#: Datasheet accuracies (a +-bound) are read as two standard deviations. The dropout and spurious
#: rates are ours: no datasheet gives them; low-cost triangulation units lose more returns.
SENSOR_PRESETS: dict[str, SensorConfig] = {
    # the paper's sensor: exact ranges, every beam returned
    "ideal": SensorConfig("ideal"),
    # ROBOTIS LDS-01 (HLS-LFCD2, TurtleBot3), e-Manual "LDS-01" specifications: range 0.12-3.5 m,
    # accuracy +-15 mm (0.12-0.499 m) and +-5.0 % (0.5-3.5 m), angular resolution 1 deg, 300 rpm
    "lds01": SensorConfig("lds01", range_sd=0.0075, range_share=0.025, angle_sd_deg=0.25, dropout=0.02,
                          spurious=0.002, max_range_m=3.5),
    # Slamtec RPLIDAR A1M8 datasheet: range 0.15-12 m, resolution < 1 % of the distance,
    # angular resolution <= 1 deg, 5.5 Hz
    "rplidar_a1": SensorConfig("rplidar_a1", range_sd=0.001, range_share=0.005, angle_sd_deg=0.25, dropout=0.01,
                               spurious=0.001, max_range_m=12.0),
    # Hokuyo UTM-30LX specifications: range 0.1-30 m, accuracy +-30 mm (0.1-10 m) and +-50 mm
    # (10-30 m), angular resolution 0.25 deg, 25 ms per scan
    "utm30lx": SensorConfig("utm30lx", range_sd=0.015, angle_sd_deg=0.0625, dropout=0.002, spurious=0.0005,
                             max_range_m=30.0),
    # SICK LMS 200 technical description: range up to 80 m, statistical error 5 mm (1 sigma, mm mode,
    # up to 8 m; the +-15 mm systematic error is not modelled), angular resolution 0.25-1 deg
    "lms200": SensorConfig("lms200", range_sd=0.005, angle_sd_deg=0.0625, dropout=0.002, spurious=0.0005,
                            max_range_m=80.0),
}


def sensor_names() -> list[str]:
    return list(SENSOR_PRESETS)


def sensor_preset(name: str | SensorConfig = "ideal", /, **overrides) -> SensorConfig:
    """The sensor preset ``name`` with ``overrides`` applied (``sensor_preset("lds01", dropout=0.05)``)."""
    return named_preset(SENSOR_PRESETS, name, SensorConfig, "sensor preset", overrides)


def check_cell_size(cell_size) -> float:
    """A cell size in metres per pixel, or a ValueError that names it."""
    if isinstance(cell_size, bool) or not isinstance(cell_size, numbers.Real) or not (
            math.isfinite(cell_size) and cell_size > 0):
        raise ValueError(f"cell_size must be a number of metres per pixel > 0, got {cell_size!r}")
    return float(cell_size)


#: a cell's centre lies within this of any point of it (sqrt(2) / 2, rounded up)
_HALF_DIAGONAL = 0.7072


@njit
def cast_on_truth(truth, edt, x, y, angle, max_range):
    """Where a ray from (x, y) enters the truth's first obstacle: (distance, hit), as
    ``lidar.cast_ray``, but it leaps through open space by the clearance raster (sphere tracing:
    no obstacle cell lies within ``edt - 2 x half-diagonal`` of a point) before it walks the
    last cells one by one."""
    h, w = truth.shape
    dx = math.cos(angle)
    dy = math.sin(angle)
    t = 0.0
    while True:
        cx = int(math.floor(x + t * dx))
        cy = int(math.floor(y + t * dy))
        if cx < 0 or cy < 0 or cx >= w or cy >= h:
            break
        leap = edt[cy, cx] - 2.0 * _HALF_DIAGONAL - 0.01
        if leap < 1.0:
            break
        t += leap
        if t >= max_range:
            return max_range, False
    sx = x + t * dx
    sy = y + t * dy
    cx, cy, step_x, step_y, t_max_x, t_max_y, t_delta_x, t_delta_y = dda_start_dir(sx, sy, dx, dy)
    travelled = 0.0
    while True:
        if cx < 0 or cy < 0 or cx >= w or cy >= h or truth[cy, cx] == 0:
            return t + travelled, True
        cx, cy, t_max_x, t_max_y, travelled = dda_next(cx, cy, step_x, step_y, t_max_x, t_max_y, t_delta_x,
                                                       t_delta_y)
        if t + travelled > max_range:
            return max_range, False


@njit
def sense(truth, edt, x, y, theta, rel_angles, max_range, range_sd_px, range_share, angle_sd, dropout, spurious,
          normals, uniforms, slot, readings, returned, exact_walk, crowd_x, crowd_y, crowd_radius):
    """One scan of the noisy LiDAR from the true pose (x, y, theta); fills ``readings`` (px) and
    ``returned`` (False: nothing came back) and returns the next noise slot. A range pushed to
    ``max_range`` or beyond by the noise is a no-return, as a real sensor reports it.
    ``exact_walk`` (the ideal sensor's) walks every cell as ``lidar.scan`` does instead of leaping
    (``cast_on_truth``), so that an ideal scan fused at the true pose is the paper's G bit for bit.
    The movers' discs (``crowd_x``, ``crowd_y``, ``crowd_radius``; empty in a static world) stop
    a beam as a wall does (``movers.disc_range``)."""
    for b in range(rel_angles.shape[0]):
        i = slot + b
        n0 = normals[NORMALS_PER_BEAM * i]
        n1 = normals[NORMALS_PER_BEAM * i + 1]
        u_drop = uniforms[UNIFORMS_PER_BEAM * i]
        u_spur = uniforms[UNIFORMS_PER_BEAM * i + 1]
        u_where = uniforms[UNIFORMS_PER_BEAM * i + 2]
        angle = theta + rel_angles[b] + angle_sd * n0
        if exact_walk:  # the paper's walk, cell by cell: the same ranges as lidar.scan to the last bit
            t, _, _, hit = cast_ray(truth, x, y, angle, max_range)
        else:
            t, hit = cast_on_truth(truth, edt, x, y, angle, max_range)
        if crowd_x.shape[0] > 0:
            t_disc = disc_range(crowd_x, crowd_y, crowd_radius, x, y, angle, t if hit else max_range)
            if t_disc < (t if hit else max_range):
                t = t_disc
                hit = True
        r = max_range
        got = False
        if u_spur < spurious:
            r = u_where * t
            got = True
        elif hit and u_drop >= dropout:
            r = t + (range_sd_px + range_share * t) * n1
            got = True
        if got and (r >= max_range or r < 0.0):
            got = False
            r = max_range
        readings[b] = r
        returned[b] = got
    return slot + rel_angles.shape[0]
