"""Validation of the learned selector during training (``validation`` of the config): every
``freq`` steps the greedy policy runs the same paired episodes as the scripted rule, on generated
maps that training never draws; the geometric-mean ratio of poses picks ``best_model.zip`` and
``validation.csv`` holds the curve."""

from __future__ import annotations

import csv
import io
import json
import math
import time
from pathlib import Path

import numpy as np

from mars_gym.files import atomic_path, write_atomic

from .config import env_kwargs

__all__ = ["validation_episodes", "validation_env", "validation_baseline", "validate", "run_validation",
           "read_validation", "append_validation", "VALIDATION_COLUMNS"]


def validation_episodes(cfg: dict) -> list[tuple[str, int, int]]:
    """(family, map seed, start seed) of every validation episode: the base env's families, size and style."""
    lo, hi = cfg["validation"]["map_seeds"]
    return [(family, map_seed, start) for family in cfg["env"]["families"] for map_seed in range(lo, hi)
            for start in range(int(cfg["validation"]["start_seeds"]))]


def validation_env(cfg: dict, family: str, map_seed: int, max_episode_poses: int | None = None, **options):
    """The training env of the config (``env_kwargs``) on one generated validation map; ``options``
    override keywords (a scripted rule's ``env_options``)."""
    from mars_gym.envs import MarsExploreEnv
    from mars_gym.mapgen import generate
    from mars_gym.world import World

    e = cfg["env"]
    grid = generate(family, *e["size"], seed=map_seed, style=e["style"])
    world = World.from_image(grid, name=f"{family}_{e['style']}_{map_seed}")
    return MarsExploreEnv(**{**env_kwargs(cfg, maps=world), "max_episode_poses": max_episode_poses, **options})


def validation_baseline(cfg: dict, run: Path) -> list[dict]:
    """The rule's poses on the validation episodes (computed once per run folder)."""
    path = run / "validation_baseline.json"
    if path.is_file():
        return json.loads(path.read_text())
    import agents

    rule = "ttr" if cfg["warm_start"].get("rule", "ttr") == "ttr" else "msp"
    out = []
    for family, map_seed, start in validation_episodes(cfg):
        agent = agents.make(rule)
        env = validation_env(cfg, family, map_seed, **agent.env_options)
        r = agents.run_episode(agent, env, seed=start)
        out.append({"family": family, "map_seed": map_seed, "start": start, "agent": rule,
                    "poses": int(r["poses"]), "completeness": float(r["completeness"])})
    write_atomic(path, json.dumps(out, indent=1) + "\n")
    return out


def validate(policy, cfg: dict, baseline: list[dict]) -> dict:
    """The greedy policy on the validation episodes: geometric-mean ratio of poses to the rule's,
    paired episode by episode; an episode past ``pose_limit`` x the rule's poses is truncated."""
    limit = float(cfg["validation"]["pose_limit"])
    ratios, completeness, truncated, decisions, poses = [], [], 0, 0, 0
    t0 = time.perf_counter()
    greedy = policy.frozen_actor()  # the weights do not change during a validation
    for b in baseline:
        env = validation_env(cfg, b["family"], b["map_seed"], max_episode_poses=int(limit * b["poses"]))
        obs, info = env.reset(seed=b["start"])
        while True:
            obs, _, terminated, trunc, info = env.step(greedy(obs, env.action_masks()))
            if terminated or trunc:
                break
        truncated += int(trunc)
        ratios.append(info["poses"] / b["poses"])
        completeness.append(info["completeness"] - b["completeness"])
        decisions += info["decisions"]
        poses += info["poses"]
    return {"ratio": float(np.exp(np.mean(np.log(ratios)))), "worst": float(max(ratios)),
            "wins": int(sum(r < 1 for r in ratios)), "episodes": len(ratios), "truncated": truncated,
            "completeness_gap": float(np.mean(completeness)), "decisions": decisions, "poses": poses,
            "seconds": time.perf_counter() - t0}


VALIDATION_COLUMNS = ("timesteps", "ratio", "worst", "wins", "episodes", "truncated", "completeness_gap",
                      "decisions", "poses", "seconds", "best")


def append_validation(run: Path, row: dict) -> None:
    """One row more in validation.csv, the file rewritten atomically."""
    path = run / "validation.csv"
    rows = read_validation(run)
    rows.append({k: row[k] for k in VALIDATION_COLUMNS})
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
          f"completeness {result['completeness_gap']:+.3f} pt; {result['seconds']:.0f} s)"
          f"{' best' if result['best'] else ''}", flush=True)
    return result
