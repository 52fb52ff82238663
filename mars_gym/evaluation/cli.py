"""Reproduce the paper's comparison (Tables 4-6, Figures 6-7) for every agent, in one command.

    python eval/eval.py [--maps NAME|PATH|DIR ...] [--agents NAME[:KEY=VALUE,...] ...] [--seeds N]
                        [--preset P] [--set KEY=VALUE ...] [--planner a5|astar ...] [--prune on|off]
                        [--decision target|region] [--reference NAME] [--jobs J] [--backend pool|ray [--address ADDR]]
                        [--out DIR] [--quick]

Defaults: maps map1, map2 and map3; each map's robot by the one rule of
``config.default_preset_name`` (a built-in map its own preset, every other map map2); every agent
(ppo when a model is present); 10 seeds, as in the paper; the paper's A5 planner; the env's
pruning rule default. Agents take parameters (``mst:rho=5``), recorded with the run.

Everything is checked before any run starts. Each finished run is appended to ``runs.csv``
(rewritten atomically), keyed by the map's contents, so an interrupted sweep resumes where it
stopped. A run that raises is recorded with its error and the others go on; the sweep then lists
the failures and exits with status 1. Ctrl-C stops it cleanly (the finished runs are kept).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import agents
from mars_gym import __version__
from mars_gym.config import default_preset_name, parse_overrides, preset_names
from mars_gym.config import preset as make_preset
from mars_gym.envs.mars_explore import DECISIONS
from mars_gym.explorer import PLANNERS, PRUNE_DEFAULT, Explorer
from mars_gym.files import check_writable, write_atomic
from mars_gym.movers import mover_names, mover_preset
from mars_gym.odometry import pose_names
from mars_gym.sensor import sensor_names
from mars_gym.world import MapError, World

from .backends import BACKENDS, check_ray, run_here, run_pool, run_ray
from .report import figure7, merge_runs, read_runs, summary_markdown
from .sweep import RunTask, expand_maps, parse_agent, run_key, run_slot

__all__ = ["main"]

DEFAULT_MAPS = ["map1", "map2", "map3"]
DEFAULT_PLANNER = "a5"
DEFAULT_REFERENCE = "msp"
QUICK_SEEDS = 1
EXIT_BAD_ARGUMENTS, EXIT_FAILED_RUNS, EXIT_INTERRUPTED = 2, 1, 130


def expected_poses(world: World, cfg) -> float:
    """A rough size of a run, to start the longest first: the free area over the area one pose
    sweeps (range x step). Only the order of the runs depends on it."""
    return float(world.free.sum()) / (cfg.max_range * cfg.speed_px)


def settings_key(preset: str, overrides: dict, prune: bool, decision: str = "target", sensor: str = "ideal",
                 pose: str = "exact", movers: str = "static", follow_replan: bool = False) -> str:
    settings = {"preset": preset, "set": overrides, "prune": prune}
    if decision != "target":  # keys of runs made before the setting existed stay valid
        settings["decision"] = decision
    if sensor != "ideal" or pose != "exact":  # likewise
        settings["sensor"] = sensor
        settings["pose"] = pose
    if movers != "static":  # likewise
        settings["movers"] = movers
    if follow_replan:  # likewise
        settings["follow_replan"] = True
    text = json.dumps(settings, sort_keys=True)
    return hashlib.sha1(text.encode()).hexdigest()[:10]


def report_order(labels: list[str]) -> list[str]:
    """Agent labels in the registry's order; an agent's variants (parameters, +cc, @astar) after it."""
    names = agents.names()

    def key(label: str):
        base = label.split(":")[0].split("+")[0].split("@")[0]
        return (names.index(base) if base in names else len(names), "@" in label, "+" in label, label)

    return sorted(dict.fromkeys(labels), key=key)


def _file_name(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_.+@=" else "_" for c in text)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="eval.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--maps", nargs="+", default=DEFAULT_MAPS, help="built-in names, files or folders")
    parser.add_argument("--agents", nargs="+", default=None, metavar="NAME[:KEY=VALUE,...]",
                        help=f"default: all ({', '.join(agents.names())}); parameters e.g. mst:rho=5")
    parser.add_argument("--seeds", type=int, default=None, help="seeds 0..N-1 (default 10; 1 with --quick)")
    parser.add_argument("--preset", default=None,
                        help="robot preset for every map (default: a built-in map's own, every other map2)")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="robot preset overrides")
    parser.add_argument("--sensor", choices=sensor_names(), default="ideal",
                        help="the LiDAR of every run: a hardware preset (docs/realism.md); ideal is the paper's")
    parser.add_argument("--pose", choices=pose_names(), default="exact",
                        help="how every run's robot knows its pose: exact (the paper's), odometry, matched (the *_gyro "
                        "ones: heading from a gyro)")
    parser.add_argument("--movers", choices=mover_names(), default="static",
                        help="people walking through every run's map: static (the paper's frozen world), "
                             "office (a few), crowd (tens); docs/movers.md")
    parser.add_argument("--retry-blocked", action="store_true",
                        help="with --movers: a marker abandoned where a mover stood returns to the list once the "
                             "fused map shows its spot reachable again (off: the paper's rule)")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                        help="workers of the pool / local Ray; 0: every run in this process, one after another "
                             "(for a debugger)")
    parser.add_argument("--backend", choices=BACKENDS, default="pool",
                        help="pool: local processes (default); ray: Ray tasks (pip install 'mars_gym[ray]')")
    parser.add_argument("--address", default=None, help="with --backend ray: an existing cluster (else a local Ray)")
    parser.add_argument("--out", default="results")
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_SEEDS} seed per map and agent")
    parser.add_argument("--completion-check", nargs="?", const="also", default=None, choices=("also", "only"),
                        help="also run the MARS agents with the shadow-effect check (labelled NAME+cc); "
                             "'only': those runs only, not the agents' plain ones")
    parser.add_argument("--planner", nargs="+", choices=PLANNERS, default=[DEFAULT_PLANNER],
                        help="path finder(s) of the MARS agents (default a5, the paper's; one run each, "
                             "labelled NAME@astar for A*)")
    parser.add_argument("--decision", choices=DECISIONS, default="target",
                        help="how long a marker-choosing agent's choice holds: one target (default, "
                             "Algorithm 1) or the chosen marker's region (the env's decision setting)")
    parser.add_argument("--prune", choices=("on", "off"), default="on" if PRUNE_DEFAULT else "off",
                        help="drop markers that G shows the robot cannot reach (default: the env's, "
                             f"{'on' if PRUNE_DEFAULT else 'off'}; off is the paper's behaviour)")
    parser.add_argument("--follow-replan", action="store_true",
                        help="a target that stalled follows its A* replan even where it has free access "
                             "(design §7; off: today's episodes)")
    parser.add_argument("--reference", default=DEFAULT_REFERENCE,
                        help=f"the agent the others are compared with in summary.md (default {DEFAULT_REFERENCE})")
    return parser


def build_tasks(args) -> tuple[list[RunTask], dict[str, World], list[str]]:
    """Every run of the sweep, checked: maps load, the robot fits each, agents take their parameters."""
    notes: list[str] = []
    maps = expand_maps(args.maps, notes)
    for note in notes:
        print(note)
    overrides = parse_overrides(args.set)
    if args.preset is not None and args.preset not in preset_names():
        raise ValueError(f"--preset {args.preset!r}: unknown; known: {preset_names()}")
    prune = args.prune == "on"
    if args.retry_blocked and args.movers == "static":
        raise ValueError("--retry-blocked needs --movers (office, crowd): with no mover, no marker is blocked by one")
    movers_settings = (("retry_blocked", True),) if args.retry_blocked else ()
    movers_label = mover_preset(args.movers, **dict(movers_settings)).key()
    robots = []  # per map: its preset, the robot, the run size, the settings key
    for entry in maps:  # before the agents: a learned one loads torch and its model
        name = args.preset or default_preset_name(entry.world.builtin_name)
        cfg = make_preset(name, **overrides)  # bad keys or values fail here
        Explorer(entry.world, cfg).start_candidates()  # a map no robot fits fails here, naming both
        robots.append((name, expected_poses(entry.world, cfg),
                       settings_key(name, overrides, prune, args.decision, args.sensor, args.pose, movers_label,
                                    args.follow_replan)))
    specs = [parse_agent(text) for text in (args.agents or agents.names())]
    if any(s.name == "ppo" for s in specs):
        from agents.ppo import DEFAULT_MODEL

        if not DEFAULT_MODEL.is_file():
            if args.agents:
                raise ValueError(f"--agents ppo: no model at {DEFAULT_MODEL}; train one with: python train/train.py")
            print(f"skipping ppo: no model at {DEFAULT_MODEL} (train one with: python train/train.py)")
            specs = [s for s in specs if s.name != "ppo"]
    seeds = args.seeds if args.seeds is not None else (QUICK_SEEDS if args.quick else 10)
    if seeds < 1 or args.jobs < 0 or (args.jobs == 0 and args.backend != "pool"):
        raise ValueError("--seeds must be >= 1 and --jobs >= 1 (0: in this process, pool backend only)")
    if args.address and args.backend != "ray":
        raise ValueError("--address needs --backend ray")
    if len(set(s.label for s in specs)) < len(specs):
        raise ValueError(f"--agents: an agent is given twice ({[s.label for s in specs]})")
    tasks, labels = [], []
    replan = {"follow_replan": True} if args.follow_replan else {}  # every agent's controller
    for entry, (name, cost, key) in zip(maps, robots):
        for spec in specs:
            # the marker-choosing settings go to the agents that choose markers and leave them open
            variants = [("", {})]
            if args.completion_check and spec.takes("completion_check"):
                variants = variants[args.completion_check == "only":] + [("+cc", {"completion_check": True})]
            if spec.takes("decision"):
                variants = [(sfx, {**env, "decision": args.decision}) for sfx, env in variants]
            if spec.takes("planner"):
                variants = [(sfx + ("" if planner == DEFAULT_PLANNER else f"@{planner}"), {**env, "planner": planner})
                            for planner in dict.fromkeys(args.planner) for sfx, env in variants]
            for suffix, env in variants:
                label = spec.label + suffix
                labels.append(label)
                for seed in range(seeds):
                    tasks.append(RunTask(map=entry.label, map_digest=entry.digest, map_set=entry.map_set,
                                         path=entry.source, preset=name, agent=label, agent_name=spec.name,
                                         params=spec.params, agent_params=spec.params_json,
                                         env={**env, "prune_unreachable": prune, **replan}, seed=seed, settings=key,
                                         overrides=overrides, cost=cost, sensor=args.sensor, pose=args.pose,
                                         movers=args.movers, movers_settings=movers_settings))
    labels = list(dict.fromkeys(labels))
    if args.reference != DEFAULT_REFERENCE and args.reference not in labels:
        raise ValueError(f"--reference {args.reference!r}: not an agent of this sweep ({labels})")
    worlds = {e.digest: e.world for e in maps}
    return tasks, worlds, labels


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return _sweep(args)
    except KeyboardInterrupt:  # Ctrl-C, wherever it comes: the runs that finished are in runs.csv
        runs_path = Path(args.out) / "runs.csv"
        if runs_path.is_file():
            print(f"\ninterrupted: {len(read_runs(runs_path))} runs are saved in {runs_path}; run the same "
                  "command again to resume", file=sys.stderr)
        else:
            print("\ninterrupted before any run finished: nothing was saved", file=sys.stderr)
        return EXIT_INTERRUPTED


def _sweep(args) -> int:
    out = Path(args.out)
    runs_path = out / "runs.csv"
    try:  # --- everything is checked before any run starts
        tasks, worlds, labels = build_tasks(args)
        rows = read_runs(runs_path)
        check_writable(out, "--out", folder=True)
        if args.backend == "ray":
            check_ray(args.address)
    except (MapError, ValueError, RuntimeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_ARGUMENTS

    # runs.csv lists this sweep's runs in the order of --maps, agents and seeds, whatever order
    # they finish in; rows of other sweeps in the same folder follow, as they were
    rank = {t.key(): i for i, t in enumerate(tasks)}

    def sweep_order(r):
        return rank.get(run_key(r), len(rank))

    rows.sort(key=sweep_order)
    # a run of this sweep's map, robot, agent label and seed made with other agent params (a
    # retrained model: the identity in agent_params) is superseded: it is dropped and run again
    current = {t.slot(): t.key() for t in tasks}
    kept = [r for r in rows if current.get(run_slot(r), run_key(r)) == run_key(r)]
    if len(kept) < len(rows):
        print(f"{len(rows) - len(kept)} runs in {runs_path} were made by another version of an agent "
              f"(its parameters or model): they are run again")
    done = {run_key(r) for r in kept if not r.get("error")}
    retried = [r for r in kept if r.get("error") and run_key(r) in rank]  # failed runs of this sweep rerun
    kept_ids, retried_ids = {id(r) for r in kept}, {id(r) for r in retried}
    dropped = [r for r in rows if id(r) not in kept_ids] + retried
    rows = [r for r in kept if id(r) not in retried_ids]
    todo = [dataclasses.replace(t, image=t.seed == 0) for t in tasks if t.key() not in done]
    # longest first (a stable sort keeps the agents' order within a map): with a pool, a long
    # run started last leaves the other workers idle at the end
    todo.sort(key=lambda t: -t.cost)
    if args.backend == "pool":
        where = "in this process (--jobs 0)" if args.jobs == 0 else f"{args.jobs} jobs (pool)"
    else:
        where = f"Ray cluster at {args.address}" if args.address else f"{args.jobs} jobs (local Ray)"
    print(f"{len(tasks)} runs: {len(tasks) - len(todo)} already in {runs_path}, {len(todo)} to do, {where}")
    t0 = time.perf_counter()
    try:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), unit="run", dynamic_ncols=True) if todo else None
    except ImportError:
        bar = None
    failures: list[dict] = []

    def on_row(task: RunTask, row: dict) -> None:
        image = row.pop("image_png", None)
        if image is not None:
            # a label that named other contents in this folder (an edited map) keeps the earlier image
            label = task.map
            if any(r["map"] == task.map and r["map_digest"] != task.map_digest for r in rows):
                label = f"{task.map}@{task.map_digest[:8]}"
            write_atomic(out / "maps" / f"{_file_name(label)}_{_file_name(task.agent)}.png", image)
        rows.append(row)
        # with the rows another sweep into this --out wrote meanwhile (merge_runs: none is lost)
        rows[:] = merge_runs(runs_path, rows, dropped, run_key, order=sweep_order)
        if row["error"]:
            failures.append(row)
        text = (f"{task.map} {task.agent} s{task.seed}: "
                + (f"FAILED: {row['error']}" if row["error"] else f"{row['poses']} poses"))
        if bar:
            if row["error"]:
                bar.write(text)
            bar.set_postfix_str(text[:80])
            bar.update()
        else:
            print(text + ("" if row["error"] else f", {float(row['completeness']):.2f} %"))

    try:
        if todo and args.backend == "pool" and args.jobs == 0:
            run_here(todo, on_row)
        elif todo and args.backend == "pool":
            run_pool(todo, args.jobs, on_row)
        elif todo:
            run_ray(todo, worlds, on_row, address=args.address, jobs=args.jobs)
    except KeyboardInterrupt:
        if bar:
            bar.close()
        raise
    except RuntimeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_ARGUMENTS
    if bar:
        bar.close()
    order = report_order([*labels, *(r["agent"] for r in rows)])
    write_atomic(out / "summary.md", summary_markdown(rows, order, reference=args.reference))
    fig = figure7(rows, order, out / "figure7.png")
    print(f"done in {time.perf_counter() - t0:.0f} s: {runs_path}, {out / 'summary.md'}"
          + (f", {fig}" if fig else " (no matplotlib: no figure)") + f", {out / 'maps'}/")
    if failures:
        print(f"{len(failures)} run(s) failed (their errors are in runs.csv, column error; a rerun retries them):",
              file=sys.stderr)
        for r in failures:
            print(f"  {r['map']} {r['agent']} seed {r['seed']}: {r['error']}", file=sys.stderr)
        return EXIT_FAILED_RUNS
    return 0
