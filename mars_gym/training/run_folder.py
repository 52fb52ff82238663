"""A run folder: what training writes and how a run goes on from it.

    config.yaml            the merged config (a resume checks the config it is given against it)
    warm_start.zip / .json the warm-started model and its report
    checkpoints/           ppo_<steps>_steps.zip, written atomically
    validation_baseline.json, validation.csv, best_model.zip
    model.zip              the final model
    train_time.json        wall time and sessions, summed over resumes
    tb/                    TensorBoard logs (where tensorboard is installed)
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

from mars_gym.files import atomic_path, write_atomic

from .config import env_kwargs, stages, total_timesteps
from .validation import read_validation

#: a checkpoint's file name, ppo_<steps>_steps.zip
CHECKPOINT_NAME = re.compile(r"_(\d+)_steps\.zip$")

__all__ = ["latest_checkpoint", "checkpoint_steps", "save_checkpoint", "save_model", "add_train_time", "export"]


def latest_checkpoint(run: Path) -> Path | None:
    """The checkpoint of the most steps in ``run/checkpoints``, or None."""
    found = [(int(m.group(1)), p) for p in (run / "checkpoints").glob("*_steps.zip")
             if (m := CHECKPOINT_NAME.search(p.name))]
    return max(found)[1] if found else None


def checkpoint_steps(path: Path) -> int:
    """The PPO steps a checkpoint's name records (0 for any other model: a warm start)."""
    m = CHECKPOINT_NAME.search(Path(path).name)
    return int(m.group(1)) if m else 0


def save_checkpoint(model, run: Path) -> Path:
    """``run/checkpoints/ppo_<steps>_steps.zip``, written atomically."""
    path = run / "checkpoints" / f"ppo_{model.num_timesteps}_steps.zip"
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        model.save(tmp)
    return path


def save_model(model, path: Path) -> None:
    """The model at ``path``, written atomically."""
    with atomic_path(path) as tmp:
        model.save(tmp)


def add_train_time(run: Path, wall_s: float, timesteps: int) -> dict:
    """Add this session's wall time to ``train_time.json`` (summed over the sessions of a run)."""
    path = run / "train_time.json"
    times = json.loads(path.read_text()) if path.is_file() else {}
    times = {"wall_s": float(times.get("wall_s", 0.0)) + wall_s, "timesteps": int(timesteps),
             "sessions": int(times.get("sessions", 0)) + 1}
    write_atomic(path, json.dumps(times) + "\n")
    return times


def export(run: Path, cfg: dict, target: Path) -> None:
    """Copy the best model (else the final one) and its env settings to ``target`` (atomically)."""
    source = run / "best_model.zip" if (run / "best_model.zip").is_file() else run / "model.zip"
    with atomic_path(target) as tmp:
        shutil.copyfile(source, tmp)
    e = cfg["env"]
    kwargs = env_kwargs(cfg, maps=())  # the settings the model reads; no maps drawn
    # a worker with a domain draws its robot per episode: its domain stands for the robot
    robots = sorted({json.dumps({**({"domain": env["domain"]} if env.get("domain") else
                                    {"preset": env["preset"], "robot": env.get("robot") or {}}),
                                 "sensor": env.get("sensor", "ideal"), "pose": env.get("pose", "exact"),
                                 "movers": env.get("movers", "static")},
                                sort_keys=True)
                     for _, _, envs in stages(cfg) for env in envs})
    rows = read_validation(run)
    best = [r for r in rows if r["best"] == "1"]
    meta = {"max_markers": kwargs["max_markers"], "observation": kwargs["observation"],
            "marker_features": list(kwargs["marker_features"]),
            "policy": "mars_gym.training.policy.MarkerSetPolicy",
            "critic_truth": bool(kwargs["critic_truth"]),  # the critic read the truth in training (not the actor)
            "trained_on": {"families": e["families"], "train_seeds": e["train_seeds"],
                           "robots": [json.loads(r) for r in robots],
                           "sizes": sorted({tuple(env["size"]) for _, _, envs in stages(cfg) for env in envs}),
                           "timesteps": int(best[-1]["timesteps"]) if best and source.name == "best_model.zip"
                           else total_timesteps(cfg)},
            "validation": {"map_seeds": cfg["validation"]["map_seeds"], "size": e["size"], "style": e["style"],
                           "preset": kwargs["preset"], "robot": kwargs["robot"], "sensor": kwargs["sensor"],
                           "pose": kwargs["pose"], "movers": kwargs["movers"],
                           "sets": cfg["validation"].get("sets") or [{}],
                           "ratio_to_rule": float(best[-1]["ratio"]) if best else None},
            "source": source.name}
    meta["trained_on"]["sizes"] = [list(s) for s in meta["trained_on"]["sizes"]]
    meta_path = target.with_suffix(".json")
    write_atomic(meta_path, json.dumps(meta, indent=2) + "\n")
    print(f"exported {source} -> {target} ({target.stat().st_size / 1e6:.2f} MB) and {meta_path}")
