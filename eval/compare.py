"""Paired comparison of two agents from a runs.csv of eval.py: how sure is "A needs fewer poses"?

    python eval/compare.py RUNS.csv --agent ttr --baseline msp [--group PREFIX ...] [--boot N]

Per map, the mean poses of each agent over the start seeds both ran (same seeds: paired); the
ratio agent / baseline per map; their geometric mean with a 95 % bootstrap interval (maps drawn
with replacement, then seeds within each map); the share of maps the agent wins; the worst
ratio; the lowest completeness of each; and every truncated run. ``--group`` splits the maps by
name prefix (e.g. ``dungeon_ houseexpo_``) and reports each group and all together.
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np


def paired_runs(rows: list[dict], agent: str, baseline: str) -> dict[str, dict[str, tuple[list, list]]]:
    """map -> {"poses": (agent's, baseline's), "mc": (...)} over the seeds both ran, in seed order."""
    by = defaultdict(dict)
    for r in rows:
        if r["agent"] in (agent, baseline):
            by[(r["map"], r["agent"])][int(r["seed"])] = r
    out = {}
    for m in sorted({k[0] for k in by}):
        a, b = by.get((m, agent), {}), by.get((m, baseline), {})
        seeds = sorted(set(a) & set(b))
        if seeds:
            out[m] = {key: ([float(a[s][key]) for s in seeds], [float(b[s][key]) for s in seeds])
                      for key in ("poses", "completeness")}
            out[m]["truncated"] = ([a[s]["truncated"] == "True" for s in seeds],
                                   [b[s]["truncated"] == "True" for s in seeds])
    return out


def geomean_ratio(pairs: dict, boot: int, rng: np.random.Generator) -> dict:
    maps = sorted(pairs)
    a = [np.asarray(pairs[m]["poses"][0]) for m in maps]
    b = [np.asarray(pairs[m]["poses"][1]) for m in maps]
    ratios = np.array([x.mean() / y.mean() for x, y in zip(a, b)])
    estimate = float(np.exp(np.log(ratios).mean()))
    draws = np.empty(boot)
    for i in range(boot):
        pick = rng.integers(len(maps), size=len(maps))
        logs = []
        for j in pick:
            s = rng.integers(a[j].size, size=a[j].size)  # the same seeds for both: paired
            logs.append(np.log(a[j][s].mean() / b[j][s].mean()))
        draws[i] = np.exp(np.mean(logs))
    lo, hi = np.quantile(draws, [0.025, 0.975])
    return {"maps": len(maps), "seeds": int(sum(x.size for x in a)), "geomean": estimate,
            "ci95": (float(lo), float(hi)),
            "wins": float(np.mean(ratios < 1.0)), "worst": float(ratios.max()),
            "worst_map": maps[int(ratios.argmax())],
            "lowest_mc": (min(min(pairs[m]["completeness"][0]) for m in maps),
                          min(min(pairs[m]["completeness"][1]) for m in maps)),
            "mean_mc": (float(np.mean([np.mean(pairs[m]["completeness"][0]) for m in maps])),
                        float(np.mean([np.mean(pairs[m]["completeness"][1]) for m in maps]))),
            "truncated": (int(sum(sum(pairs[m]["truncated"][0]) for m in maps)),
                          int(sum(sum(pairs[m]["truncated"][1]) for m in maps)))}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", type=Path)
    parser.add_argument("--agent", required=True)
    parser.add_argument("--baseline", required=True)
    parser.add_argument("--group", nargs="*", default=[], help="map name prefixes to report apart")
    parser.add_argument("--boot", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0, help="of the bootstrap")
    args = parser.parse_args(argv)
    if not args.runs.is_file():
        print(f"error: {args.runs}: no such file", file=sys.stderr)
        return 2
    with args.runs.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    pairs = paired_runs(rows, args.agent, args.baseline)
    if not pairs:
        print(f"error: {args.runs}: no map where both {args.agent!r} and {args.baseline!r} ran the same seed",
              file=sys.stderr)
        return 2
    groups = [(g, {m: v for m, v in pairs.items() if m.startswith(g)}) for g in args.group] + [("all", pairs)]
    print(f"| maps | n maps | seeds | {args.agent} / {args.baseline} (geomean) | 95 % CI | wins | worst | "
          f"mean MC % ({args.agent}, {args.baseline}) | lowest MC % | truncated |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, sub in groups:
        if not sub:
            continue
        r = geomean_ratio(sub, args.boot, np.random.default_rng(args.seed))
        print(f"| {name} | {r['maps']} | {r['seeds']} | {r['geomean']:.3f} | {r['ci95'][0]:.3f}-{r['ci95'][1]:.3f} | "
              f"{100 * r['wins']:.0f} % | {r['worst']:.2f} ({r['worst_map']}) | "
              f"{r['mean_mc'][0]:.2f}, {r['mean_mc'][1]:.2f} | {r['lowest_mc'][0]:.2f}, {r['lowest_mc'][1]:.2f} | "
              f"{r['truncated'][0]}, {r['truncated'][1]} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
