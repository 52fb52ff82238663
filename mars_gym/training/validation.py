"""Validation of the learned selector during training (``validation`` of the config): every
``freq`` steps the greedy policy runs the same paired episodes as the scripted rule, on generated
maps that training never draws; the geometric-mean ratio of poses picks ``best_model.zip`` and
``validation.csv`` holds the curve.

The episodes span ``validation.sets``: each set is an env entry over the base env, as a curriculum
entry is (a robot, a map style and size, a sensor), so that model selection sees every robot and
sensor the model will be tested with, not the base robot alone. ``validation.csv`` keeps each
set's ratio beside the overall one (``set_ratios``)."""

from __future__ import annotations

import csv
import io
import json
import math
import time
from pathlib import Path

import numpy as np

from mars_gym.files import atomic_path, write_atomic

from .config import env_kwargs, env_processes, validation_sets

__all__ = ["validation_sets", "validation_episodes", "validation_env", "validation_baseline", "validate",
           "run_validation", "read_validation", "append_validation", "in_processes", "VALIDATION_COLUMNS"]


def validation_episodes(cfg: dict) -> list[tuple[int, str, int, int]]:
    """(set, family, map seed, start seed) of every validation episode: each set's families, its
    size and style, the config's map seeds and starts."""
    lo, hi = cfg["validation"]["map_seeds"]
    return [(index, family, map_seed, start) for index, env in enumerate(validation_sets(cfg))
            for family in env["families"] for map_seed in range(lo, hi)
            for start in range(int(cfg["validation"]["start_seeds"]))]


def validation_env(cfg: dict, family: str, map_seed: int, max_episode_poses: int | None = None,
                   set_index: int = 0, **options):
    """The env of validation set ``set_index`` (``env_kwargs`` of its section) on one generated
    validation map; ``options`` override keywords (a scripted rule's ``env_options``)."""
    from mars_gym.envs import MarsExploreEnv
    from mars_gym.mapgen import generate
    from mars_gym.world import World

    e = validation_sets(cfg)[set_index]
    grid = generate(family, *e["size"], seed=map_seed, style=e["style"])
    world = World.from_image(grid, name=f"{family}_{e['style']}_{map_seed}")
    kwargs = {**env_kwargs(cfg, e, maps=world), "max_episode_poses": max_episode_poses, **options}
    if kwargs["observation"] == "none":  # a rule that reads no observation: the run's extra features are the policy's
        kwargs["marker_features"] = ()
    return MarsExploreEnv(**kwargs)


def validation_baseline(cfg: dict, run: Path) -> list[dict]:
    """The rule's poses on the validation episodes (computed once per run folder)."""
    path = run / "validation_baseline.json"
    episodes = validation_episodes(cfg)
    if path.is_file():
        saved = json.loads(path.read_text())
        if [(b.get("set", 0), b["family"], b["map_seed"], b["start"]) for b in saved] == episodes:
            return saved
        raise ValueError(f"{path} holds other validation episodes than the config's validation.sets, map_seeds "
                         "and start_seeds; a run keeps its validation (move the file aside to make it again)")
    rule = "ttr" if cfg["warm_start"].get("rule", "ttr") == "ttr" else "msp"
    tasks = [(rule, cfg, set_index, family, map_seed, start) for set_index, family, map_seed, start in episodes]
    out = in_processes(_rule_episode, tasks, env_processes(cfg, len(tasks)))
    write_atomic(path, json.dumps(out, indent=1) + "\n")
    return out


def _rule_episode(rule: str, cfg: dict, set_index: int, family: str, map_seed: int, start: int) -> dict:
    """One baseline episode of the scripted rule (a process of ``in_processes`` runs it)."""
    import agents

    agent = agents.make(rule)
    env = validation_env(cfg, family, map_seed, set_index=set_index, **agent.env_options)
    r = agents.run_episode(agent, env, seed=start)
    return {"set": set_index, "family": family, "map_seed": map_seed, "start": start, "agent": rule,
            "poses": int(r["poses"]), "completeness": float(r["completeness"])}


def _policy_episode(greedy, cfg: dict, b: dict, max_episode_poses: int) -> dict:
    """The greedy policy on baseline episode ``b``, cut at ``max_episode_poses``."""
    env = validation_env(cfg, b["family"], b["map_seed"], max_episode_poses=max_episode_poses,
                         set_index=int(b.get("set", 0)))
    obs, info = env.reset(seed=b["start"])
    while True:
        obs, _, terminated, trunc, info = env.step(greedy(obs, env.action_masks()))
        if terminated or trunc:
            break
    return {"poses": info["poses"], "completeness": info["completeness"], "decisions": info["decisions"],
            "truncated": bool(trunc)}


def in_processes(function, tasks: list[tuple], processes: int, costs: list[float] | None = None) -> list:
    """``function(*task)`` for every task, in order. With ``processes`` > 1 they run in that many
    spawned processes (``concurrent.futures``), the costliest first so that none is left to run
    alone at the end; an episode depends on its task only, so the answers are those of one process."""
    if processes <= 1 or len(tasks) <= 1:
        return [function(*task) for task in tasks]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    order = sorted(range(len(tasks)), key=lambda i: -costs[i]) if costs is not None else range(len(tasks))
    with ProcessPoolExecutor(min(processes, len(tasks)), mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {i: pool.submit(function, *tasks[i]) for i in order}
        return [futures[i].result() for i in range(len(tasks))]


def validate(policy, cfg: dict, baseline: list[dict], processes: int | None = None) -> dict:
    """The greedy policy on the validation episodes: geometric-mean ratio of poses to the rule's,
    paired episode by episode; an episode past ``pose_limit`` x the rule's poses is truncated. The
    episodes run in ``processes`` processes (default the config's ``env_processes``); the result
    does not depend on how many. Spawned processes import the caller's main module, so a script
    that calls this with more than one needs Python's ``if __name__ == "__main__":`` guard."""
    limit = float(cfg["validation"]["pose_limit"])
    t0 = time.perf_counter()
    greedy = policy.frozen_actor()  # the weights do not change during a validation
    tasks = [(greedy, cfg, b, int(limit * b["poses"])) for b in baseline]
    costs = [b["poses"] for b in baseline]  # the rule's poses: the longest episodes start first
    runs = in_processes(_policy_episode, tasks, env_processes(cfg, len(tasks)) if processes is None else processes,
                        costs)
    ratios = [r["poses"] / b["poses"] for r, b in zip(runs, baseline, strict=True)]
    completeness = [r["completeness"] - b["completeness"] for r, b in zip(runs, baseline, strict=True)]
    sets = [int(b.get("set", 0)) for b in baseline]
    truncated = sum(int(r["truncated"]) for r in runs)
    decisions = sum(r["decisions"] for r in runs)
    poses = sum(r["poses"] for r in runs)
    logs, sets = np.log(ratios), np.array(sets)
    set_ratios = ";".join(f"{np.exp(logs[sets == i].mean()):.4f}" for i in sorted(set(sets.tolist())))
    return {"ratio": float(np.exp(logs.mean())), "worst": float(max(ratios)), "set_ratios": set_ratios,
            "wins": int(sum(r < 1 for r in ratios)), "episodes": len(ratios), "truncated": truncated,
            "completeness_gap": float(np.mean(completeness)), "decisions": decisions, "poses": poses,
            "seconds": time.perf_counter() - t0}


VALIDATION_COLUMNS = ("timesteps", "ratio", "worst", "wins", "episodes", "truncated", "completeness_gap",
                      "decisions", "poses", "seconds", "best", "set_ratios")


def append_validation(run: Path, row: dict) -> None:
    """One row more in validation.csv, the file rewritten atomically."""
    path = run / "validation.csv"
    rows = read_validation(run)
    rows.append(row)
    rows = [{k: r.get(k, "") for k in VALIDATION_COLUMNS} for r in rows]  # rows of older runs: no set_ratios
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=VALIDATION_COLUMNS)
    writer.writeheader()
    writer.writerows(rows)
    write_atomic(path, buf.getvalue())


def read_validation(run: Path) -> list[dict]:
    path = run / "validation.csv"
    if not path.is_file():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def run_validation(model, cfg: dict, run: Path, baseline: list[dict]) -> dict:
    """Validate the model now, append the row to validation.csv and save ``best_model.zip`` when it
    is the best so far (lowest ratio, nothing truncated, completeness kept)."""
    result = validate(model.policy, cfg, baseline)
    best = min((float(r["ratio"]) for r in read_validation(run) if r["best"] == "1"), default=math.inf)
    result["timesteps"] = int(model.num_timesteps)
    result["best"] = int(result["truncated"] == 0 and result["completeness_gap"] > -0.1 and result["ratio"] < best)
    if result["best"]:
        with atomic_path(run / "best_model.zip") as tmp:
            model.save(tmp)
    append_validation(run, result)
    print(f"[validation] {result['timesteps']} steps: poses / rule = {result['ratio']:.3f} (worst "
          f"{result['worst']:.2f}, wins {result['wins']}/{result['episodes']}, truncated {result['truncated']}, "
          f"completeness {result['completeness_gap']:+.3f} pt; per set {result['set_ratios']}; "
          f"{result['seconds']:.0f} s)"
          f"{' best' if result['best'] else ''}", flush=True)
    return result
