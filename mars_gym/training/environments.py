"""The training envs: each worker a Monitor-wrapped ``MarsExplore-v0`` made from a config's
keywords (``config.env_kwargs``), in a SubprocVecEnv (one process per worker) or, for one worker,
a DummyVecEnv."""

from __future__ import annotations

from .config import env_kwargs

__all__ = ["make_env_fn", "make_vec_env"]


def make_env_fn(kwargs: dict, rank: int, seed: int):
    """A function that makes worker ``rank``'s env, reset with ``seed + rank``."""
    def _init():
        import gymnasium as gym
        from stable_baselines3.common.monitor import Monitor

        env = gym.make("mars_gym:MarsExplore-v0", **kwargs)
        env.reset(seed=seed + rank)
        return Monitor(env, info_keywords=("poses", "completeness"))

    return _init


def make_vec_env(cfg: dict, envs: list[dict], seed: int):
    """One worker per env section of ``envs`` (a curriculum stage's)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    fns = [make_env_fn(env_kwargs(cfg, env), rank, seed) for rank, env in enumerate(envs)]
    venv = SubprocVecEnv(fns, start_method="spawn") if len(fns) > 1 else DummyVecEnv(fns)
    venv.seed(seed)
    return venv
