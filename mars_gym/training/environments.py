"""The training envs: each worker a Monitor-wrapped ``MarsExplore-v0`` made from a config's
keywords (``config.env_kwargs``), in a ``BatchedSubprocVecEnv`` (the config's ``env_processes``
processes, each stepping its share of the workers) or, for one worker, a DummyVecEnv, under
``ObservedActionMasks``."""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper
from stable_baselines3.common.vec_env.subproc_vec_env import _stack_obs  # SubprocVecEnv's own stacking

from .config import env_kwargs

__all__ = ["make_env_fn", "make_training_env", "make_vec_env", "ObservedActionMasks", "observed_masks"]


def observed_masks(obs: dict) -> np.ndarray:
    """The env's action masks read from its observation (one, or a stacked batch): the occupied
    slots, and slot 0 where none is (``MarsExploreEnv.action_masks``)."""
    masks = np.asarray(obs["mask"]) > 0.5
    masks[..., 0] = True
    return masks


def make_training_env(kwargs: dict):
    """The env of one worker's keywords (``config.env_kwargs``): ``MarsExplore-v0`` through
    ``gym.make`` (its checkers included), or a ``RandomisedEnv`` where the keywords hold a
    ``domain`` (a robot and a map drawn per episode)."""
    import gymnasium as gym

    if "domain" in kwargs:
        from gymnasium.wrappers import OrderEnforcing

        from .domain_randomisation import RandomisedEnv

        return OrderEnforcing(RandomisedEnv(**kwargs))
    return gym.make("mars_gym:MarsExplore-v0", **kwargs)


def make_env_fn(kwargs: dict, rank: int, seed: int):
    """A function that makes worker ``rank``'s env, reset with ``seed + rank``."""
    def _init():
        from stable_baselines3.common.monitor import Monitor

        env = make_training_env(kwargs)
        env.reset(seed=seed + rank)
        return Monitor(env, info_keywords=("poses", "completeness"))

    return _init


def make_vec_env(cfg: dict, envs: list[dict], seed: int):
    """One worker per env section of ``envs`` (a curriculum stage's), stepped in
    ``config.env_processes`` processes: the episodes are the same for any number of them."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from .batched_vec_env import BatchedSubprocVecEnv
    from .config import env_processes

    fns = [make_env_fn(env_kwargs(cfg, env), rank, seed) for rank, env in enumerate(envs)]
    venv = BatchedSubprocVecEnv(fns, env_processes(cfg, len(fns))) if len(fns) > 1 else DummyVecEnv(fns)
    venv.seed(seed)
    return ObservedActionMasks(venv)


class ObservedActionMasks(VecEnvWrapper):
    """MaskablePPO asks every worker for its ``action_masks()`` after every step, a round trip to
    each process (0.4 ms a step with 4 workers). The env's masks are the observation's occupied
    slots (``mask``), and slot 0 when none is occupied (``MarsExploreEnv.action_masks``), so this
    wrapper answers from the observation it has just passed on. Any other ``env_method`` goes to
    the workers."""

    def __init__(self, venv):
        super().__init__(venv)
        self._last = None

    def reset(self):
        self._last = self.venv.reset()
        return self._last

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        self._last = obs
        return obs, rewards, dones, infos

    def collect_segments(self, weights, n_steps: int, seeds: list, gamma: float) -> list[dict]:
        """The workers' segments (``BatchedSubprocVecEnv.collect_segments``); the last observation is
        kept for the masks, as after a step."""
        segments = self.venv.collect_segments(weights, n_steps, seeds, gamma)
        self._last = _stack_obs([s["last_obs"] for s in segments], self.observation_space)
        return segments

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        if method_name == "action_masks" and indices is None and isinstance(self._last, dict) \
                and "mask" in self._last and not method_args and not method_kwargs:
            return list(observed_masks(self._last))
        return self.venv.env_method(method_name, *method_args, indices=indices, **method_kwargs)
