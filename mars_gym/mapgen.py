"""Procedural maps: rooms and corridors (BSP), office with narrow doors, cluttered warehouse, cave;
and two floor-plan families, opt-in: a house (an irregular footprint of rooms, solid outside) and
a dungeon (rooms scattered in rock, joined by corridors).

Every map is a uint8 image (255 free, 0 obstacle) with a border wall, deterministic per seed. Its
free space is one 4-connected region (smaller pockets are filled), and every passage is at least
``passage`` px wide, wide enough for the robot of the preset the style is made for.

    python -m mars_gym.mapgen --family office --count 8 --size 300x400 --out maps/generated
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from .raster import clearance, largest_component

__all__ = ["FAMILIES", "PLAN_FAMILIES", "ALL_FAMILIES", "Style", "STYLES", "generate", "validate", "main",
           "MapSampler"]

#: the default families: training's, validation's and the generated test set's since the first build
FAMILIES = ("bsp", "office", "warehouse", "cave")
#: floor plans whose outside is solid, as the external HouseExpo plans and DungeonMaps are (issue
#: 25: validation on the four families above could not see what the learned selector loses on
#: those); opt-in, so that every config and test set that names no family is as before
PLAN_FAMILIES = ("house", "dungeon")
ALL_FAMILIES = FAMILIES + PLAN_FAMILIES


@dataclass(frozen=True)
class Style:
    """Feature sizes (px) of a family at the scale of one preset."""

    wall: int  # wall thickness
    door: int  # door width
    corridor: int  # corridor width
    min_room: int  # a room is not split below this side
    passage: int  # the narrowest gap left anywhere (>= robot diameter with margin)


# Styles per preset scale (Table 3): robot radius 6, 4, 2 px.
STYLES = {
    "map1": Style(wall=8, door=90, corridor=110, min_room=320, passage=40),
    "map2": Style(wall=6, door=40, corridor=50, min_room=170, passage=20),
    "map3": Style(wall=3, door=13, corridor=16, min_room=100, passage=10),
}


def _door_span(lo: int, hi: int, width: int, rng: np.random.Generator, margin: int) -> tuple[int, int] | None:
    """A door [a, a + width) inside [lo, hi) at least ``margin`` from both ends."""
    free = hi - lo - 2 * margin - width
    if free < 0:
        if hi - lo - width < 2:
            return None
        a = lo + (hi - lo - width) // 2
        return a, a + width
    a = lo + margin + int(rng.integers(free + 1))
    return a, a + width


class _Builder:
    """Recursive partition of a free rectangle into rooms by walls (with doors) or corridors."""

    def __init__(self, grid: np.ndarray, style: Style, rng: np.random.Generator, corridor_levels: int,
                 max_depth: int):
        self.grid = grid
        self.s = style
        self.rng = rng
        self.corridor_levels = corridor_levels
        self.max_depth = max_depth
        self.doors: list[tuple[int, int, int, int]] = []  # y0, y1, x0, x1 (free openings)
        self.rooms: list[tuple[int, int, int, int]] = []

    def _hits_door(self, axis: int, pos: int, thick: int, lo: int, hi: int) -> bool:
        """Would a wall across [lo, hi) at pos..pos+thick (vertical wall if axis == 1) touch a door?"""
        pad = self.s.passage
        for y0, y1, x0, x1 in self.doors:
            if axis == 1:  # vertical wall at x = pos
                if x0 - pad < pos + thick and pos < x1 + pad and y0 < hi and lo < y1:
                    return True
            else:
                if y0 - pad < pos + thick and pos < y1 + pad and x0 < hi and lo < x1:
                    return True
        return False

    def split(self, y0: int, y1: int, x0: int, x1: int, depth: int = 0) -> None:
        s = self.s
        h, w = y1 - y0, x1 - x0
        use_corridor = depth < self.corridor_levels
        thick = s.corridor + 2 * s.wall if use_corridor else s.wall
        can_v = w >= 2 * s.min_room + thick
        can_h = h >= 2 * s.min_room + thick
        if depth >= self.max_depth or not (can_v or can_h):
            self.rooms.append((y0, y1, x0, x1))
            return
        if can_v and can_h:
            axis = 1 if w / h > 1.25 else 0 if h / w > 1.25 else int(self.rng.integers(2))
        else:
            axis = 1 if can_v else 0
        lo, hi = (x0, x1) if axis == 1 else (y0, y1)
        across = (y0, y1) if axis == 1 else (x0, x1)
        for _ in range(20):
            pos = int(self.rng.integers(lo + s.min_room, hi - s.min_room - thick + 1))
            if not self._hits_door(axis, pos, thick, *across):
                break
        else:
            self.rooms.append((y0, y1, x0, x1))
            return
        if use_corridor:
            self._wall(axis, pos, s.wall, across)
            self._wall(axis, pos + s.wall + s.corridor, s.wall, across)
        else:
            self._wall(axis, pos, thick, across)
        if axis == 1:
            self.split(y0, y1, x0, pos, depth + 1)
            self.split(y0, y1, pos + thick, x1, depth + 1)
        else:
            self.split(y0, pos, x0, x1, depth + 1)
            self.split(pos + thick, y1, x0, x1, depth + 1)

    def _wall(self, axis: int, pos: int, thick: int, across: tuple[int, int]) -> None:
        lo, hi = across
        span = _door_span(lo, hi, self.s.door, self.rng, self.s.passage)
        if axis == 1:
            self.grid[lo:hi, pos : pos + thick] = 0
            if span:
                self.grid[span[0] : span[1], pos : pos + thick] = 255
                self.doors.append((span[0], span[1], pos, pos + thick))
        else:
            self.grid[pos : pos + thick, lo:hi] = 0
            if span:
                self.grid[pos : pos + thick, span[0] : span[1]] = 255
                self.doors.append((pos, pos + thick, span[0], span[1]))


def _clutter(grid: np.ndarray, rooms, style: Style, rng: np.random.Generator, per_room: tuple[int, int],
             size: tuple[int, int]) -> None:
    """Rectangular obstacles inside rooms, each with ``passage`` free all around (so none splits
    the free space)."""
    p = style.passage
    for y0, y1, x0, x1 in rooms:
        count = int(rng.integers(per_room[0], per_room[1] + 1))
        for _ in range(count):
            for _try in range(10):
                oh = int(rng.integers(size[0], size[1] + 1))
                ow = int(rng.integers(size[0], size[1] + 1))
                if y1 - y0 < oh + 2 * p + 2 or x1 - x0 < ow + 2 * p + 2:
                    break
                oy = int(rng.integers(y0 + p, y1 - p - oh))
                ox = int(rng.integers(x0 + p, x1 - p - ow))
                window = grid[oy - p : oy + oh + p, ox - p : ox + ow + p]
                if window.min() == 255:
                    grid[oy : oy + oh, ox : ox + ow] = 0
                    break


def _shelves(grid: np.ndarray, rooms, style: Style, rng: np.random.Generator) -> None:
    """Warehouse racks: parallel rows of long obstacles with aisles of at least 2 passages."""
    p = style.passage
    for y0, y1, x0, x1 in rooms:
        depth = max(2, p // 2)
        aisle = 2 * p
        horizontal = (x1 - x0) >= (y1 - y0)
        if horizontal:
            y = y0 + aisle
            while y + depth + aisle <= y1:
                length_lo, length_hi = x0 + aisle, x1 - aisle
                if length_hi - length_lo > 3 * p:
                    gap = int(rng.integers(length_lo + p, length_hi - 2 * p))
                    grid[y : y + depth, length_lo:gap] = 0
                    grid[y : y + depth, gap + 2 * p : length_hi] = 0
                y += depth + aisle
        else:
            x = x0 + aisle
            while x + depth + aisle <= x1:
                lo, hi = y0 + aisle, y1 - aisle
                if hi - lo > 3 * p:
                    gap = int(rng.integers(lo + p, hi - 2 * p))
                    grid[lo:gap, x : x + depth] = 0
                    grid[gap + 2 * p : hi, x : x + depth] = 0
                x += depth + aisle


def _cave(height: int, width: int, style: Style, rng: np.random.Generator) -> np.ndarray:
    """Cellular automaton on a coarse grid of ``passage``-sized cells, upscaled."""
    cell = style.passage
    ch, cw = max(3, height // cell), max(3, width // cell)
    coarse = (rng.random((ch, cw)) < 0.55).astype(np.uint8)
    for _ in range(5):
        neighbours = cv2.filter2D(coarse, -1, np.ones((3, 3), np.float32), borderType=cv2.BORDER_CONSTANT)
        coarse = (neighbours >= 5).astype(np.uint8)
    coarse[0, :] = coarse[-1, :] = coarse[:, 0] = coarse[:, -1] = 0
    coarse = largest_component(coarse).astype(np.uint8)
    grid = cv2.resize(coarse * 255, (cw * cell, ch * cell), interpolation=cv2.INTER_NEAREST)
    out = np.zeros((height, width), np.uint8)
    out[: grid.shape[0], : grid.shape[1]] = grid[:height, :width]
    return out


def _house(height: int, width: int, style: Style, rng: np.random.Generator) -> np.ndarray:
    """Rooms off a hallway in a footprint that is not a rectangle: a BSP partition of the
    footprint's box, then up to two of its corner rooms taken out (solid, like the outside)
    where the rest stays one region a robot of the style drives everywhere (radius passage / 4:
    passages are at least the robot's diameter with margin)."""
    grid = np.zeros((height, width), np.uint8)
    b = style.wall
    small = replace(style, min_room=max(3 * style.passage, (3 * style.min_room) // 4))
    # the box: 70-100 % of the map on each side, placed at random
    bh = int(rng.integers((7 * (height - 2 * b)) // 10, height - 2 * b + 1))
    bw = int(rng.integers((7 * (width - 2 * b)) // 10, width - 2 * b + 1))
    y0 = b + int(rng.integers(height - 2 * b - bh + 1))
    x0 = b + int(rng.integers(width - 2 * b - bw + 1))
    grid[y0 : y0 + bh, x0 : x0 + bw] = 255
    builder = _Builder(grid, small, rng, corridor_levels=1, max_depth=7)
    builder.split(y0, y0 + bh, x0, x0 + bw)
    grid = _keep_largest(grid)
    corners = [r for r in builder.rooms if (r[0] == y0 or r[1] == y0 + bh) and (r[2] == x0 or r[3] == x0 + bw)]
    order = rng.permutation(len(corners))
    for k in order[: int(rng.integers(1, 3))]:
        ry0, ry1, rx0, rx1 = corners[k]
        trial = grid.copy()
        # the room and the wall round it on the footprint's side: the plan's new outline
        trial[max(0, ry0 - b) : ry1 + b, max(0, rx0 - b) : rx1 + b] = 0
        kept = _keep_largest(trial)
        left = int((kept >= 128).sum())
        # one region still, wide enough to drive everywhere (no slit left of a door), most of the house
        if (left == int((trial >= 128).sum()) and left > 0.4 * int((grid >= 128).sum())
                and validate(kept, style.passage / 4.0)["drivable_share"] >= 0.999):
            grid = kept
    return grid


def _dungeon(height: int, width: int, style: Style, rng: np.random.Generator) -> np.ndarray:
    """Rooms scattered in rock (as roguelike generators place them), each joined to the nearest
    joined one by an L-shaped corridor (Prim's tree over the centres), and up to two more (loops)."""
    grid = np.zeros((height, width), np.uint8)
    b = style.wall
    p = style.passage
    lo = max(2 * p, style.min_room // 3)
    hi = max(lo + 1, style.min_room)
    rooms: list[tuple[int, int, int, int]] = []
    wanted = int(rng.integers(5, 13))
    for _ in range(40 * wanted):
        if len(rooms) == wanted:
            break
        rh = int(rng.integers(lo, hi + 1))
        rw = int(rng.integers(lo, hi + 1))
        if rh > height - 2 * b - 2 or rw > width - 2 * b - 2:
            continue
        y = b + 1 + int(rng.integers(height - 2 * b - 1 - rh))
        x = b + 1 + int(rng.integers(width - 2 * b - 1 - rw))
        if any(y < r[1] + p and r[0] < y + rh + p and x < r[3] + p and r[2] < x + rw + p for r in rooms):
            continue
        rooms.append((y, y + rh, x, x + rw))
    if not rooms:  # a map too small for one room of this style: one room filling it
        rooms.append((b + 1, height - b - 1, b + 1, width - b - 1))
    for y0, y1, x0, x1 in rooms:
        grid[y0:y1, x0:x1] = 255
    centres = np.array([((r[0] + r[1]) // 2, (r[2] + r[3]) // 2) for r in rooms])
    width_lo = p + max(2, p // 2)
    width_hi = max(width_lo, style.door)

    def carve(ya, yb, xa, xb):  # free [ya, yb) x [xa, xb), inside the border
        grid[max(ya, b + 1) : min(yb, height - b - 1), max(xa, b + 1) : min(xb, width - b - 1)] = 255

    def corridor(a, c):
        cw = int(rng.integers(width_lo, width_hi + 1))
        (ya, xa), (yc, xc) = (int(v) - cw // 2 for v in centres[a]), (int(v) - cw // 2 for v in centres[c])
        if rng.integers(2):  # along a's row, then down c's column
            carve(ya, ya + cw, min(xa, xc), max(xa, xc) + cw)
            carve(min(ya, yc), max(ya, yc) + cw, xc, xc + cw)
        else:  # along a's column, then across c's row
            carve(min(ya, yc), max(ya, yc) + cw, xa, xa + cw)
            carve(yc, yc + cw, min(xa, xc), max(xa, xc) + cw)

    n = len(rooms)
    joined = [0]
    d = np.hypot(*(centres[:, None, :] - centres[None, :, :]).transpose(2, 0, 1))
    while len(joined) < n:
        rest = [i for i in range(n) if i not in joined]
        a, c = min(((a, c) for a in joined for c in rest), key=lambda e: d[e])
        corridor(a, c)
        joined.append(c)
    for _ in range(int(rng.integers(0, 3)) if n > 2 else 0):
        a, c = (int(v) for v in rng.choice(n, 2, replace=False))
        corridor(a, c)
    return grid


def _keep_largest(grid: np.ndarray) -> np.ndarray:
    return np.where(largest_component(grid >= 128), 255, 0).astype(np.uint8)


def generate(family: str, height: int = 300, width: int = 400, seed: int = 0,
             style: str | Style = "map3") -> np.ndarray:
    """A map of ``family`` (one of ALL_FAMILIES), deterministic in (family, size, seed, style)."""
    if family not in ALL_FAMILIES:
        raise ValueError(f"unknown map family {family!r}; known: {list(ALL_FAMILIES)}")
    if isinstance(style, str):
        if style not in STYLES:
            raise ValueError(f"unknown map style {style!r}; known: {sorted(STYLES)}")
        style = STYLES[style]
    if height < 4 * style.passage or width < 4 * style.passage:
        raise ValueError(f"map {height}x{width} is too small for passages of {style.passage} px")
    rng = np.random.default_rng([ALL_FAMILIES.index(family), int(seed), height, width])
    if family == "cave":
        grid = _cave(height, width, style, rng)
    elif family == "house":
        grid = _house(height, width, style, rng)
    elif family == "dungeon":
        grid = _dungeon(height, width, style, rng)
    else:
        grid = np.zeros((height, width), np.uint8)
        b = style.wall
        grid[b:-b, b:-b] = 255
        if family == "bsp":
            builder = _Builder(grid, style, rng, corridor_levels=2, max_depth=6)
        elif family == "office":
            builder = _Builder(grid, style, rng, corridor_levels=1, max_depth=8)
        else:  # warehouse: a few big halls
            builder = _Builder(grid, replace(style, min_room=3 * style.min_room), rng, corridor_levels=0,
                               max_depth=2)
        builder.split(b, height - b, b, width - b)
        if family == "warehouse":
            _shelves(grid, builder.rooms, style, rng)
            _clutter(grid, builder.rooms, style, rng, per_room=(2, 6), size=(style.passage // 2, style.passage))
        elif family == "office":
            _clutter(grid, builder.rooms, style, rng, per_room=(0, 2), size=(style.passage // 2, style.passage))
        grid[:b, :] = grid[-b:, :] = 0
        grid[:, :b] = grid[:, -b:] = 0
    return _keep_largest(grid)


def validate(grid: np.ndarray, radius: float) -> dict:
    """Free share, the largest 4-connected free component's share, and the share of free space in
    the largest region a robot of ``radius`` can drive (cells within radius of it count)."""
    free = grid >= 128
    n, _ = cv2.connectedComponents(free.astype(np.uint8), connectivity=4)
    largest = int(largest_component(free).sum())
    big = largest_component(clearance(free) > radius, connectivity=8).astype(np.uint8)
    size = 2 * int(math.ceil(radius)) + 3
    swept = cv2.dilate(big, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))) > 0
    total = int(free.sum())
    return {
        "free_share": total / free.size,
        "largest_share": largest / max(1, total),
        "drivable_share": int((swept & free).sum()) / max(1, total),
        "components": n - 1,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="Write procedurally generated maps as PNG.")
    parser.add_argument("--family", choices=ALL_FAMILIES + ("all",), default="all",
                        help=f"all: the default families {', '.join(FAMILIES)}")
    parser.add_argument("--count", type=int, default=4, help="maps per family")
    parser.add_argument("--size", default="300x400", help="HEIGHTxWIDTH in px")
    parser.add_argument("--style", choices=sorted(STYLES), default="map3", help="feature sizes of a preset")
    parser.add_argument("--seed", type=int, default=0, help="first seed")
    parser.add_argument("--out", default="maps/generated")
    args = parser.parse_args(argv)
    try:
        height, width = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        parser.error(f"--size must be HEIGHTxWIDTH, got {args.size!r}")
    if args.count < 1:
        parser.error("--count must be >= 1")
    if height < 3 or width < 3 or args.seed < 0:
        parser.error(f"--size must be at least 3x3 and --seed >= 0, got {args.size!r} and {args.seed}")
    from .files import check_writable

    try:
        check_writable(args.out, "--out", folder=True)
    except ValueError as exc:
        parser.error(str(exc))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    families = FAMILIES if args.family == "all" else (args.family,)
    from .render import write_png

    for family in families:
        for seed in range(args.seed, args.seed + args.count):
            grid = generate(family, height, width, seed, args.style)
            path = write_png(out / f"{family}_{args.style}_{seed:04d}.png", grid)
            print(path)


if __name__ == "__main__":
    main()


class MapSampler:
    """Draws a generated map per episode: ``MarsExploreEnv(map=MapSampler(...))``.

    Picklable (SubprocVecEnv with spawn), deterministic in the env's ``np_random``: the family and
    the seed are drawn from ``seeds`` (a range of map seeds kept apart from evaluation's).
    """

    def __init__(self, families=FAMILIES, size=(200, 300), style: str = "map3", seeds=range(0, 100_000)):
        for family in families:
            if family not in ALL_FAMILIES:
                raise ValueError(f"unknown map family {family!r}; known: {list(ALL_FAMILIES)}")
        self.families = tuple(families)
        self.size = (int(size[0]), int(size[1]))
        self.style = style
        self.seeds = range(seeds.start, seeds.stop) if isinstance(seeds, range) else tuple(seeds)

    def __call__(self, rng: np.random.Generator):
        from .world import World

        family = self.families[int(rng.integers(len(self.families)))]
        seed = int(self.seeds[int(rng.integers(len(self.seeds)))])
        grid = generate(family, *self.size, seed=seed, style=self.style)
        return World.from_image(grid, name=f"{family}_{self.style}_{seed}")

    def __repr__(self) -> str:
        return f"MapSampler({self.families}, {self.size}, {self.style!r}, {self.seeds})"
