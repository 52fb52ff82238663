"""Paired comparison of two agents from a runs.csv of eval.py: how sure is "A needs fewer poses"?

    python eval/compare.py RUNS.csv --agent ttr --baseline msp [--group PREFIX ...] [--boot N]

Per map, the mean poses of each agent over the start seeds both ran (same seeds: paired); the
ratio agent / baseline per map; their geometric mean with a 95 % bootstrap interval (maps, then
seeds within each map; ``mars_gym.evaluation.stats``); the share of paired episodes the agent
wins; the worst ratio; the lowest completeness of each; and every truncated run. ``--group``
splits the maps by name prefix (e.g. ``dungeon_ houseexpo_``) and reports each group and all
together.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from mars_gym import __version__
from mars_gym.evaluation.stats import paired_poses, ratio_summary


def _episodes(rows, agent, maps):
    return [r for r in rows if r["agent"] == agent and r["map"] in maps and not r.get("error")]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="compare.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("runs", type=Path)
    parser.add_argument("--agent", required=True)
    parser.add_argument("--baseline", required=True)
    parser.add_argument("--group", nargs="*", default=[], help="map name prefixes to report apart")
    parser.add_argument("--boot", type=int, default=10_000, help="bootstrap resamples")
    parser.add_argument("--seed", type=int, default=0, help="of the bootstrap")
    args = parser.parse_args(argv)
    if not args.runs.is_file():
        print(f"error: {args.runs}: no such file", file=sys.stderr)
        return 2
    with args.runs.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    pairs = paired_poses(rows, args.agent, args.baseline)
    if not pairs:
        print(f"error: {args.runs}: no map where both {args.agent!r} and {args.baseline!r} ran the same seed",
              file=sys.stderr)
        return 2
    groups = [(g, [p for p in pairs if p.map.startswith(g)]) for g in args.group] + [("all", pairs)]
    print(f"| maps | n maps | paired episodes | {args.agent} / {args.baseline} (geomean) | 95 % CI | wins | worst | "
          f"mean MC % ({args.agent}, {args.baseline}) | lowest MC % | truncated |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, sub in groups:
        if not sub:
            continue
        r = ratio_summary(sub, n_resamples=args.boot, seed=args.seed)
        names = {p.map for p in sub}
        seeds = {(p.map, s) for p in sub for s in p.seeds}
        mc, trunc = [], []
        for agent in (args.agent, args.baseline):
            eps = [e for e in _episodes(rows, agent, names) if (e["map"], int(e["seed"])) in seeds]
            values = [float(e["completeness"]) for e in eps]
            mc.append((sum(values) / len(values), min(values)))
            trunc.append(sum(e["truncated"] == "True" for e in eps))
        ci = f"{r.ci95[0]:.3f}-{r.ci95[1]:.3f}" if r.ci95 else "n/a (one seed)"
        print(f"| {name} | {r.maps} | {r.episodes} | {r.geomean:.3f} | {ci} | {100 * r.win_rate:.0f} % | "
              f"{r.worst:.2f} ({r.worst_map}) | {mc[0][0]:.2f}, {mc[1][0]:.2f} | {mc[0][1]:.2f}, {mc[1][1]:.2f} | "
              f"{trunc[0]}, {trunc[1]} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
