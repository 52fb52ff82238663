"""How often an agent decides, and what holding a choice longer costs: the env's ``decision`` setting.

    python studies/decision_frequency.py [--agents ttr msp] [--maps 2] [--seeds 2] [--out FILE.json]

Runs each agent under ``decision="target"`` (Algorithm 1: asked at every target's end) and
``decision="region"`` (the choice holds for the chosen marker's cluster, ``ttr`` choosing inside
it) on generated maps that no table reports (seeds from 500000, 200 x 300, the map3 preset at
m2p 20, the learned selector's test robot), with the completion check on, as training runs. Prints
per agent and setting the mean poses, the agent's decisions (env steps) and the targets per
episode, and the poses per decision.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

import agents
from mars_gym.envs import MarsExploreEnv
from mars_gym.envs.mars_explore import DECISIONS
from mars_gym.files import write_atomic
from mars_gym.mapgen import FAMILIES, generate
from mars_gym.world import World

FIRST_SEED = 500_000


def episode(agent, env, seed: int) -> dict:
    """One episode through ``env.step``: poses, the agent's decisions (steps) and the targets set."""
    obs, info = env.reset(seed=seed)
    agent.reset(env, obs, info, seed=seed)
    steps = 0
    while True:
        obs, _, terminated, truncated, info = env.step(agent.act(env, obs, info))
        steps += 1
        if terminated or truncated:
            break
    return {"poses": info["poses"], "decisions": steps, "targets": info["decisions"],
            "completeness": info["completeness"], "truncated": bool(truncated)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--agents", nargs="+", default=["ttr", "msp"])
    parser.add_argument("--maps", type=int, default=2, help="maps per family")
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--out", default=None, help="write every episode here (JSON)")
    args = parser.parse_args(argv)
    rows = []
    for family in FAMILIES:
        for map_seed in range(FIRST_SEED, FIRST_SEED + args.maps):
            world = World.from_image(generate(family, 200, 300, seed=map_seed, style="map3"),
                                     name=f"{family}_map3_{map_seed}")
            for decision in DECISIONS:
                for name in args.agents:
                    agent = agents.make(name)
                    env = MarsExploreEnv(map=world, preset="map3", robot={"m2p": 20}, completion_check=True,
                                         decision=decision, **agent.env_options)
                    for seed in range(args.seeds):
                        rows.append({"map": world.name, "agent": name, "decision": decision, "seed": seed,
                                     **episode(agent, env, seed)})
    print("| agent | decision | episodes | poses | decisions | targets | poses per decision | MC % |")
    print("|---|---|---|---|---|---|---|---|")
    for name in args.agents:
        for decision in DECISIONS:
            g = [r for r in rows if r["agent"] == name and r["decision"] == decision]
            mean = {k: float(np.mean([r[k] for r in g])) for k in ("poses", "decisions", "targets", "completeness")}
            print(f"| {name} | {decision} | {len(g)} | {mean['poses']:,.0f} | {mean['decisions']:,.0f} | "
                  f"{mean['targets']:,.0f} | {mean['poses'] / mean['decisions']:.1f} | {mean['completeness']:.2f} |")
    if args.out:
        write_atomic(Path(args.out), json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
