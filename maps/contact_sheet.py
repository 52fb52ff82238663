"""Writes maps/contact_sheet.png: the built-in maps and a few generated ones (maps/README.md).

    python maps/contact_sheet.py
"""

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

from mars_gym.mapgen import FAMILIES, generate
from mars_gym.render import write_png
from mars_gym.world import World

TILE = (400, 225)  # width, height of a tile


def tile(grid: np.ndarray, label: str) -> np.ndarray:
    small = cv2.resize(grid, TILE, interpolation=cv2.INTER_AREA)
    rgb = np.repeat(small[:, :, None], 3, axis=2)
    cv2.rectangle(rgb, (0, 0), (8 + 8 * len(label), 18), (255, 255, 255), -1)
    cv2.putText(rgb, label, (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (200, 0, 0), 1, cv2.LINE_AA)
    return np.pad(rgb, ((3, 3), (3, 3), (0, 0)), constant_values=128)


def main(argv: list[str] | None = None) -> int:
    argparse.ArgumentParser(prog="contact_sheet.py", description=__doc__.split("\n\n")[0]).parse_args(argv)
    here = Path(__file__).resolve().parent
    top = [tile(World.from_file(n).free.astype(np.uint8) * 255, n) for n in ("map1", "map2", "map3")]
    gen = [tile(generate(f, 300, 533, seed=1, style="map3"), f"{f} (map3 style)") for f in FAMILIES]
    gen += [tile(generate("bsp", 600, 1066, seed=2, style="map2"), "bsp (map2 style)"),
            tile(generate("cave", 600, 1066, seed=3, style="map2"), "cave (map2 style)")]
    rows = [np.hstack(top)] + [np.hstack(gen[i : i + 3]) for i in range(0, 6, 3)]
    print(write_png(here / "contact_sheet.png", np.vstack(rows)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
