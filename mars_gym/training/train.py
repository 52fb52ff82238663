"""Train the learned marker selector: MaskablePPO (sb3-contrib) with ``MarkerSetPolicy``.

    python train/train.py [--config CONFIG.yaml] [--run runs/ppo] [--resume]
                          [--export agents/models/ppo_selector.zip]
    mars-gym-train ...    (the same, installed as a console script)

On generated maps only:

1. **Warm start** (``warm_start``): behaviour cloning of a scripted rule (``ttr``), DAgger rounds
   in which the cloned policy drives and the rule relabels what it saw, then the critic fitted to
   the Monte Carlo returns of the cloned policy. Saved as ``warm_start.zip``.
2. **MaskablePPO** through the ``curriculum``: stages of env steps, each with one env per worker
   (families, map sizes, robots). Checkpoints every ``checkpoint_freq`` steps.
3. **Validation** (``validation``): every ``freq`` steps the greedy policy runs the same paired
   episodes as the rule (generated maps that training never draws); the geometric-mean ratio of
   poses picks ``best_model.zip``. ``validation.csv`` holds the curve.

The run folder holds config.yaml, warm_start.zip/.json, checkpoints/, validation.csv,
validation_baseline.json, best_model.zip, model.zip, train_time.json and tb/. ``--resume`` goes
on from the newest checkpoint (or from the warm start) in the stage it belongs to, so a run
longer than a session finishes over several. It prints decisions/s and simulated poses/s.
"""

from __future__ import annotations

import argparse
import csv
import importlib.resources
import io
import json
import math
import re
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from mars_gym import __version__
from mars_gym.files import atomic_path, write_atomic
from mars_gym.mapgen import MapSampler
from mars_gym.observation import feature_names

#: the shipped hyperparameters and training env (package data); a config file gives the keys it changes
DEFAULT_CONFIG = Path(str(importlib.resources.files("mars_gym.training") / "ppo.yaml"))

#: tables whose keys go on to another library or the robot as they are: any key is allowed
OPEN_TABLES = ("ppo", "policy", "env.robot")

#: keys a curriculum entry may change
STAGE_ENV_KEYS = ("families", "size", "style", "preset", "robot")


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


def worker_env(cfg: dict, entry: dict | None = None) -> dict:
    """The env section of one worker: the base ``env`` with a curriculum entry's keys over it."""
    env = dict(cfg["env"])
    for key, value in (entry or {}).items():
        if key not in STAGE_ENV_KEYS:
            raise ValueError(f"curriculum: unknown env key {key!r}; an entry may change {list(STAGE_ENV_KEYS)}")
        env[key] = value
    return env


def env_kwargs(cfg: dict, env: dict | None = None, seeds: list[int] | None = None) -> dict:
    """MarsExploreEnv keywords of a worker env section (default the base ``env``), drawing maps from
    ``seeds`` (default ``train_seeds``)."""
    e = cfg["env"] if env is None else env
    lo, hi = seeds or e["train_seeds"]
    return {
        "map": MapSampler(e["families"], tuple(e["size"]), e["style"], range(lo, hi)),
        "preset": e["preset"],
        "robot": dict(e.get("robot") or {}),
        "max_markers": int(e["max_markers"]),
        "observation": str(e.get("observation", "v2")),
        "marker_features": e.get("marker_features") or (),
        "completion_check": bool(e.get("completion_check", True)),
        "reward_scale": float(e.get("reward_scale", 1000.0)),
        "shaping_gamma": float(cfg["ppo"]["gamma"]) if e.get("shaping", False) else None,
    }


def stages(cfg: dict) -> list[tuple[int, int, list[dict]]]:
    """(first step, last step, worker env sections) of each curriculum stage."""
    out, start = [], 0
    for stage in cfg["curriculum"]:
        end = start + int(stage["timesteps"])
        out.append((start, end, [worker_env(cfg, entry) for entry in stage["envs"]]))
        start = end
    return out


def total_timesteps(cfg: dict) -> int:
    return stages(cfg)[-1][1]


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
        check_config(cfg)
    except (ValueError, TypeError, KeyError) as exc:
        raise ValueError(f"{path}: {exc}") from exc
    return cfg


def _positive_int(where: str, value) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise ValueError(f"{where!r} must be an integer >= 1, got {value!r}")
    return value


def check_config(cfg: dict) -> None:
    """Every key that training reads, and every worker env built once (families, preset, robot)."""
    from mars_gym.envs import MarsExploreEnv

    _positive_int("checkpoint_freq", cfg["checkpoint_freq"])
    for key in ("train_seeds", "size"):
        value = cfg["env"][key]
        if not (isinstance(value, list) and len(value) == 2 and all(isinstance(v, int) for v in value)):
            raise ValueError(f"'env.{key}' must be a list of two integers, got {value!r}")
    if not isinstance(cfg["curriculum"], list) or not cfg["curriculum"]:
        raise ValueError("'curriculum' must be a list of stages")
    workers = None
    for i, stage in enumerate(cfg["curriculum"]):
        if not isinstance(stage, dict) or set(stage) != {"timesteps", "envs"}:
            raise ValueError(f"'curriculum[{i}]' must have exactly 'timesteps' and 'envs', got {stage!r}")
        _positive_int(f"curriculum[{i}].timesteps", stage["timesteps"])
        if not isinstance(stage["envs"], list) or not stage["envs"]:
            raise ValueError(f"'curriculum[{i}].envs' must be a list of env entries")
        if workers is not None and len(stage["envs"]) != workers:
            raise ValueError(f"'curriculum[{i}].envs' has {len(stage['envs'])} workers, stage 0 has {workers}: "
                             "every stage needs the same number")
        workers = len(stage["envs"])
    for _, _, envs in stages(cfg):
        for env in envs:
            MarsExploreEnv(**env_kwargs(cfg, env))
    val = cfg["validation"]
    seeds = val["map_seeds"]
    if not (isinstance(seeds, list) and len(seeds) == 2 and seeds[1] > seeds[0]):
        raise ValueError(f"'validation.map_seeds' must be [first, stop], got {seeds!r}")
    lo, hi = cfg["env"]["train_seeds"]
    if seeds[0] < hi and lo < seeds[1]:
        raise ValueError(f"'validation.map_seeds' {seeds} overlap 'env.train_seeds' {[lo, hi]}")
    for key in ("start_seeds", "freq"):
        _positive_int(f"validation.{key}", val[key])
    ws = cfg["warm_start"]
    for key in ("episodes", "dagger_rounds", "dagger_episodes", "epochs", "value_episodes", "value_epochs"):
        if not isinstance(ws[key], int) or ws[key] < 0:
            raise ValueError(f"'warm_start.{key}' must be an integer >= 0, got {ws[key]!r}")


# --- environments ---------------------------------------------------------------------------------
def make_env_fn(kwargs: dict, rank: int, seed: int):
    def _init():
        import gymnasium as gym
        from stable_baselines3.common.monitor import Monitor

        env = gym.make("mars_gym:MarsExplore-v0", **kwargs)
        env.reset(seed=seed + rank)
        return Monitor(env, info_keywords=("poses", "completeness"))

    return _init


def make_vec_env(cfg: dict, envs: list[dict], seed: int):
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    fns = [make_env_fn(env_kwargs(cfg, env), rank, seed) for rank, env in enumerate(envs)]
    venv = SubprocVecEnv(fns, start_method="spawn") if len(fns) > 1 else DummyVecEnv(fns)
    venv.seed(seed)
    return venv


def latest_checkpoint(run: Path) -> Path | None:
    found = []
    for p in (run / "checkpoints").glob("*_steps.zip"):
        m = re.search(r"_(\d+)_steps\.zip$", p.name)
        if m:
            found.append((int(m.group(1)), p))
    return max(found)[1] if found else None


# --- warm start -----------------------------------------------------------------------------------
def collect_demos(kwargs: dict, episodes: int, seed: int, rule: str = "ttr", policy=None, rng_seed: int = 0):
    """Observations, masks and the slot ``rule`` picks, over ``episodes`` episodes on training maps.

    With ``policy`` None the rule drives (behaviour cloning); else the policy's greedy choice drives
    and the rule only labels (DAgger). States where the rule's marker is in no slot are not kept.
    Returns (observations, masks, actions, decisions driven).
    """
    from agents.ppo import greedy_slot
    from mars_gym.envs import MarsExploreEnv
    from mars_gym.selection import select

    env = MarsExploreEnv(**{**kwargs, "shaping_gamma": None, "action_type": "marker"})
    rng = np.random.default_rng(rng_seed)
    obs_list, masks, actions, driven = [], [], [], 0
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        while True:
            marker = select(rule, env.marker_view(), rng)
            slots = env.slot_ids()
            mask = env.action_masks().copy()
            hit = np.flatnonzero(slots == marker)
            if hit.size:
                obs_list.append({k: v.copy() for k, v in obs.items()})
                masks.append(mask)
                actions.append(int(hit[0]))
            if policy is not None:
                marker = int(slots[greedy_slot(policy, obs, mask)])
            obs, _, terminated, truncated, _ = env.step(marker)
            driven += 1
            if terminated or truncated:
                break
    return obs_list, np.array(masks), np.array(actions, dtype=np.int64), driven


def _stack(obs_list) -> dict:
    import torch as th

    return {k: th.as_tensor(np.stack([o[k] for o in obs_list])) for k in obs_list[0]}


def behaviour_clone(model, demos, epochs: int, batch_size: int = 256, lr: float = 1e-3, seed: int = 0) -> float:
    """Fit the policy's masked action distribution to the demonstrations (cross-entropy).
    Returns the share of demonstrations whose action the policy ranks first."""
    import torch as th

    obs_list, masks, actions = demos[:3]
    obs = _stack(obs_list)
    acts = th.as_tensor(actions)
    policy = model.policy
    policy.set_training_mode(True)
    optimizer = th.optim.Adam(policy.parameters(), lr=lr)
    n = acts.shape[0]
    gen = th.Generator().manual_seed(seed)
    for _ in range(epochs):
        order = th.randperm(n, generator=gen)
        for start in range(0, n, batch_size):
            idx = order[start : start + batch_size]
            dist = policy.get_distribution({k: v[idx] for k, v in obs.items()}, action_masks=masks[idx.numpy()])
            loss = -dist.log_prob(acts[idx]).mean()
            optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
            optimizer.step()
    policy.set_training_mode(False)
    return agreement(policy, obs, masks, acts)


def agreement(policy, obs: dict, masks: np.ndarray, acts) -> float:
    import torch as th

    hits = 0
    with th.no_grad():
        for part, batch in _chunks(obs, acts.shape[0]):
            dist = policy.get_distribution(batch, action_masks=masks[part])
            hits += int((dist.distribution.probs.argmax(dim=1) == acts[part]).sum())
    return hits / max(1, acts.shape[0])


def _chunks(obs: dict, n: int, size: int = 1024):
    """(slice, observations of that slice) over ``n`` stacked observations: forward passes in
    pieces, not all at once."""
    for start in range(0, n, size):
        part = slice(start, start + size)
        yield part, {k: v[part] for k, v in obs.items()}


def collect_returns(policy, kwargs: dict, episodes: int, seed: int, gamma: float):
    """Observations and their discounted Monte Carlo returns, the policy sampling its actions as PPO will."""
    import torch as th

    from mars_gym.envs import MarsExploreEnv

    env = MarsExploreEnv(**kwargs)
    obs_all, returns = [], []
    gen = np.random.default_rng(seed)
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        ep_obs, rewards = [], []
        while True:
            mask = env.action_masks()
            with th.no_grad():
                tensors = {k: th.as_tensor(v).unsqueeze(0) for k, v in obs.items()}
                probs = policy.get_distribution(tensors, action_masks=mask[None]).distribution.probs[0].numpy()
            action = int(gen.choice(probs.shape[0], p=probs / probs.sum()))
            ep_obs.append(obs)
            obs, reward, terminated, truncated, _ = env.step(action)
            rewards.append(reward)
            if terminated or truncated:
                break
        g, ep_returns = 0.0, []
        for r in reversed(rewards):
            g = r + gamma * g
            ep_returns.append(g)
        obs_all.extend(ep_obs)
        returns.extend(reversed(ep_returns))
    return obs_all, np.asarray(returns, dtype=np.float32)


def fit_value(model, obs_list, returns, epochs: int, batch_size: int = 256, lr: float = 1e-3, seed: int = 0) -> float:
    """Fit the critic (its MLP and value head; the shared encoder stays as cloned) to the returns.
    Returns the explained variance after fitting."""
    import torch as th

    policy = model.policy
    obs = _stack(obs_list)
    target = th.as_tensor(returns)
    with th.no_grad():
        features = th.cat([policy.extract_features(batch, policy.vf_features_extractor)
                           for _, batch in _chunks(obs, target.shape[0])])
    params = list(policy.mlp_extractor.critic.parameters()) + list(policy.value_net.parameters())
    optimizer = th.optim.Adam(params, lr=lr)
    gen = th.Generator().manual_seed(seed)
    value = lambda f: policy.value_net(policy.mlp_extractor.forward_critic(f)).squeeze(-1)  # noqa: E731
    for _ in range(epochs):
        order = th.randperm(target.shape[0], generator=gen)
        for start in range(0, target.shape[0], batch_size):
            idx = order[start : start + batch_size]
            loss = th.nn.functional.mse_loss(value(features[idx]), target[idx])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
    from stable_baselines3.common.utils import explained_variance

    with th.no_grad():
        pred = value(features)
    return float(explained_variance(pred.numpy(), target.numpy()))


def warm_start(model, cfg: dict, run: Path, seed: int) -> dict:
    """Behaviour cloning, DAgger and the value pre-fit (``warm_start`` of the config)."""
    ws = cfg["warm_start"]
    rule = ws.get("rule", "ttr")
    first = [env_kwargs(cfg, env) for env in stages(cfg)[0][2]]
    report: dict = {"rule": rule, "rounds": []}
    t0 = time.perf_counter()
    obs_all, masks_all, acts_all = [], [], []  # every round's labels, aggregated (DAgger)
    for round_ in range(int(ws["dagger_rounds"]) + 1):
        episodes = int(ws["episodes"]) if round_ == 0 else int(ws["dagger_episodes"])
        policy = None if round_ == 0 else model.policy
        if episodes == 0:
            continue
        t_round = time.perf_counter()
        before, driven = len(obs_all), 0
        for i in range(episodes):  # one episode per env of stage 1, in turn
            o, m, a, d = collect_demos(first[i % len(first)], 1, seed + 1000 * round_ + i, rule, policy,
                                       rng_seed=seed + i)
            obs_all += o
            masks_all += list(m)
            acts_all += list(a)
            driven += d
        labels = len(obs_all) - before
        if not labels:
            continue
        demos = (obs_all, np.array(masks_all), np.array(acts_all, dtype=np.int64))
        agree = behaviour_clone(model, demos, int(ws["epochs"]), seed=seed + round_)
        report["rounds"].append({"round": round_, "driver": rule if policy is None else "policy",
                                 "episodes": episodes, "decisions": driven, "labels": labels,
                                 "labels_total": len(obs_all), "agreement": agree,
                                 "seconds": time.perf_counter() - t_round})
        print(f"[warm start] round {round_} ({'rule' if policy is None else 'policy'} drives): "
              f"{labels} labels of {driven} decisions, {len(obs_all)} in all; "
              f"policy agrees with {rule} on {100 * agree:.1f} %", flush=True)
    if int(ws["value_episodes"]) > 0:
        t_value = time.perf_counter()
        obs_list, returns = collect_returns(model.policy, first[0], int(ws["value_episodes"]), seed + 5000,
                                            float(cfg["ppo"]["gamma"]))
        ev = fit_value(model, obs_list, returns, int(ws["value_epochs"]), seed=seed)
        report["value"] = {"samples": len(returns), "explained_variance": ev, "mean_return": float(returns.mean()),
                           "seconds": time.perf_counter() - t_value}
        print(f"[warm start] value pre-fit on {len(returns)} Monte Carlo returns: explained variance {ev:.3f}",
              flush=True)
    report["seconds"] = time.perf_counter() - t0
    with atomic_path(run / "warm_start.zip") as tmp:
        model.save(tmp)
    write_atomic(run / "warm_start.json", json.dumps(report, indent=2) + "\n")
    return report


# --- validation -----------------------------------------------------------------------------------
def validation_episodes(cfg: dict) -> list[tuple[str, int, int]]:
    """(family, map seed, start seed) of every validation episode: the base env's families, size and style."""
    lo, hi = cfg["validation"]["map_seeds"]
    return [(family, map_seed, start) for family in cfg["env"]["families"] for map_seed in range(lo, hi)
            for start in range(int(cfg["validation"]["start_seeds"]))]


def _validation_env(cfg: dict, family: str, map_seed: int, max_episode_poses: int | None = None, **options):
    from mars_gym.envs import MarsExploreEnv
    from mars_gym.mapgen import generate
    from mars_gym.world import World

    e = cfg["env"]
    grid = generate(family, *e["size"], seed=map_seed, style=e["style"])
    world = World.from_image(grid, name=f"{family}_{e['style']}_{map_seed}")
    return MarsExploreEnv(map=world, preset=e["preset"], robot=dict(e.get("robot") or {}),
                          completion_check=bool(e.get("completion_check", True)),
                          max_episode_poses=max_episode_poses, **options)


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
        env = _validation_env(cfg, family, map_seed, **agent.env_options)
        r = agents.run_episode(agent, env, seed=start)
        out.append({"family": family, "map_seed": map_seed, "start": start, "agent": rule,
                    "poses": int(r["poses"]), "completeness": float(r["completeness"])})
    write_atomic(path, json.dumps(out, indent=1) + "\n")
    return out


def validate(policy, cfg: dict, baseline: list[dict]) -> dict:
    """The greedy policy on the validation episodes: geometric-mean ratio of poses to the rule's,
    paired episode by episode; an episode past ``pose_limit`` x the rule's poses is truncated."""
    from agents.ppo import greedy_slot

    e = cfg["env"]
    limit = float(cfg["validation"]["pose_limit"])
    ratios, completeness, truncated, decisions, poses = [], [], 0, 0, 0
    t0 = time.perf_counter()
    for b in baseline:
        env = _validation_env(cfg, b["family"], b["map_seed"], max_episode_poses=int(limit * b["poses"]),
                              max_markers=int(e["max_markers"]), observation=str(e["observation"]),
                              marker_features=feature_names(e.get("marker_features") or ()))
        obs, info = env.reset(seed=b["start"])
        while True:
            obs, _, terminated, trunc, info = env.step(greedy_slot(policy, obs, env.action_masks()))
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


def build_callbacks(cfg, run: Path, baseline: list[dict]):
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList

    class SpeedCallback(BaseCallback):
        """Prints decisions/s (env steps) and simulated poses/s, summed over the workers."""

        def __init__(self, every_s: float = 60.0):
            super().__init__()
            self.every_s = every_s

        def _on_training_start(self):
            self.t0 = self.t_last = time.perf_counter()
            self.steps0 = self.num_timesteps
            self.poses = 0

        def _on_step(self):
            self.poses += sum(int(i.get("step_poses", 0)) for i in self.locals["infos"])
            if time.perf_counter() - self.t_last >= self.every_s:
                self.t_last = time.perf_counter()
                self.report()
            return True

        def report(self):
            dt = max(1e-9, time.perf_counter() - self.t0)
            steps = self.num_timesteps - self.steps0
            print(f"[speed] {self.num_timesteps} steps: {steps / dt:,.0f} decisions/s (env steps/s), "
                  f"{self.poses / dt:,.0f} simulated poses/s", flush=True)

        def _on_training_end(self):
            self.report()

    class ValidationCallback(BaseCallback):
        """Validates every ``freq`` env steps and keeps the best model (lowest ratio, no truncation)."""

        def __init__(self, freq: int):
            super().__init__()
            self.freq = int(freq)

        def _on_training_start(self):
            done = read_validation(run)
            self.last = int(done[-1]["timesteps"]) if done else 0

        def _on_step(self):
            if self.num_timesteps - self.last >= self.freq:
                run_validation(self.model, cfg, run, baseline)
                self.last = self.num_timesteps
            return True

    class CheckpointCallback(BaseCallback):
        """Saves ``checkpoints/ppo_<steps>_steps.zip`` every ``freq`` env steps, atomically (SB3's
        own writes in place: a run killed while saving would leave a broken newest checkpoint)."""

        def __init__(self, freq: int):
            super().__init__()
            self.freq = int(freq)

        def _on_training_start(self):
            self.last = self.num_timesteps

        def _on_step(self):
            if self.num_timesteps - self.last >= self.freq:
                save_checkpoint(self.model, run)
                self.last = self.num_timesteps
            return True

    return CallbackList([SpeedCallback(), ValidationCallback(int(cfg["validation"]["freq"])),
                         CheckpointCallback(int(cfg["checkpoint_freq"]))])


def save_checkpoint(model, run: Path) -> Path:
    path = run / "checkpoints" / f"ppo_{model.num_timesteps}_steps.zip"
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        model.save(tmp)
    return path


def run_validation(model, cfg: dict, run: Path, baseline: list[dict]) -> dict:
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


def resume_problem(saved: dict, cfg: dict) -> str | None:
    """Why a run made with ``saved`` cannot go on under ``cfg`` (None when it can): everything
    must be the same, except that ``cfg`` may append stages to the curriculum (a longer run)."""
    for key in sorted(set(saved) | set(cfg)):
        if key != "curriculum" and saved.get(key) != cfg.get(key):
            return f"the run was made with another {key!r}"
    done = saved.get("curriculum") or []
    if cfg["curriculum"][: len(done)] != done:
        return "the curriculum given changes the run's stages (only stages appended are allowed)"
    return None


# --- export and main ------------------------------------------------------------------------------
def export(run: Path, cfg: dict, target: Path) -> None:
    """Copy the best model (else the final one) and its env settings to ``target`` (atomically)."""
    source = run / "best_model.zip" if (run / "best_model.zip").is_file() else run / "model.zip"
    with atomic_path(target) as tmp:
        shutil.copyfile(source, tmp)
    e = cfg["env"]
    robots = sorted({json.dumps({"preset": env["preset"], "robot": env.get("robot") or {}}, sort_keys=True)
                     for _, _, envs in stages(cfg) for env in envs})
    rows = read_validation(run)
    best = [r for r in rows if r["best"] == "1"]
    meta = {"max_markers": int(e["max_markers"]), "observation": str(e.get("observation", "v2")),
            "marker_features": list(feature_names(e.get("marker_features") or ())),
            "policy": "mars_gym.training.policy.MarkerSetPolicy",
            "trained_on": {"families": e["families"], "train_seeds": e["train_seeds"],
                           "robots": [json.loads(r) for r in robots],
                           "sizes": sorted({tuple(env["size"]) for _, _, envs in stages(cfg) for env in envs}),
                           "timesteps": int(best[-1]["timesteps"]) if best and source.name == "best_model.zip"
                           else total_timesteps(cfg)},
            "validation": {"map_seeds": cfg["validation"]["map_seeds"], "size": e["size"], "style": e["style"],
                           "preset": e["preset"], "robot": e.get("robot") or {},
                           "ratio_to_rule": float(best[-1]["ratio"]) if best else None},
            "source": source.name}
    meta["trained_on"]["sizes"] = [list(s) for s in meta["trained_on"]["sizes"]]
    meta_path = target.with_suffix(".json")
    write_atomic(meta_path, json.dumps(meta, indent=2) + "\n")
    print(f"exported {source} -> {target} ({target.stat().st_size / 1e6:.2f} MB) and {meta_path}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="train.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--config", default=None,
                        help="YAML; the keys it gives replace those of the shipped ppo.yaml (default: "
                             "that file; with --resume, the run's config.yaml)")
    parser.add_argument("--run", default="runs/ppo", help="run folder")
    parser.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in --run")
    parser.add_argument("--export", default=None, help="copy the best model here when done")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)

    run = Path(args.run)
    config = args.config
    if config is None:
        config = run / "config.yaml" if args.resume and (run / "config.yaml").is_file() else DEFAULT_CONFIG
    try:
        cfg = load_config(Path(config))
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    started = (run / "warm_start.zip").is_file() or latest_checkpoint(run) is not None
    if started and not args.resume:
        print(f"error: {run} holds a started run; pass --resume to go on, or choose another --run", file=sys.stderr)
        return 2
    if args.resume and (run / "config.yaml").is_file():
        problem = resume_problem(yaml.safe_load((run / "config.yaml").read_text()), cfg)
        if problem:
            print(f"error: {run}/config.yaml: {problem}; resume with --config {run}/config.yaml, or give a "
                  "config that only appends curriculum stages", file=sys.stderr)
            return 2
    run.mkdir(parents=True, exist_ok=True)
    write_atomic(run / "config.yaml", yaml.safe_dump(cfg, sort_keys=False))

    import torch as th
    from sb3_contrib import MaskablePPO

    from .policy import MarkerSetPolicy

    th.set_num_threads(1)  # the workers hold the other core
    seed = int(cfg.get("seed", 0))
    plan = stages(cfg)
    tb = str(run / "tb")
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        tb = None
    t0 = time.perf_counter()
    checkpoint = latest_checkpoint(run) if args.resume else None
    venv = None
    if checkpoint is not None:
        print(f"resuming from {checkpoint}", flush=True)
        model = MaskablePPO.load(checkpoint, device="cpu", tensorboard_log=tb)
    elif (run / "warm_start.zip").is_file():
        print(f"resuming from {run / 'warm_start.zip'}", flush=True)
        model = MaskablePPO.load(run / "warm_start.zip", device="cpu", tensorboard_log=tb)
    else:
        venv = make_vec_env(cfg, plan[0][2], seed)
        model = MaskablePPO(MarkerSetPolicy, venv, seed=seed, verbose=0, tensorboard_log=tb, device="cpu",
                            policy_kwargs=_policy_kwargs(cfg), **cfg["ppo"])
        warm_start(model, cfg, run, seed)
    baseline = validation_baseline(cfg, run)
    if not read_validation(run):
        run_validation(model, cfg, run, baseline)  # the warm start's point of the curve
    progress = not args.no_progress and _has_progress_bar()
    for index, (start, end, envs) in enumerate(plan):
        if model.num_timesteps >= end:
            continue
        if venv is None or index > 0:
            if venv is not None:
                venv.close()
            venv = make_vec_env(cfg, envs, seed + 100 * index + model.num_timesteps)
        model.set_env(venv)
        print(f"stage {index + 1}/{len(plan)}: steps {max(start, model.num_timesteps)}-{end}", flush=True)
        model.learn(total_timesteps=end - model.num_timesteps, callback=build_callbacks(cfg, run, baseline),
                    progress_bar=progress, reset_num_timesteps=False, tb_log_name="ppo")
        save_checkpoint(model, run)
    if venv is not None:
        venv.close()
    if not read_validation(run) or int(read_validation(run)[-1]["timesteps"]) < model.num_timesteps:
        run_validation(model, cfg, run, baseline)
    with atomic_path(run / "model.zip") as tmp:
        model.save(tmp)
    wall = time.perf_counter() - t0
    times = json.loads((run / "train_time.json").read_text()) if (run / "train_time.json").is_file() else {}
    times = {"wall_s": float(times.get("wall_s", 0.0)) + wall, "timesteps": int(model.num_timesteps),
             "sessions": int(times.get("sessions", 0)) + 1}
    write_atomic(run / "train_time.json", json.dumps(times) + "\n")
    print(f"trained {model.num_timesteps} steps ({wall:.0f} s in this session); run folder {run}")
    if args.export:
        export(run, cfg, Path(args.export))
    return 0


def _policy_kwargs(cfg: dict) -> dict:
    p = dict(cfg.get("policy") or {})
    critic_dim = int(p.pop("critic_dim", 128))
    return {"features_extractor_kwargs": p, "critic_dim": critic_dim}


def _has_progress_bar() -> bool:
    try:
        import rich  # noqa: F401
        import tqdm  # noqa: F401
    except ImportError:
        return False
    return True


if __name__ == "__main__":
    sys.exit(main())
