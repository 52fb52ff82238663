"""Learning curve of a training run: the validation ratio of poses to the rule against env steps.

    python train/plot_curve.py runs/ppo [runs/other ...] --out docs/learning_curve.png

Reads each run's validation.csv (train.py): the geometric mean, over the paired validation
episodes, of the policy's poses over the rule's (``ttr``), the worst episode's ratio and the
share of episodes won; the best model of each run is marked.
"""

from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path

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

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for run in map(Path, args.runs):
        rows = read_validation(run)
        if not rows:
            print(f"error: {run} has no validation.csv rows", file=sys.stderr)
            return 2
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
    axes[0].axhline(1.0, color="k", linestyle="--", label="the rule (ttr)")
    for value, label in zip(args.reference, args.reference_label + [""] * len(args.reference)):
        axes[0].axhline(value, color="grey", linestyle="-.", label=label or f"{value}")
    axes[0].set_title("validation: poses / ttr's poses (paired episodes)")
    axes[1].set_title("validation: share of episodes with fewer poses than ttr")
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


if __name__ == "__main__":
    sys.exit(main())
