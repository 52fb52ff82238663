"""Learning curve of a training run: eval return and poses against timesteps (docs/).

    python train/plot_curve.py runs/ppo_unknown [runs/ppo_base ...] --out docs/learning_curve.png

Reads each run's evaluations.npz (MaskableEvalCallback). The return is -(poses after the initial
rotation) / reward_scale minus the charge for uncovered space, so -return x reward_scale is the
poses an episode cost, uncovered space included ("pose cost").
"""

from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path

import numpy as np
import yaml

from mars_gym import __version__
from mars_gym.files import write_atomic


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="plot_curve.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("runs", nargs="+")
    parser.add_argument("--out", default="docs/learning_curve.png")
    parser.add_argument("--reference", type=float, default=None, help="a pose cost to draw, e.g. MSP's")
    parser.add_argument("--reference-label", default="MSP")
    args = parser.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for run in map(Path, args.runs):
        data = np.load(run / "evaluations.npz")
        cfg = yaml.safe_load((run / "config.yaml").read_text())
        scale = float(cfg["env"].get("reward_scale", 1000.0))
        steps = data["timesteps"]
        ret = data["results"].mean(axis=1)
        std = data["results"].std(axis=1)
        label = f"{run.name} ({', '.join(cfg['env'].get('marker_features') or ['base'])})"
        axes[0].plot(steps, ret, marker="o", label=label)
        axes[0].fill_between(steps, ret - std, ret + std, alpha=0.2)
        axes[1].plot(steps, -ret * scale, marker="o", label=label)
    if args.reference is not None:
        axes[1].axhline(args.reference, color="k", linestyle="--", label=args.reference_label)
    axes[0].set_title("eval return (held-out generated maps)")
    axes[1].set_title("pose cost = -return x reward_scale")
    for ax in axes:
        ax.set_xlabel("timesteps")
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
