"""How many poses one target takes, with no cap: the measurement the explorer's pose cap per target
is sized from (docs/design.md, "Commitment").

    python studies/target_poses.py [--agents msp mst a3 frontier] [--maps N] [--out FILE.json]

Runs each agent, with Algorithm 1's commitment and the cap turned off, on generated maps that no
table reports (mars_gym.mapgen, seeds from 500000, which neither training nor validation draws),
at two scales: 300 x 450 with the map2 preset and 200 x 300 with the map3 preset. Prints per
agent the quantiles and the largest poses per target, in poses and in units of the default cap's
base, the poses to drive the map's half-perimeter (H + W) / speed.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

import agents
from mars_gym.config import preset as make_preset
from mars_gym.envs import MarsExploreEnv
from mars_gym.files import write_atomic
from mars_gym.mapgen import FAMILIES, generate
from mars_gym.world import World

SCALES = (("map2", (300, 450)), ("map3", (200, 300)))
FIRST_SEED = 500_000
NO_CAP = 10**12


def target_poses(agent_name: str, world: World, preset: str, seed: int) -> tuple[list[int], dict]:
    """Poses of every target of one episode (one env step each), and the episode's metrics."""
    agent = agents.make(agent_name, seed=seed)
    options = dict(agent.env_options)
    env = MarsExploreEnv(map=world, preset=preset, target_pose_cap=NO_CAP, **options)
    obs, info = env.reset(seed=seed)
    agent.reset(env, obs, info, seed=seed)
    per_target = []
    while True:
        obs, _, terminated, truncated, info = env.step(agent.act(env, obs, info))
        if info["step_poses"] > 0:
            per_target.append(int(info["step_poses"]))
        if terminated or truncated:
            return per_target, env.unwrapped.metrics()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--agents", nargs="+", default=["msp", "ttr", "mst", "a3", "frontier"])
    parser.add_argument("--maps", type=int, default=1, help="maps per family and scale")
    parser.add_argument("--out", default=None, help="write the figures as JSON here")
    args = parser.parse_args(argv)
    report = {}
    for name in args.agents:
        ratios, poses, runs = [], [], []
        for preset, (h, w) in SCALES:
            for family in FAMILIES:
                for i in range(args.maps):
                    seed = FIRST_SEED + i
                    world = World.from_image(generate(family, h, w, seed=seed, style=preset),
                                             name=f"{family}_{seed}_{preset}")
                    per_target, m = target_poses(name, world, preset, seed)
                    base = (h + w) / make_preset(preset).speed_px
                    poses += per_target
                    ratios += [p / base for p in per_target]
                    runs.append({"map": world.name, "poses": m["poses"], "completeness": m["completeness"],
                                 "targets": len(per_target), "max_target_poses": max(per_target, default=0),
                                 "max_over_half_perimeter": max(per_target, default=0) / base})
        p = np.asarray(poses)
        r = np.asarray(ratios)
        report[name] = {
            "targets": int(p.size),
            "poses_q50_q99_q999_max": [float(np.quantile(p, q)) for q in (0.5, 0.99, 0.999)] + [int(p.max())],
            "half_perimeters_q999_max": [float(np.quantile(r, 0.999)), float(r.max())],
            "runs": runs,
        }
        print(f"{name}: {p.size} targets; poses per target median {np.median(p):.0f}, "
              f"99.9 % {np.quantile(p, 0.999):.0f}, max {p.max()}; max {r.max():.3f} half-perimeters")
        for run in runs:
            print(f"  {run['map']}: {run['poses']} poses, {run['completeness']:.2f} %, {run['targets']} targets, "
                  f"longest {run['max_target_poses']} ({run['max_over_half_perimeter']:.3f})")
    if args.out:
        write_atomic(Path(args.out), json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
