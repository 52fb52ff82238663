"""Writes the built-in maps map1.png, map2.png and map3.png (900 x 1600 px, Fig. 5's description).

    python maps/make_maps.py

Deterministic: the same generator, family, style and seed give the same bytes.
- map1, simple: a few large rooms with wide doors (office family at the map1 preset's scale).
- map2, intermediate: rooms and corridors joined by doors (BSP family, map2 scale).
- map3, hardest: many small rooms, narrow corridors and doorways, scattered obstacles; doors open
  side-on off corridors, the shadow-effect trap of Sec. 5.2 (office family, map3 scale).
"""

import argparse
import sys
from pathlib import Path

from mars_gym.mapgen import generate
from mars_gym.render import write_png

BUILT_IN = {
    "map1": ("office", "map1", 0),
    "map2": ("bsp", "map2", 0),
    "map3": ("office", "map3", 0),
}
HEIGHT, WIDTH = 900, 1600


def main(argv: list[str] | None = None) -> int:
    argparse.ArgumentParser(prog="make_maps.py", description=__doc__.split("\n\n")[0]).parse_args(argv)
    # the package's own copy, which every install ships (mars_gym/maps, package data)
    out = Path(__file__).resolve().parents[1] / "mars_gym" / "maps"
    for name, (family, style, seed) in BUILT_IN.items():
        grid = generate(family, HEIGHT, WIDTH, seed=seed, style=style)
        print(write_png(out / f"{name}.png", grid))
    return 0


if __name__ == "__main__":
    sys.exit(main())
