"""The ground truth: an occupancy image loaded from PNG or ROS map_server YAML (design §1).

A map is a boolean array ``free`` of shape (H, W); row 0 is the image's top row, x is the column and
y the row. Outside the image counts as obstacle.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.resources
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .knowledge import D2_FAR, FREE, OCCUPIED
from .planning import plannable_cells
from .raster import clearance
from .visibility import observable_kernel, range_offsets

__all__ = ["World", "load_map", "builtin_map_names", "resolve_map_path", "observable_mask", "drivable_mask",
           "truth_as_knowledge", "free_cells", "read_map_server", "MapError"]

#: the built-in map1-3, shipped inside the package (package data; ``maps/make_maps.py`` makes them)
MAPS = importlib.resources.files("mars_gym") / "maps"
FREE_THRESHOLD = 128  # design §1: a grey value >= 128 is free
#: map_server's trinary image (map_saver's output): free 254, occupied 0, unknown 205
ROS_FREE, ROS_OCCUPIED, ROS_UNKNOWN = 254, 0, 205


class MapError(ValueError):
    """A map file that cannot be used; the message names the file and the problem."""


def builtin_map_names() -> list[str]:
    if not MAPS.is_dir():
        return []
    names = (p.name for p in MAPS.iterdir())
    return sorted(n[: -len(".png")] for n in names if n.startswith("map") and n.endswith(".png"))


def resolve_map_path(map_name_or_path: str | os.PathLike) -> Path:
    """A built-in name (``map1``) or a path to a PNG or YAML file."""
    text = os.fspath(map_name_or_path)
    if text in builtin_map_names():
        return Path(str(MAPS / f"{text}.png"))
    path = Path(text).expanduser()
    if not path.exists():
        raise MapError(
            f"map {text!r}: no such file, and not a built-in map name (built-in: {builtin_map_names()})"
        )
    if not path.is_file():
        raise MapError(f"map {text!r}: not a file")
    return path


def _to_gray8(image: np.ndarray, path: str) -> np.ndarray:
    """Grey levels 0..255 from a grey, colour, alpha or 16-bit image."""
    if image.dtype == np.uint16:
        image = (image.astype(np.float64) / 257.0).round().astype(np.uint8)
    elif image.dtype != np.uint8:
        raise MapError(f"map {path!r}: unsupported pixel type {image.dtype}")
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 4:
        bgr = image[:, :, :3].astype(np.float64)
        alpha = image[:, :, 3:4].astype(np.float64) / 255.0
        # transparent pixels count as obstacle (composited over black)
        image = (bgr * alpha).round().astype(np.uint8)
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.ndim == 3 and image.shape[2] == 1:
        return image[:, :, 0]
    raise MapError(f"map {path!r}: unsupported image shape {image.shape}")


def free_cells(gray: np.ndarray) -> np.ndarray:
    """Free cells of a grey image: >= 128 (design §1). An image that is map_server's trinary form
    (only 0, 205 and 254 or 255, as map_saver writes PGMs and their PNG copies) is read as
    map_server reads it: 205 is unknown, and unknown is not free (as in a ROS YAML)."""
    gray = np.asarray(gray)
    values = set(np.flatnonzero(np.bincount(gray.ravel(), minlength=256)).tolist()) if gray.dtype == np.uint8 \
        else set(np.unique(gray).tolist())
    if ROS_UNKNOWN in values and values <= {ROS_OCCUPIED, ROS_UNKNOWN, ROS_FREE, 255}:
        return gray > ROS_UNKNOWN
    return gray >= FREE_THRESHOLD


@contextlib.contextmanager
def _quiet_stderr():
    """Silence the process's stderr (file descriptor 2, where C libraries write) for a block."""
    try:
        saved = os.dup(2)
    except OSError:  # no stderr to silence
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def _read_image(path: Path) -> np.ndarray:
    data = np.fromfile(str(path), dtype=np.uint8)
    with _quiet_stderr():  # libpng and OpenCV print their own lines for a corrupt file; MapError says it once
        image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if image is None:
        raise MapError(f"map {str(path)!r}: not a readable image (PNG, PGM, ...)")
    return _to_gray8(image, str(path))


def _as_flag(value) -> int:
    """map_server's negate: 0 or 1 (YAML's booleans too; the strings yes/no/true/false)."""
    if isinstance(value, str):
        value = {"0": 0, "1": 1, "yes": 1, "no": 0, "true": 1, "false": 0}[value.strip().lower()]
    if isinstance(value, bool) or value in (0, 1):
        return int(value)
    raise ValueError(value)


def _yaml_field(meta: dict, key: str, default, path: Path, cast):
    value = meta.get(key, default)
    try:
        return cast(value)
    except (ValueError, TypeError, KeyError):
        raise MapError(f"map {str(path)!r}: {key}: {value!r} is not a valid value") from None


def read_map_server(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, dict]:
    """A ROS map_server pair, read as map_server reads it: (free, occupied, info). A cell is free
    below ``free_thresh``, occupied above ``occupied_thresh``, unknown between; ``info`` holds the
    resolution, origin, thresholds and the image's path. The one reader of the format: the
    ground truth (``World.from_file``, where unknown counts as obstacle: a cell the robot can never
    be sure to drive in) and the knowledge map (``ros.read_ros_map``) both use it."""
    import yaml

    path = Path(path)

    try:
        meta = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise MapError(f"map {str(path)!r}: not valid YAML ({exc})") from exc
    if not isinstance(meta, dict) or "image" not in meta:
        raise MapError(f"map {str(path)!r}: a ROS map YAML needs an 'image' entry")
    image_path = Path(str(meta["image"]))
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    if not image_path.is_file():
        raise MapError(f"map {str(path)!r}: its image {str(image_path)!r} does not exist")
    gray = _read_image(image_path)
    negate = _yaml_field(meta, "negate", 0, path, lambda v: _as_flag(v))
    free_thresh = _yaml_field(meta, "free_thresh", 0.196, path, float)
    occupied_thresh = _yaml_field(meta, "occupied_thresh", 0.65, path, float)
    missing = [key for key in ("resolution", "origin") if key not in meta]
    if missing:  # map_server refuses such a file: a value made up here would place the map wrongly
        raise MapError(f"map {str(path)!r}: a ROS map YAML needs {missing} (map_server requires image, "
                       "resolution and origin)")
    resolution = _yaml_field(meta, "resolution", 0.0, path, float)
    origin = _yaml_field(meta, "origin", [0.0, 0.0, 0.0], path, lambda v: [float(x) for x in v])
    if not 0.0 <= free_thresh <= occupied_thresh <= 1.0:
        raise MapError(
            f"map {str(path)!r}: thresholds must satisfy 0 <= free_thresh <= occupied_thresh <= 1,"
            f" got {free_thresh}, {occupied_thresh}"
        )
    if not (math.isfinite(resolution) and resolution > 0) or len(origin) != 3:
        raise MapError(f"map {str(path)!r}: resolution must be > 0 (metres per cell) and origin [x, y, yaw], "
                       f"got {resolution!r} and {origin!r}")
    mode = str(meta.get("mode", "trinary"))
    if mode not in ("trinary", "scale", "raw"):
        raise MapError(f"map {str(path)!r}: unknown mode {mode!r} (trinary, scale or raw)")
    value = gray.astype(np.float64)
    if mode == "raw":
        p = value / 100.0  # raw mode: the value is the occupancy (0 free .. 100 occupied)
        free = value == 0
    else:
        p = value / 255.0 if negate else (255.0 - value) / 255.0
        free = p < free_thresh
    occupied = p > occupied_thresh
    info = {
        "resolution": resolution or None,
        "origin": origin,
        "negate": negate,
        "free_thresh": free_thresh,
        "occupied_thresh": occupied_thresh,
        "image": str(image_path),
    }
    return free, occupied, info


@dataclass
class World:
    """Ground-truth occupancy: ``free[y, x]`` is True where the robot may be."""

    free: np.ndarray
    name: str = "array"
    source: str | None = None
    resolution: float | None = None  # metres per pixel, when the file says
    meta: dict = field(default_factory=dict)
    _edt: np.ndarray | None = field(default=None, repr=False, compare=False)
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        free = np.asarray(self.free)
        if free.ndim != 2 or min(free.shape) < 3:
            raise MapError(f"map {self.name!r}: needs a 2-D grid of at least 3x3, got shape {free.shape}")
        self.free = np.ascontiguousarray(free.astype(bool))
        if not self.free.any():
            raise MapError(f"map {self.name!r}: has no free space (no pixel >= {FREE_THRESHOLD})")

    @classmethod
    def from_file(cls, map_name_or_path: str | os.PathLike) -> World:
        path = resolve_map_path(map_name_or_path)
        meta: dict = {}
        resolution = None
        if path.suffix.lower() in (".yaml", ".yml"):
            free, _, meta = read_map_server(path)
            resolution = meta["resolution"]
        else:
            free = free_cells(_read_image(path))
        if not free.any():
            raise MapError(f"map {str(path)!r}: has no free space")
        return cls(free=free, name=path.stem, source=str(path), resolution=resolution, meta=meta)

    @classmethod
    def from_image(cls, gray: np.ndarray, name: str = "array") -> World:
        """From a grey image (uint8): >= 128 free; a map_server image's unknown grey is not."""
        return cls(free=free_cells(np.asarray(gray)), name=name)

    @property
    def shape(self) -> tuple[int, int]:
        return self.free.shape

    @property
    def height(self) -> int:
        return self.free.shape[0]

    @property
    def width(self) -> int:
        return self.free.shape[1]

    @property
    def truth_u8(self) -> np.ndarray:
        """1 free, 0 obstacle, as the kernels read it."""
        return self.free.view(np.uint8)

    @property
    def edt(self) -> np.ndarray:
        """Distance (px) from each cell centre to the nearest obstacle cell centre; outside counts."""
        if self._edt is None:
            self._edt = clearance(self.free)
        return self._edt

    def digest(self) -> str:
        """A hash of the grid's contents (not its file's name or path): eval.py keys its runs by it,
        so two files of one name are two maps, and an edited map is a new one."""
        if "digest" not in self._cache:
            h = hashlib.sha1(np.packbits(self.free).tobytes())
            h.update(str(self.free.shape).encode())
            self._cache["digest"] = h.hexdigest()[:16]
        return self._cache["digest"]

    @property
    def builtin_name(self) -> str | None:
        """The built-in map (map1, map2, map3) whose pixels this grid has, whatever its file is
        called; None for any other map."""
        return _builtin_digests().get(self.digest())

    @property
    def thin_free(self) -> np.ndarray:
        """Free cells that no 3 x 3 square of free cells holds: slits and streaks 1-2 px wide.

        On SLAM maps these are mostly laser fans, streaks of free between streaks of obstacle left
        by the mapping robot's laser, each seen only from the few poses lined up with it; no robot
        enters them. They are not observable free space (``observable_mask``), for every agent
        alike. Drawn and generated maps have none (map1-3 and the generator's maps: 0 cells)."""
        if "thin_free" not in self._cache:
            square = np.ones((3, 3), np.uint8)
            # outside counts as obstacle: a free border row is held only by squares inside
            padded = np.pad(self.free.astype(np.uint8), 1, constant_values=0)
            opened = cv2.morphologyEx(padded, cv2.MORPH_OPEN, square, borderType=cv2.BORDER_CONSTANT,
                                      borderValue=0)[1:-1, 1:-1].astype(bool)
            self._cache["thin_free"] = self.free & ~opened
        return self._cache["thin_free"]

    def components(self) -> np.ndarray:
        """4-connected labels of free space (0 = obstacle)."""
        _, labels = cv2.connectedComponents(self.free.astype(np.uint8), connectivity=4)
        return labels

    def reachable_from(self, x: float, y: float) -> np.ndarray:
        """design §1: the 4-connected free component holding the cell of (x, y)."""
        labels = self.components()
        label = labels[int(y), int(x)]
        if label == 0:
            raise MapError(f"map {self.name!r}: ({x:.1f}, {y:.1f}) is not a free cell")
        return labels == label

    def drivable(self, radius: float) -> np.ndarray:
        """Cells where the robot's centre may stand: no obstacle centre within ``radius``."""
        return self.edt > radius


@functools.cache
def _builtin_digests() -> dict[str, str]:
    return {World.from_file(name).digest(): name for name in builtin_map_names()}


def load_map(map_name_or_path: str | os.PathLike | np.ndarray | World) -> World:
    """A World from a built-in name, a path, a grey array (>= 128 free) or a World."""
    if isinstance(map_name_or_path, World):
        return map_name_or_path
    if isinstance(map_name_or_path, np.ndarray):
        if map_name_or_path.dtype == bool:
            return World(free=map_name_or_path)
        return World.from_image(map_name_or_path)
    return World.from_file(map_name_or_path)


# --- observable free space (design §1) -----------------------------------------------------------


def truth_as_knowledge(world: World) -> tuple[np.ndarray, np.ndarray]:
    """The ground truth as a fully known G: (grid, d2), the values and the squared clearance the
    planner reads (cached per world)."""
    if "as_knowledge" not in world._cache:
        grid = np.where(world.free, FREE, OCCUPIED).astype(np.uint8)
        d2 = np.minimum(np.rint(world.edt.astype(np.float64) ** 2), float(D2_FAR)).astype(np.int32)
        world._cache["as_knowledge"] = (grid, d2)
    return world._cache["as_knowledge"]


def _plannable_label(world: World, radius: float, x: float, y: float) -> int | None:
    """The label of (x, y)'s 8-connected component of cells with clearance above radius + 1, when
    A*'s exception near the start adds no cell to it (the start is that far from every wall, as
    every drawn start is: clearance >= radius + mOd); None otherwise. Labels are cached per world
    and radius, so that a reset finds its drivable set, and its observable mask, in the cache."""
    if not world.edt[int(y), int(x)] > radius + 1.0 + 2.0 * math.sqrt(2.0):
        return None
    key = ("plannable_labels", float(radius))
    if key not in world._cache:
        passable = (truth_as_knowledge(world)[1] > (radius + 1.0) ** 2).astype(np.uint8)
        world._cache[key] = cv2.connectedComponents(passable, connectivity=8)[1]
    return int(world._cache[key][int(y), int(x)])


def drivable_mask(world: World, radius: float, x: float, y: float) -> np.ndarray:
    """Cells the robot can get to from (x, y) on the fully known map, by the planner's own rule
    (``planning.plannable_cells``: clearance above radius + 1, 8-connected)."""
    label = _plannable_label(world, radius, x, y)
    if label is not None:  # the same cells as the flood below, from the cached labels
        return world._cache[("plannable_labels", float(radius))] == label
    grid, d2 = truth_as_knowledge(world)
    return plannable_cells(grid, d2, x, y, radius)


def observable_mask(world: World, radius: float, max_range: float, x: float, y: float) -> np.ndarray:
    """The free cells a beam of ours reaches from a pose the robot can get to: every drivable cell
    (``drivable_mask``), and every free cell that a drivable cell within ``max_range`` sees, by
    the LiDAR's own traversal walked between the two centres (``visibility.sees``). Thin free
    space (``World.thin_free``: laser fans and slits, seen only from poses lined up with them) is
    left out. This is the denominator of completeness (design §1, §9), the same for every agent;
    cached per world, radius, range and drivable set.
    """
    if not (0 <= int(y) < world.height and 0 <= int(x) < world.width) or not world.free[int(y), int(x)]:
        raise MapError(f"map {world.name!r}: ({x:.1f}, {y:.1f}) is not a free cell")
    label = _plannable_label(world, radius, x, y)
    cache = world._cache
    if label is not None:
        key = ("observable", float(radius), float(max_range), label)
        if key in cache:
            return cache[key]
    drive = drivable_mask(world, radius, x, y)
    if label is None:
        key = ("observable", float(radius), float(max_range), hashlib.sha1(np.packbits(drive).tobytes()).hexdigest())
    if key not in cache:
        candidates = world.reachable_from(x, y) & ~world.thin_free
        off_x, off_y = range_offsets(max_range)
        cache[key] = observable_kernel(world.truth_u8, candidates.view(np.uint8), drive.view(np.uint8), off_x, off_y)
    return cache[key]
