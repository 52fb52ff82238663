"""Reproduce the paper's comparison (Tables 4-6, Figures 6-7) for every agent, in one command.

    python eval/eval.py [--maps NAME|PATH|DIR ...] [--agents NAME ...] [--seeds N] [--preset P]
                        [--set KEY=VALUE ...] [--planner a5|astar ...] [--prune on|off]
                        [--jobs J] [--out DIR] [--quick]

Defaults: maps map1, map2 and map3, each with its own preset; every agent (ppo when a model is
present); 10 seeds, as in the paper; the paper's A5 planner; the env's pruning rule default.
Runs go to a process pool; each finished run is appended to ``runs.csv`` (rewritten atomically),
so an interrupted sweep resumes where it stopped. The planner and the pruning rule are recorded
with each run; a MARS agent run with another planner than A5 is labelled NAME@astar.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from report import figure7, read_runs, summary_markdown, write_atomic, write_runs  # noqa: E402

import agents  # noqa: E402
from mars_gym.config import parse_overrides, preset_names  # noqa: E402
from mars_gym.config import preset as make_preset  # noqa: E402
from mars_gym.explorer import PLANNERS, PRUNE_DEFAULT  # noqa: E402
from mars_gym.world import MapError, World, builtin_map_names  # noqa: E402

DEFAULT_MAPS = ["map1", "map2", "map3"]
MARS_AGENTS = ("mst", "msp", "msa", "a3", "random", "ttr", "ppo")  # they choose markers: cc and planner apply
DEFAULT_PLANNER = "a5"
QUICK_SEEDS = 1
MODEL = HERE.parent / "models" / "ppo_selector.zip"


def expand_maps(specs: list[str]) -> list[tuple[str, str]]:
    """(label, path or built-in name) per map; a folder gives its PNG and YAML files, sorted."""
    out = []
    for spec in specs:
        p = Path(spec)
        if spec in builtin_map_names():
            out.append((spec, spec))
        elif p.is_dir():
            files = sorted([*p.glob("*.png"), *p.glob("*.yaml"), *p.glob("*.yml")])
            if not files:
                raise MapError(f"--maps {spec!r}: the folder holds no .png or .yaml map")
            out += [(f.stem, str(f)) for f in files]
        elif p.is_file():
            out.append((p.stem, str(p)))
        else:
            raise MapError(f"--maps {spec!r}: no such file or folder, and not a built-in map ({builtin_map_names()})")
    return out


def run_one(task: dict) -> dict:
    """One run in a worker process: returns its runs.csv row (and writes its Figure 6 image)."""
    from mars_gym.envs import MarsExploreEnv

    agent = agents.make(task["agent_name"], seed=task["seed"])
    options = dict(agent.env_options)
    options.update(task["env"])
    env = MarsExploreEnv(map=task["path"], preset=task["preset"], robot=task["overrides"], **options)
    result = agents.run_episode(agent, env, seed=task["seed"])
    if task.get("image"):
        env.unwrapped.save_map(task["image"], scale=0.5)
    row = {k: task[k] for k in ("map", "preset", "agent", "seed", "settings")}
    row.update(planner=env.planner, prune=int(env.prune_unreachable))
    metrics = env.unwrapped.metrics()
    row.update({k: metrics[k] for k in ("targets_capped", "markers_pruned", "poses_abandoned", "poses_pruned")})
    row.update(result)
    return row


def expected_poses(world: World, cfg) -> float:
    """A rough size of a run, to start the longest first: the free area over the area one pose
    sweeps (range x step). Only the order of the runs depends on it."""
    return float(world.free.sum()) / (cfg.max_range * cfg.speed_px)


def settings_key(preset: str, overrides: dict, prune: bool) -> str:
    text = json.dumps({"preset": preset, "set": overrides, "prune": prune}, sort_keys=True)
    return hashlib.sha1(text.encode()).hexdigest()[:10]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--maps", nargs="+", default=DEFAULT_MAPS, help="built-in names, files or folders")
    parser.add_argument("--agents", nargs="+", default=None, help=f"default: all ({', '.join(agents.names())})")
    parser.add_argument("--seeds", type=int, default=None, help="seeds 0..N-1 (default 10; 1 with --quick)")
    parser.add_argument("--preset", default=None, help="robot preset for every map (default: mapN for mapN, else map2)")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="preset overrides")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--out", default="results")
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_SEEDS} seed per map and agent")
    parser.add_argument("--completion-check", action="store_true",
                        help="also run the MARS agents with the shadow-effect check (labelled NAME+cc)")
    parser.add_argument("--planner", nargs="+", choices=PLANNERS, default=[DEFAULT_PLANNER],
                        help="path finder(s) of the MARS agents (default a5, the paper's; one run each, "
                             "labelled NAME@astar for A*)")
    parser.add_argument("--prune", choices=("on", "off"), default="on" if PRUNE_DEFAULT else "off",
                        help="drop markers that G shows the robot cannot reach (default: the env's, "
                             f"{'on' if PRUNE_DEFAULT else 'off'}; off is the paper's behaviour)")
    args = parser.parse_args(argv)

    # --- everything is checked before any run starts
    try:
        maps = expand_maps(args.maps)
        overrides = parse_overrides(args.set)
        if args.preset is not None and args.preset not in preset_names():
            raise ValueError(f"--preset {args.preset!r}: unknown; known: {preset_names()}")
        names = args.agents or agents.names()
        for name in names:
            if name not in agents.names():
                raise ValueError(f"--agents: unknown agent {name!r}; known agents: {agents.names()}")
        if "ppo" in names and not MODEL.is_file():
            if args.agents:
                raise ValueError(f"--agents ppo: no model at {MODEL}; train one with: python train/train.py")
            print(f"skipping ppo: no model at {MODEL} (train one with: python train/train.py)")
            names = [n for n in names if n != "ppo"]
        seeds = args.seeds if args.seeds is not None else (QUICK_SEEDS if args.quick else 10)
        if seeds < 1 or args.jobs < 1:
            raise ValueError("--seeds and --jobs must be >= 1")
        tasks = []
        for label, path in maps:
            name = args.preset or (label if label in preset_names() else "map2")
            cfg = make_preset(name, **overrides)  # bad keys or values fail here
            world = World.from_file(path)  # unreadable maps fail here
            cost = expected_poses(world, cfg)
            prune = args.prune == "on"
            key = settings_key(name, overrides, prune)
            for agent in names:
                agents.make(agent, seed=0)
                variants = [("", {})]
                if args.completion_check and agent in MARS_AGENTS:
                    variants.append(("+cc", {"completion_check": True}))
                if agent in MARS_AGENTS:  # the others plan their own way (A* to point goals)
                    variants = [(sfx + ("" if planner == DEFAULT_PLANNER else f"@{planner}"),
                                 {**env, "planner": planner})
                                for planner in dict.fromkeys(args.planner) for sfx, env in variants]
                variants = [(sfx, {**env, "prune_unreachable": prune}) for sfx, env in variants]
                for suffix, env in variants:
                    for seed in range(seeds):
                        tasks.append({"map": label, "path": path, "preset": name, "agent": agent + suffix,
                                      "agent_name": agent, "env": env, "seed": seed, "settings": key,
                                      "overrides": overrides, "cost": cost})
    except (MapError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

    out = Path(args.out)
    runs_path = out / "runs.csv"
    rows = read_runs(runs_path)

    def run_key(r):
        return r["map"], r["preset"], r["agent"], str(r["seed"]), r["settings"]

    # runs.csv lists this sweep's runs in the order of --maps, agents and seeds, whatever order
    # they finish in; rows of other sweeps in the same folder follow, as they were
    rank = {run_key(t): i for i, t in enumerate(tasks)}

    def sweep_order(r):
        return rank.get(run_key(r), len(rank))

    rows.sort(key=sweep_order)
    done = {run_key(r) for r in rows}
    todo = [t for t in tasks if run_key(t) not in done]
    # longest first (a stable sort keeps the agents' order within a map): with a pool, a long
    # run started last leaves the other workers idle at the end
    todo.sort(key=lambda t: -t["cost"])
    for t in todo:
        if t["seed"] == 0:
            t["image"] = str(out / "maps" / f"{t['map']}_{t['agent']}.png")
    print(f"{len(tasks)} runs: {len(tasks) - len(todo)} already in {runs_path}, {len(todo)} to do, {args.jobs} jobs")
    t0 = time.perf_counter()
    try:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), unit="run", dynamic_ncols=True) if todo else None
    except ImportError:
        bar = None
    if todo:
        with ProcessPoolExecutor(max_workers=args.jobs, mp_context=get_context("spawn")) as pool:
            futures = {pool.submit(run_one, t): t for t in todo}
            for fut in as_completed(futures):
                t = futures[fut]
                row = fut.result()
                rows.append(row)
                rows.sort(key=sweep_order)
                write_runs(runs_path, rows)
                if bar:
                    bar.set_postfix_str(f"{t['map']} {t['agent']} s{t['seed']}: {row['poses']} poses")
                    bar.update()
                else:
                    print(f"{t['map']} {t['agent']} seed {t['seed']}: {row['poses']} poses, "
                          f"{float(row['completeness']):.2f} %")
    if bar:
        bar.close()
    order = [n + cc + planner for n in agents.names() for planner in ("", "@astar") for cc in ("", "+cc")]
    summary = summary_markdown([r for r in rows if r["agent"] in order], order)
    write_atomic(out / "summary.md", summary)
    fig = figure7(rows, order, out / "figure7.png")
    print(f"done in {time.perf_counter() - t0:.0f} s: {runs_path}, {out / 'summary.md'}"
          + (f", {fig}" if fig else " (no matplotlib: no figure)") + f", {out / 'maps'}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
