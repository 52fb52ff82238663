"""Decision cost of the agents: ``python eval/decision_cost.py [--map M] [--agents A ...] [--decisions N]``.

For each agent, one episode on ``--map`` (with its preset) runs for ``--decisions`` decisions; the
process CPU time of the agent's ``act`` calls and of the env's steps are reported apart, so that an
agent's own work (frontier search, selection rule, network) can be compared with the simulation
it drives. The step's share that builds the agent's observation (observation v2 for the learned
selector, none for the scripted rules) is reported too: a decision's cost is ``act`` plus it.
Compilation is done first, on a short warm-up episode, and excluded.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import agents
from mars_gym import __version__
from mars_gym.config import default_preset_name
from mars_gym.config import preset as make_preset
from mars_gym.envs import MarsExploreEnv
from mars_gym.world import MapError, load_map


def _episode(name: str, world, preset: str, decisions: int, seed: int, model: str | None = None) -> dict:
    agent = agents.make(name, seed=seed, **({"model_path": model} if model and name == "ppo" else {}))
    env = MarsExploreEnv(map=world, preset=preset, **agent.env_options)
    observe_s = _time_observations(env)
    obs, info = env.reset(seed=seed)
    observe_s[0] = 0.0
    t = time.process_time()
    agent.reset(env, obs, info, seed=seed)
    act_s, step_s, n = time.process_time() - t, 0.0, 0
    done = False
    while n < decisions and not done:
        t = time.process_time()
        choice = agent.act(env, obs, info)
        act_s += time.process_time() - t
        t = time.process_time()
        obs, _, term, trunc, info = env.step(choice)
        step_s += time.process_time() - t
        done = term or trunc
        n += 1
    per = 1000.0 / max(1, n)
    return {"agent": name, "decisions": n, "poses": info["poses"], "act_s": act_s, "step_s": step_s,
            "observe_s": observe_s[0], "act_ms_per_decision": per * act_s,
            "observe_ms_per_decision": per * observe_s[0],
            "decision_ms": per * (act_s + observe_s[0]), "finished": bool(done)}


def _time_observations(env) -> list[float]:
    """Accumulates the CPU seconds of this env's observation builder (a bench's instrument: the
    observer's ``observe`` is wrapped on this env alone)."""
    observer = env.unwrapped.observer
    observe = observer.observe
    total = [0.0]

    def timed(*args, **kwargs):
        t = time.process_time()
        out = observe(*args, **kwargs)
        total[0] += time.process_time() - t
        return out

    observer.observe = timed
    return total


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="decision_cost.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--map", default="map3")
    parser.add_argument("--preset", default=None, help="default: a built-in map's own, else map2")
    parser.add_argument("--agents", nargs="+", default=["msp", "frontier", "frontier-cost"])
    parser.add_argument("--decisions", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--model", default=None, help="the ppo agent's model (default the shipped one)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    try:
        if args.decisions < 1 or args.seed < 0:
            raise ValueError(f"--decisions must be >= 1 and --seed >= 0, got {args.decisions} and {args.seed}")
        world = load_map(args.map)  # once, for every episode
        preset = args.preset or default_preset_name(world.builtin_name)
        make_preset(preset)  # an unknown preset fails here
        for name in args.agents:
            if name not in agents.names():
                raise ValueError(f"--agents: unknown agent {name!r}; known agents: {agents.names()}")
        if args.model is not None and not Path(args.model).is_file():
            raise ValueError(f"--model: no model file {args.model}")
    except (MapError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    results = []
    for name in args.agents:
        _episode(name, world, preset, 3, args.seed, args.model)  # compiles the kernels this agent uses
        results.append(_episode(name, world, preset, args.decisions, args.seed, args.model))
    if args.json:
        print(json.dumps({"map": args.map, "preset": preset, "results": results}))
        return 0
    print(f"{args.map} (preset {preset}), up to {args.decisions} decisions, CPU seconds")
    print(f"{'agent':<14} {'decisions':>9} {'poses':>10} {'act s':>8} {'step s':>8} {'act ms':>8} "
          f"{'obs ms':>8} {'decision ms':>12}")
    for r in results:
        print(f"{r['agent']:<14} {r['decisions']:>9} {r['poses']:>10,} {r['act_s']:>8.2f} {r['step_s']:>8.2f} "
              f"{r['act_ms_per_decision']:>8.3f} {r['observe_ms_per_decision']:>8.3f} {r['decision_ms']:>12.3f}")
    print("act ms and obs ms: per decision; decision ms: the two together (the observation is part of the step)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
