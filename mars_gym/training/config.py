"""A training config: the shipped defaults (``ppo.yaml``), a user's file merged over them and
checked key by key, the curriculum's stages, and the one function that turns a config into env
keywords (``env_kwargs``)."""

from __future__ import annotations

import importlib.resources
import math
import os
from pathlib import Path

import yaml

from mars_gym.mapgen import MapSampler
from mars_gym.observation import feature_names

__all__ = ["DEFAULT_CONFIG", "load_config", "check_config", "merge_config", "env_kwargs", "stages",
           "is_adaptive", "validation_sets", "validation_weighted_envs", "FROM_VALIDATION", "LOSS_WEIGHT_POWER",
           "total_timesteps", "worker_env", "resume_problem", "policy_kwargs", "stage_learning_rate", "STAGE_KEYS",
           "env_processes", "SPEED_ONLY_KEYS"]

#: the shipped hyperparameters and training env (package data); a config file gives the keys it changes
DEFAULT_CONFIG = Path(str(importlib.resources.files("mars_gym.training") / "ppo.yaml"))

#: tables whose keys go on to another library or the robot as they are: any key is allowed
OPEN_TABLES = ("ppo", "policy", "env.robot")

#: keys a curriculum entry may change
STAGE_ENV_KEYS = ("families", "size", "style", "preset", "robot", "sensor", "pose", "movers", "domain")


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


def env_kwargs(cfg: dict, env: dict | None = None, maps=None) -> dict:
    """The ``MarsExploreEnv`` keywords that a config describes: its worker env section ``env``
    (default the base ``env``) on ``maps`` (default the section's generated training maps, a
    sampler over ``train_seeds``). The one place a config becomes an env: training, the warm start,
    validation (on its own maps) and the export's model settings all read it. A section with a
    ``domain`` table draws its robot and map per episode: ``domain`` replaces ``map``, ``preset``
    and ``robot``, and ``environments.make_training_env`` makes a ``RandomisedEnv`` of it."""
    e = cfg["env"] if env is None else env
    lo, hi = e["train_seeds"]
    if maps is None:
        maps = MapSampler(e["families"], tuple(e["size"]), e["style"], range(lo, hi))
    if e.get("domain"):  # a robot and map drawn per episode: RandomisedEnv (make_training_env)
        from .domain_randomisation import domain_from_table

        drawn = {"domain": domain_from_table(e["domain"], e["families"], range(lo, hi))}
    else:
        drawn = {"map": maps, "preset": e["preset"], "robot": dict(e.get("robot") or {})}
    return {
        **drawn,
        "max_markers": int(e["max_markers"]),
        "observation": str(e.get("observation", "v2")),
        "marker_features": feature_names(e.get("marker_features") or ()),
        "completion_check": bool(e.get("completion_check", True)),
        "reward_scale": float(e.get("reward_scale", 1000.0)),
        "reward_unit": str(e.get("reward_unit", "pose")),
        "critic_truth": e.get("critic_truth", False),  # the env names a value that is not a bool
        "shaping_gamma": float(cfg["ppo"]["gamma"]) if e.get("shaping", False) else None,
        "sensor": str(e.get("sensor", "ideal")),
        "pose": str(e.get("pose", "exact")),
        "movers": str(e.get("movers", "static")),
    }


#: a stage whose ``envs`` is this string draws its entries from ``validation.sets``
FROM_VALIDATION = "validation"
#: an adaptive stage draws set i with weight ratio_i ** LOSS_WEIGHT_POWER (its last validation
#: ratio to the rule): a set at 1.26 is drawn 2.5x as often as one at 1.0, 6x as often as 0.8
LOSS_WEIGHT_POWER = 4.0


def stages(cfg: dict) -> list[tuple[int, int, list[dict]]]:
    """(first step, last step, worker env sections) of each curriculum stage: each entry of a
    stage runs in ``workers_per_entry`` workers. An adaptive stage (``envs: validation``) lists
    every env it may draw, one per validation set (``validation_weighted_envs`` draws them)."""
    out, start = [], 0
    copies = int(cfg.get("workers_per_entry", 1))
    for stage in cfg["curriculum"]:
        end = start + int(stage["timesteps"])
        if is_adaptive(stage):
            envs = validation_sets(cfg)
        else:
            envs = [worker_env(cfg, entry) for entry in stage["envs"] for _ in range(copies)]
        out.append((start, end, envs))
        start = end
    return out


def validation_sets(cfg: dict) -> list[dict]:
    """The env section of each validation set: the base env with the set's entry over it."""
    return [worker_env(cfg, entry) for entry in cfg["validation"].get("sets") or [{}]]


#: the keys of a curriculum stage: its steps, its worker envs, and optionally its own learning rate
#: (over ``ppo.learning_rate``; a lower one to fine-tune after the stages before)
STAGE_KEYS = {"timesteps", "envs", "learning_rate"}


def stage_learning_rate(cfg: dict, index: int) -> float:
    """The learning rate of curriculum stage ``index``: its own, else ``ppo.learning_rate``."""
    stage = cfg["curriculum"][index]
    return float(stage.get("learning_rate", cfg["ppo"]["learning_rate"]))


def is_adaptive(stage: dict) -> bool:
    """Whether a curriculum stage draws its entries from the validation sets."""
    return stage.get("envs") == FROM_VALIDATION


def validation_weighted_envs(cfg: dict, set_ratios: list[float] | None, seed: int) -> list[dict]:
    """The worker env sections of an adaptive stage: as many entries as the first stage has, each
    a validation set drawn with weight ``ratio ** LOSS_WEIGHT_POWER`` (uniform without ratios),
    each in ``workers_per_entry`` workers. Deterministic in ``seed``, so a resumed run draws the same."""
    import numpy as np

    sets = validation_sets(cfg)
    entries = len(cfg["curriculum"][0]["envs"])
    if set_ratios is None or len(set_ratios) != len(sets):
        weights = np.ones(len(sets))
    else:
        weights = np.maximum(np.asarray(set_ratios, dtype=float), 1e-3) ** LOSS_WEIGHT_POWER
    chosen = np.random.default_rng(seed).choice(len(sets), size=entries, p=weights / weights.sum())
    copies = int(cfg.get("workers_per_entry", 1))
    return [sets[int(i)] for i in sorted(chosen.tolist()) for _ in range(copies)]


def total_timesteps(cfg: dict) -> int:
    return stages(cfg)[-1][1]


def load_config(path: str | Path, env_overrides: dict | None = None, saved_run: bool = False) -> dict:
    """A training config: the keys it gives over the defaults of ppo.yaml (``DEFAULT_CONFIG``), then
    ``env_overrides`` over its ``env`` table (train.py's --sensor, --pose and --movers), checked before
    anything is made, so that a partial config runs and a bad one fails naming file and key. A run
    folder's own config (``saved_run``) lacks only keys added since it was made: those take
    ``OLD_DEFAULTS``, what the run ran with, so that it resumes as it was."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no config file {path}")
    try:
        given = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML ({exc})") from exc
    if not isinstance(given, dict):
        raise ValueError(f"{path}: a config is a mapping of keys, got {type(given).__name__}")
    defaults = yaml.safe_load(DEFAULT_CONFIG.read_text())
    if saved_run:
        given = _fill_missing(given, OLD_DEFAULTS)
    try:
        cfg = merge_config(defaults, given)
        if env_overrides:
            cfg = merge_config(cfg, {"env": env_overrides})
        check_config(cfg)
    except (ValueError, TypeError, KeyError) as exc:
        raise ValueError(f"{path}: {exc}") from exc
    return cfg


#: MaskablePPO's hyperparameters that a config's ``ppo`` table may set, with their types (None:
#: the value may be null); train.py sets the rest (policy, env, seed, device, logging). A test holds
#: the names against MaskablePPO's own signature.
PPO_KEYS = {"learning_rate": float, "n_steps": int, "batch_size": int, "n_epochs": int, "gamma": float,
            "gae_lambda": float, "clip_range": float, "clip_range_vf": (float, None), "normalize_advantage": bool,
            "ent_coef": float, "vf_coef": float, "max_grad_norm": float, "target_kl": (float, None),
            "stats_window_size": int}
#: the ``policy`` table: MarkerSetExtractor's sizes and the critic's width (integers >= 1)
POLICY_KEYS = dict.fromkeys(("embed_dim", "n_heads", "n_layers", "critic_dim"), int)
#: ppo keys whose value lies in (0, 1]
UNIT_KEYS = ("gamma", "gae_lambda")


def _typed(where: str, value, kind) -> None:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if value is None and None in kinds:
        return
    if bool in kinds:
        if not isinstance(value, bool):
            raise ValueError(f"{where!r} must be true or false, got {value!r}")
    elif int in kinds and float not in kinds:
        _positive_int(where, value)
    elif isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        raise ValueError(f"{where!r} must be a number >= 0, got {value!r}")


def _check_table(name: str, table, kinds: dict) -> dict:
    """A table whose keys go on to a library as they are: every key known, every value of its kind."""
    if not isinstance(table, dict):
        raise ValueError(f"'{name}' must be a table of {sorted(kinds)}, got {table!r}")
    unknown = sorted(set(table) - set(kinds))
    if unknown:
        raise ValueError(f"unknown key(s) {[f'{name}.{k}' for k in unknown]}; known: {sorted(kinds)}")
    for key, value in table.items():
        _typed(f"{name}.{key}", value, kinds[key])
    return table


def _check_tables(cfg: dict) -> None:
    """The open tables, key by key: ``ppo`` against MaskablePPO's hyperparameters, ``policy``
    against MarkerSetPolicy's sizes, and the warm start's rule."""
    from mars_gym.selection import RULES

    ppo = _check_table("ppo", cfg["ppo"], PPO_KEYS)
    for key in UNIT_KEYS:
        if key in ppo and not 0 < ppo[key] <= 1:
            raise ValueError(f"'ppo.{key}' must lie in (0, 1], got {ppo[key]!r}")
    if "learning_rate" in ppo and not ppo["learning_rate"] > 0:
        raise ValueError(f"'ppo.learning_rate' must be > 0, got {ppo['learning_rate']!r}")
    policy = _check_table("policy", cfg.get("policy") or {}, POLICY_KEYS)
    if policy.get("embed_dim", 64) % policy.get("n_heads", 4):
        raise ValueError(f"'policy.embed_dim' ({policy.get('embed_dim', 64)}) must be a multiple of "
                         f"'policy.n_heads' ({policy.get('n_heads', 4)}): attention splits it among the heads")
    rule = cfg["warm_start"].get("rule", "ttr")
    if rule not in RULES:
        raise ValueError(f"'warm_start.rule' must be a selection rule, one of {list(RULES)}; got {rule!r}")
    limit = cfg["validation"].get("pose_limit")
    if isinstance(limit, bool) or not isinstance(limit, (int, float)) or not limit > 1:
        raise ValueError(f"'validation.pose_limit' must be a number > 1, got {limit!r}")


def _positive_int(where: str, value) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise ValueError(f"{where!r} must be an integer >= 1, got {value!r}")
    return value


def check_config(cfg: dict) -> None:
    """Every key that training reads, and every worker env built once (families, preset, robot)."""
    from mars_gym.envs import MarsExploreEnv

    from .environments import make_training_env

    _check_tables(cfg)
    _positive_int("checkpoint_freq", cfg["checkpoint_freq"])
    sets = cfg["validation"]["sets"]  # first: an adaptive stage's envs are these
    if not isinstance(sets, list) or not sets or not all(isinstance(e, dict) for e in sets):
        raise ValueError(f"'validation.sets' must be a list of env entries (as a curriculum entry's), got {sets!r}")
    for i, entry in enumerate(sets):
        if entry.get("domain"):
            raise ValueError(f"'validation.sets[{i}]' draws its robot per episode ('domain'); a validation set "
                             "holds one robot on fixed maps, so that every validation runs the same episodes")
        try:
            MarsExploreEnv(**env_kwargs(cfg, worker_env(cfg, entry)))
        except ValueError as exc:
            raise ValueError(f"'validation.sets[{i}]': {exc}") from exc
    _positive_int("workers_per_entry", cfg["workers_per_entry"])
    processes = cfg["env_processes"]
    if processes != "auto" and (not isinstance(processes, int) or isinstance(processes, bool) or processes < 1):
        raise ValueError(f"'env_processes' must be auto or an integer >= 1, got {processes!r}")
    from .rollouts import ROLLOUTS

    if cfg["rollouts"] not in ROLLOUTS:
        raise ValueError(f"'rollouts' must be one of {list(ROLLOUTS)}, got {cfg['rollouts']!r}")
    threads = cfg["torch_threads"]
    if not isinstance(threads, dict) or set(threads) != {"collect", "update"}:
        raise ValueError(f"'torch_threads' must be a table of 'collect' and 'update', got {threads!r}")
    for key, value in threads.items():
        _positive_int(f"torch_threads.{key}", value)
    for key in ("train_seeds", "size"):
        value = cfg["env"][key]
        if not (isinstance(value, list) and len(value) == 2 and all(isinstance(v, int) for v in value)):
            raise ValueError(f"'env.{key}' must be a list of two integers, got {value!r}")
    if not isinstance(cfg["curriculum"], list) or not cfg["curriculum"]:
        raise ValueError("'curriculum' must be a list of stages")
    workers = None
    for i, stage in enumerate(cfg["curriculum"]):
        if not isinstance(stage, dict) or not {"timesteps", "envs"} <= set(stage) <= STAGE_KEYS:
            raise ValueError(f"'curriculum[{i}]' must have 'timesteps' and 'envs' (and may have "
                             f"'learning_rate'), got {stage!r}")
        _positive_int(f"curriculum[{i}].timesteps", stage["timesteps"])
        if "learning_rate" in stage:
            rate = stage["learning_rate"]
            if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not 0 < rate < math.inf:
                raise ValueError(f"'curriculum[{i}].learning_rate' must be a number > 0, got {rate!r}")
        if is_adaptive(stage):
            if i == 0:
                raise ValueError(f"'curriculum[0].envs' must list its env entries, not {FROM_VALIDATION!r}: the "
                                 "warm start runs on them, and an adaptive stage draws as many entries as they are")
            continue
        if not isinstance(stage["envs"], list) or not stage["envs"]:
            raise ValueError(f"'curriculum[{i}].envs' must be a list of env entries or {FROM_VALIDATION!r} (drawn "
                             f"from validation.sets, weighted by the last validation), got {stage['envs']!r}")
        if i == 0 and any(isinstance(e, dict) and e.get("domain") for e in stage["envs"]):
            raise ValueError("'curriculum[0].envs': the warm start's stage lists fixed robots; a 'domain' entry "
                             "(a robot drawn per episode) belongs to a later stage")
        if workers is not None and len(stage["envs"]) != workers:
            raise ValueError(f"'curriculum[{i}].envs' has {len(stage['envs'])} workers, stage 0 has {workers}: "
                             "every stage needs the same number")
        workers = len(stage["envs"])
    for index, (_, _, envs) in enumerate(stages(cfg)):
        for env in envs:
            try:
                make_training_env(env_kwargs(cfg, env)).close()
            except ValueError as exc:
                raise ValueError(f"'curriculum[{index}]': {exc}") from exc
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


#: what a config made before these keys existed ran with
OLD_DEFAULTS = {"rollouts": "lockstep", "workers_per_entry": 1, "torch_threads": {"collect": 1, "update": 1},
                "validation": {"sets": [{}]},
                "env": {"reward_unit": "pose", "critic_truth": False}}


def _fill_missing(given: dict, defaults: dict) -> dict:
    """``given`` with the keys of ``defaults`` it lacks, table by table."""
    out = dict(given)
    for key, value in defaults.items():
        if key not in out:
            out[key] = value
        elif isinstance(value, dict) and isinstance(out[key], dict):
            out[key] = _fill_missing(out[key], value)
    return out


#: keys that change how fast a run goes, never what it trains: a run may resume under other values
SPEED_ONLY_KEYS = ("env_processes",)


def env_processes(cfg: dict, n_envs: int) -> int:
    """The processes ``n_envs`` training envs step in (``env_processes``): ``auto`` is one per core this
    process may run on, and never more than the envs."""
    given = cfg["env_processes"]
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(n_envs, cores if given == "auto" else int(given)))


def resume_problem(saved: dict, cfg: dict) -> str | None:
    """Why a run made with ``saved`` cannot go on under ``cfg`` (None when it can): everything
    must be the same, except that ``cfg`` may append stages to the curriculum (a longer run). A run
    made before the sensor, pose and movers settings existed ran the ideal robot in a static world."""
    saved, cfg = (_fill_missing({**c, "env": {"sensor": "ideal", "pose": "exact", "movers": "static",
                                              **(c.get("env") or {})}}, OLD_DEFAULTS)
                  for c in (saved, cfg))
    for key in sorted(set(saved) | set(cfg)):
        if key != "curriculum" and key not in SPEED_ONLY_KEYS and saved.get(key) != cfg.get(key):
            return f"the run was made with another {key!r}"
    done = saved.get("curriculum") or []
    if cfg["curriculum"][: len(done)] != done:
        return "the curriculum given changes the run's stages (only stages appended are allowed)"
    return None


def policy_kwargs(cfg: dict) -> dict:
    """``MarkerSetPolicy`` keywords of the config's ``policy`` table."""
    p = dict(cfg.get("policy") or {})
    critic_dim = int(p.pop("critic_dim", 128))
    return {"features_extractor_kwargs": p, "critic_dim": critic_dim}
