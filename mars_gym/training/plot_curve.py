"""Learning curve of a training run: the validation ratio of poses to the rule against env steps.

    python train/plot_curve.py runs/ppo [runs/other ...] --out docs/learning_curve.png

Reads each run's validation.csv (train.py): the geometric mean, over the paired validation
episodes, of the policy's poses over the rule's (``ttr``), the worst episode's ratio and the
share of episodes won; the best model of each run is marked. Where a run validates on several
sets (``validation.sets``: robots, sensors), a third panel draws each set's ratio, named by its
entry in the run's config.yaml.
"""

from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path

import yaml

from mars_gym import __version__
from mars_gym.files import write_atomic

from .train import read_validation


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="plot_curve.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("runs", nargs="+")
    parser.add_argument("--out", default="docs/learning_curve.png")
    parser.add_argument("--reference", type=float, action="append", default=[],
                        help="a ratio to draw (e.g. MSP's poses over ttr's on the validation episodes)")
    parser.add_argument("--reference-label", action="append", default=[])
    args = parser.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [Path(r) for r in args.runs]
    tables = {}
    for run in runs:
        rows = read_validation(run)
        if not rows:
            print(f"error: {run} has no validation.csv rows", file=sys.stderr)
            return 2
        tables[run] = rows
    per_set = any(len(_set_ratios(row)) > 1 for rows in tables.values() for row in rows)
    fig, axes = plt.subplots(1, 3 if per_set else 2, figsize=(17 if per_set else 11, 4))
    for run, rows in tables.items():
        steps = [int(r["timesteps"]) for r in rows]
        ratio = [float(r["ratio"]) for r in rows]
        worst = [float(r["worst"]) for r in rows]
        wins = [int(r["wins"]) / int(r["episodes"]) for r in rows]
        line, = axes[0].plot(steps, ratio, marker="o", label=f"{run.name}: geometric mean")
        axes[0].plot(steps, worst, linestyle=":", color=line.get_color(), label=f"{run.name}: worst episode")
        best = [(s, r) for s, r, row in zip(steps, ratio, rows) if row["best"] == "1"]
        if best:
            axes[0].plot(*best[-1], marker="*", markersize=14, color=line.get_color(), linestyle="none",
                         label=f"{run.name}: best model")
        axes[1].plot(steps, wins, marker="o", color=line.get_color(), label=run.name)
        if per_set:
            names = _set_names(run)
            for i in range(max(len(_set_ratios(row)) for row in rows)):
                points = [(s, _set_ratios(row)[i]) for s, row in zip(steps, rows) if len(_set_ratios(row)) > i]
                label = names[i] if i < len(names) else f"set {i}"
                axes[2].plot(*zip(*points), marker=".", label=f"{run.name}: {label}" if len(runs) > 1 else label)
    axes[0].axhline(1.0, color="k", linestyle="--", label="the rule (ttr)")
    for value, label in zip(args.reference, args.reference_label + [""] * len(args.reference)):
        axes[0].axhline(value, color="grey", linestyle="-.", label=label or f"{value}")
    axes[0].set_title("validation: poses / ttr's poses (paired episodes)")
    axes[1].set_title("validation: share of episodes with fewer poses than ttr")
    if per_set:
        axes[2].axhline(1.0, color="k", linestyle="--")
        axes[2].set_title("validation: poses / ttr's poses, per set")
    for ax in axes:
        ax.set_xlabel("env steps (decisions) of PPO after the warm start")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    write_atomic(Path(args.out), buf.getvalue())
    print(args.out)
    return 0


def _set_ratios(row: dict) -> list[float]:
    """A validation row's per-set ratios (``set_ratios``, ';'-separated; none in older runs)."""
    text = row.get("set_ratios") or ""
    return [float(v) for v in text.split(";") if v]


def _set_names(run: Path) -> list[str]:
    """Short names of a run's validation sets, from its config.yaml: the keys each set changes."""
    path = run / "config.yaml"
    if not path.is_file():
        return []
    sets = (yaml.safe_load(path.read_text()) or {}).get("validation", {}).get("sets") or [{}]
    names = []
    for i, entry in enumerate(sets):
        words = [f"{entry['preset']} robot" if "preset" in entry else ""]
        words += [f"{k}={v}" for k, v in sorted((entry.get("robot") or {}).items())]
        words += [entry["sensor"]] if "sensor" in entry else []
        names.append(f"{i}: " + (" ".join(w for w in words if w) or "base"))
    return names


if __name__ == "__main__":
    sys.exit(main())
