"""How ttr's turn weight was chosen: ttr / msp poses per weight, on generated maps only.

    python studies/tune_ttr.py [--weights 0 1 2 3 5 8] [--jobs 2]

Maps: mars_gym.mapgen, the four families at two scales (300 x 450 with the map2 preset, 200 x 300
with map3), map seeds 600000-600001, which no table reports and neither training nor validation
draws; start seed 0. Prints per weight the geometric mean and the worst of ttr's poses over MSP's.
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np

WEIGHTS = (0.0, 1.0, 2.0, 3.0, 5.0, 8.0)


def run(args):
    """One episode of ttr (weight args[-1]) or, for weight None, of msp; poses and coverage."""
    import agents
    from mars_gym.envs import MarsExploreEnv
    from mars_gym.mapgen import generate
    from mars_gym.world import World
    fam, preset, h, w, mseed, seed, tw = args
    world = World.from_image(generate(fam, h, w, seed=mseed, style=preset), name=f"{fam}_{mseed}_{preset}")
    agent = agents.make("ttr", seed=seed, turn_weight=tw) if tw is not None else agents.make("msp", seed=seed)
    env = MarsExploreEnv(map=world, preset=preset, **agent.env_options)
    r = agents.run_episode(agent, env, seed=seed)
    return args, r["poses"], r["completeness"], r["truncated"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="tune_ttr.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--weights", type=float, nargs="+", default=list(WEIGHTS), help="turn weights to try")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes")
    args = parser.parse_args(argv)
    if args.jobs < 1 or any(w < 0 for w in args.weights):
        parser.error("--jobs must be >= 1 and every --weights value >= 0")
    tasks = []
    for preset, (h, w) in (("map2", (300, 450)), ("map3", (200, 300))):
        for fam in ("bsp", "office", "warehouse", "cave"):
            for mseed in (600000, 600001):
                for tw in (None, *args.weights):
                    tasks.append((fam, preset, h, w, mseed, 0, tw))
    with ProcessPoolExecutor(args.jobs) as pool:
        res = list(pool.map(run, tasks))
    by = {}
    for args, poses, comp, tr in res:
        key = args[:6]
        by.setdefault(key, {})[args[6]] = (poses, comp, tr)
    for tw in args.weights:
        ratios = [v[tw][0] / v[None][0] for v in by.values()]
        comp = [v[tw][1] for v in by.values()]
        truncated = sum(v[tw][2] for v in by.values())
        print(f"w={tw}: geomean ttr/msp {np.exp(np.mean(np.log(ratios))):.3f}, worst {max(ratios):.3f}, "
              f"min MC {min(comp):.2f}, truncated {truncated}")
    print("msp min MC", min(v[None][1] for v in by.values()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
