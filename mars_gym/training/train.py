"""Train the PPO marker selector: MaskablePPO (sb3-contrib) with MultiInputPolicy on MarsExplore-v0.

    python train/train.py [--config CONFIG.yaml] [--run runs/ppo] [--timesteps N] [--resume]
                          [--export agents/models/ppo_selector.zip]
    mars-gym-train ...    (the same, installed as a console script)

Trains on procedurally generated maps only, evaluates on held-out generated maps with a maskable
EvalCallback, saves checkpoints, tensorboard logs and, in the run folder (as rl-zoo does):
config.yaml, model.zip, best_model.zip, evaluations.npz, checkpoints/, tb/. ``--resume`` goes on
from the newest checkpoint. It prints env steps/s and simulated poses/s. With
``behaviour_cloning`` in the config, the policy is first fitted to a scripted rule's choices (MSP by
default) on training maps, then PPO goes on from there.
"""

from __future__ import annotations

import argparse
import importlib.resources
import json
import re
import shutil
import sys
import time
from pathlib import Path

import yaml

from mars_gym import __version__
from mars_gym.files import atomic_path, write_atomic
from mars_gym.mapgen import MapSampler
from mars_gym.observation import feature_names


def env_kwargs(cfg: dict, seeds: list[int]) -> dict:
    """MarsExploreEnv keywords of the training (or evaluation) environment of a config."""
    e = cfg["env"]
    return {
        "map": MapSampler(e["families"], tuple(e["size"]), e["style"], range(seeds[0], seeds[1])),
        "preset": e["preset"],
        "robot": dict(e.get("robot") or {}),
        "max_markers": int(e["max_markers"]),
        "observation": str(e.get("observation", "v2")),
        "marker_features": e.get("marker_features") or (),
        "completion_check": bool(e.get("completion_check", True)),
        "reward_scale": float(e.get("reward_scale", 1000.0)),
    }


#: the shipped hyperparameters and training env (package data); a config file gives the keys it changes
DEFAULT_CONFIG = Path(str(importlib.resources.files("mars_gym.training") / "ppo.yaml"))


#: tables whose keys go on to another library or the robot as they are: any key is allowed
OPEN_TABLES = ("ppo", "ppo.policy_kwargs", "env.robot")


def merge_config(base: dict, override: dict, where: str = "") -> dict:
    """``override`` over ``base``, key by key into nested tables; outside ``OPEN_TABLES``, a key
    that ``base`` lacks is a typo."""
    out = dict(base)
    for key, value in override.items():
        name = f"{where}{key}"
        if key not in base and where.rstrip(".") not in OPEN_TABLES:
            raise ValueError(f"unknown key {name!r}; known: {sorted(base)}")
        if isinstance(base.get(key), dict) and isinstance(value, dict):
            out[key] = merge_config(base[key], value, f"{name}.")
        else:
            out[key] = value
    return out


def load_config(path: Path) -> dict:
    """A training config: the keys it gives over the defaults of ppo.yaml (``DEFAULT_CONFIG``), checked before
    anything is made, so that a partial config runs and a bad one fails naming file and key."""
    if not path.is_file():
        raise ValueError(f"no config file {path}")
    try:
        given = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML ({exc})") from exc
    if not isinstance(given, dict):
        raise ValueError(f"{path}: a config is a mapping of keys, got {type(given).__name__}")
    defaults = yaml.safe_load(DEFAULT_CONFIG.read_text())
    try:
        cfg = merge_config(defaults, given)
        for key in ("total_timesteps", "n_envs", "eval_freq", "n_eval_episodes", "checkpoint_freq"):
            if not isinstance(cfg[key], int) or isinstance(cfg[key], bool) or cfg[key] < 1:
                raise ValueError(f"{key!r} must be an integer >= 1, got {cfg[key]!r}")
        for key in ("train_seeds", "eval_seeds", "size"):
            value = cfg["env"][key]
            if not (isinstance(value, list) and len(value) == 2 and all(isinstance(v, int) for v in value)):
                raise ValueError(f"'env.{key}' must be a list of two integers, got {value!r}")
        from mars_gym.envs import MarsExploreEnv

        MarsExploreEnv(**env_kwargs(cfg, cfg["env"]["train_seeds"]))  # families, preset, robot, observation
    except (ValueError, TypeError, KeyError) as exc:
        raise ValueError(f"{path}: {exc}") from exc
    return cfg


def make_env_fn(kwargs: dict, rank: int, seed: int):
    def _init():
        import gymnasium as gym
        from stable_baselines3.common.monitor import Monitor

        env = gym.make("mars_gym:MarsExplore-v0", **kwargs)
        env.reset(seed=seed + rank)
        return Monitor(env, info_keywords=("poses", "completeness"))

    return _init


def latest_checkpoint(run: Path) -> Path | None:
    found = []
    for p in (run / "checkpoints").glob("*_steps.zip"):
        m = re.search(r"_(\d+)_steps\.zip$", p.name)
        if m:
            found.append((int(m.group(1)), p))
    return max(found)[1] if found else None


def build_callbacks(cfg, run: Path, eval_env, n_envs: int):
    from sb3_contrib.common.maskable.callbacks import MaskableEvalCallback
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback

    class SpeedCallback(BaseCallback):
        """Prints env steps/s and simulated poses/s (poses summed over the envs' infos)."""

        def __init__(self, every_s: float = 30.0):
            super().__init__()
            self.every_s = every_s

        def _on_training_start(self):
            self.t0 = self.t_last = time.perf_counter()
            self.steps0 = self.num_timesteps
            self.poses = 0

        def _on_step(self):
            self.poses += sum(int(i.get("step_poses", 0)) for i in self.locals["infos"])
            now = time.perf_counter()
            if now - self.t_last >= self.every_s:
                self.t_last = now
                self.report()
            return True

        def report(self):
            dt = max(1e-9, time.perf_counter() - self.t0)
            steps = self.num_timesteps - self.steps0
            print(f"[speed] {self.num_timesteps} steps: {steps / dt:,.0f} env steps/s, "
                  f"{self.poses / dt:,.0f} simulated poses/s", flush=True)

        def _on_training_end(self):
            self.report()

    per_env = lambda n: max(1, int(n) // n_envs)  # callback frequencies count VecEnv steps
    eval_cb = MaskableEvalCallback(eval_env, best_model_save_path=str(run), log_path=str(run),
                                   eval_freq=per_env(cfg["eval_freq"]), n_eval_episodes=int(cfg["n_eval_episodes"]),
                                   deterministic=True, verbose=1)
    ckpt_cb = CheckpointCallback(save_freq=per_env(cfg["checkpoint_freq"]), save_path=str(run / "checkpoints"),
                                 name_prefix="ppo")
    return CallbackList([SpeedCallback(), eval_cb, ckpt_cb])


def collect_rule_demos(kwargs: dict, episodes: int, seed: int, rule: str = "proximity"):
    """Observations, masks and the slot a scripted rule picks, from ``episodes`` runs on training maps.

    Steps where the rule's marker is not among the observed slots are skipped."""
    import numpy as np

    from mars_gym.envs import MarsExploreEnv
    from mars_gym.selection import select

    env = MarsExploreEnv(**{**kwargs, "action_type": "marker"})  # the rule may pick a marker no slot holds
    rng = np.random.default_rng(seed)
    obs_list, masks, actions = [], [], []
    obs, _ = env.reset(seed=seed)
    for _ in range(episodes):
        while True:
            marker = select(rule, env.marker_view(), rng)
            slots = env.slot_ids()
            hit = np.flatnonzero(slots == marker)
            if hit.size:
                obs_list.append({k: v.copy() for k, v in obs.items()})
                masks.append(env.action_masks().copy())
                actions.append(int(hit[0]))
            obs, _, terminated, truncated, _ = env.step(marker)
            if terminated or truncated:
                break
        obs, _ = env.reset()
    return obs_list, np.array(masks), np.array(actions)


def behaviour_clone(model, demos, epochs: int, batch_size: int = 256) -> float:
    """Warm start: fit the policy's masked action distribution to the demonstrations (cross-entropy).
    Returns the final share of demonstrations whose action the policy ranks first."""
    import numpy as np
    import torch as th

    obs_list, masks, actions = demos
    keys = obs_list[0].keys()
    obs = {k: th.as_tensor(np.stack([o[k] for o in obs_list])) for k in keys}
    acts = th.as_tensor(actions)
    policy = model.policy
    optimizer = th.optim.Adam(policy.parameters(), lr=1e-3)
    n = acts.shape[0]
    gen = th.Generator().manual_seed(0)
    for _ in range(epochs):
        order = th.randperm(n, generator=gen)
        for start in range(0, n, batch_size):
            idx = order[start : start + batch_size]
            batch = {k: v[idx] for k, v in obs.items()}
            dist = policy.get_distribution(batch, action_masks=masks[idx.numpy()])
            loss = -dist.log_prob(acts[idx]).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
    with th.no_grad():
        dist = policy.get_distribution(obs, action_masks=masks)
        agree = (dist.distribution.probs.argmax(dim=1) == acts).float().mean().item()
    return agree


def export(run: Path, cfg: dict, target: Path) -> None:
    """Copy the best model (else the final one) and its env settings to ``target`` (atomically)."""
    source = run / "best_model.zip" if (run / "best_model.zip").is_file() else run / "model.zip"
    with atomic_path(target) as tmp:
        shutil.copyfile(source, tmp)
    e = cfg["env"]
    meta = {"max_markers": int(e["max_markers"]), "observation": str(e.get("observation", "v2")),
            "marker_features": list(feature_names(e.get("marker_features") or ())),
            "trained_on": {k: e[k] for k in ("families", "size", "style", "train_seeds", "preset")},
            "source": str(source)}
    meta_path = target.with_suffix(".json")
    write_atomic(meta_path, json.dumps(meta, indent=2) + "\n")
    print(f"exported {source} -> {target} ({target.stat().st_size / 1e6:.2f} MB) and {meta_path}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="train.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--config", default=str(DEFAULT_CONFIG),
                        help="YAML; the keys it gives replace those of the shipped ppo.yaml")
    parser.add_argument("--run", default="runs/ppo", help="run folder")
    parser.add_argument("--timesteps", type=int, default=None, help="override total_timesteps")
    parser.add_argument("--n-envs", type=int, default=None)
    parser.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in --run")
    parser.add_argument("--export", default=None, help="copy the best model here when done")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)

    try:
        cfg = load_config(Path(args.config))
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.timesteps is not None:
        cfg["total_timesteps"] = int(args.timesteps)
    if args.n_envs is not None:
        cfg["n_envs"] = int(args.n_envs)
    run = Path(args.run)
    if run.exists() and not args.resume and latest_checkpoint(run) is not None:
        print(f"error: {run} holds checkpoints; pass --resume to go on, or choose another --run", file=sys.stderr)
        return 2
    run.mkdir(parents=True, exist_ok=True)
    write_atomic(run / "config.yaml", yaml.safe_dump(cfg, sort_keys=False))

    from sb3_contrib import MaskablePPO
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    n_envs = int(cfg["n_envs"])
    seed = int(cfg.get("seed", 0))
    train_kwargs = env_kwargs(cfg, cfg["env"]["train_seeds"])
    eval_kwargs = env_kwargs(cfg, cfg["env"]["eval_seeds"])
    fns = [make_env_fn(train_kwargs, i, seed) for i in range(n_envs)]
    venv = SubprocVecEnv(fns, start_method="spawn") if n_envs > 1 else DummyVecEnv(fns)
    venv.seed(seed)
    # the eval env is a VecEnv of the training env's type (SB3 warns otherwise)
    eval_fns = [make_env_fn(eval_kwargs, 0, 12345)]
    eval_env = SubprocVecEnv(eval_fns, start_method="spawn") if n_envs > 1 else DummyVecEnv(eval_fns)
    tb = str(run / "tb")
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        tb = None
        print("tensorboard is not installed: no tensorboard logs")
    checkpoint = latest_checkpoint(run) if args.resume else None
    if checkpoint is not None:
        print(f"resuming from {checkpoint}")
        model = MaskablePPO.load(checkpoint, env=venv, tensorboard_log=tb)
        remaining = max(0, int(cfg["total_timesteps"]) - model.num_timesteps)
    else:
        model = MaskablePPO("MultiInputPolicy", venv, seed=seed, verbose=0, tensorboard_log=tb, **cfg["ppo"])
        remaining = int(cfg["total_timesteps"])
        bc = cfg.get("behaviour_cloning") or {}
        if int(bc.get("episodes", 0)) > 0:
            t_bc = time.perf_counter()
            demos = collect_rule_demos(train_kwargs, int(bc["episodes"]), seed + 777, bc.get("rule", "proximity"))
            agree = behaviour_clone(model, demos, int(bc.get("epochs", 5)))
            print(f"behaviour cloning of {bc.get('rule', 'proximity')}: {len(demos[2])} steps of "
                  f"{bc['episodes']} episodes, policy agrees on {100 * agree:.1f} % "
                  f"({time.perf_counter() - t_bc:.0f} s)", flush=True)
    callbacks = build_callbacks(cfg, run, eval_env, n_envs)
    t0 = time.perf_counter()
    progress = not args.no_progress
    if progress:
        try:
            import rich  # noqa: F401
            import tqdm  # noqa: F401
        except ImportError:
            progress = False
    model.learn(total_timesteps=remaining, callback=callbacks, progress_bar=progress,
                reset_num_timesteps=checkpoint is None, tb_log_name="ppo")
    with atomic_path(run / "model.zip") as tmp:
        model.save(tmp)
    wall = time.perf_counter() - t0
    write_atomic(run / "train_time.json", json.dumps({"wall_s": wall, "timesteps": model.num_timesteps}) + "\n")
    print(f"trained {model.num_timesteps} steps in {wall:.0f} s; run folder {run}")
    venv.close()
    eval_env.close()
    if args.export:
        export(run, cfg, Path(args.export))
    return 0


if __name__ == "__main__":
    sys.exit(main())
