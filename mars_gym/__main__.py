"""Command line: ``python -m mars_gym run --map map1 [--preset P] [--rule R] [--seed S] [--out DIR]``.

Runs one episode with a MARS selection rule, prints its metrics as a short table and writes the
final map as PNG.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from .config import preset, preset_names
from .explorer import PLANNERS, Explorer
from .render import write_final_map
from .selection import RULES, select
from .world import MapError, load_map

RULE_ALIASES = {"msa": "age", "msp": "proximity", "mst": "tournament", "a3": "balanced"}


def _parse_set(items: list[str]) -> dict:
    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        try:
            out[key] = int(value)
        except ValueError:
            try:
                out[key] = float(value)
            except ValueError:
                out[key] = value
    return out


def run(args: argparse.Namespace) -> dict:
    world = load_map(args.map)
    name = args.preset or (world.name if world.name in preset_names() else "map1")
    cfg = preset(name, **_parse_set(args.set))
    rule = RULE_ALIASES.get(args.rule, args.rule)
    if rule not in RULES:
        raise ValueError(f"unknown rule {args.rule!r}; known: {sorted(RULE_ALIASES) + list(RULES)}")
    explorer = Explorer(world, cfg, planner=args.planner, completion_check=args.completion_check)
    explorer.reset(np.random.default_rng(args.seed))
    rng = np.random.default_rng([args.seed, 1])
    t0 = time.perf_counter()
    metrics = explorer.run(lambda e: select(rule, e.markers(), rng, cfg.rho, cfg.mu), max_poses=args.max_poses)
    metrics["nt_s"] = time.perf_counter() - t0
    out = Path(args.out)
    image = write_final_map(explorer, out / f"{world.name}_{args.rule}_seed{args.seed}.png")
    print(f"map {world.name} ({world.width}x{world.height}), preset {cfg.name}, rule {args.rule}, seed {args.seed}")
    for key in ("poses", "completeness", "completeness_reachable", "accuracy", "path_px", "markers_created",
                "markers_abandoned", "decisions", "nt_s", "done"):
        value = metrics[key]
        text = f"{value:.2f}" if isinstance(value, float) else str(value)
        print(f"  {key:<24}{text:>14}")
    print(f"final map: {image}")
    return metrics


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mars_gym", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("run", help="run one episode and write its final map")
    p.add_argument("--map", default="map1", help="built-in name (map1, map2, map3) or PNG / ROS YAML path")
    p.add_argument("--preset", default=None, help="robot preset (default: the map's name, else map1)")
    p.add_argument("--rule", default="msp", help="msp, mst, msa, a3 (or proximity, tournament, age, balanced, random)")
    p.add_argument("--planner", choices=PLANNERS, default="a5")
    p.add_argument("--completion-check", action="store_true", help="place markers on reachable frontiers at the end")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-poses", type=int, default=5_000_000)
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="preset overrides, e.g. max_range=70")
    p.add_argument("--out", default="results/run")
    args = parser.parse_args(argv)
    try:
        run(args)
    except (MapError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
