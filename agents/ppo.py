"""The learned marker selector: a MaskablePPO policy (train/train.py) that acts with masks."""

from __future__ import annotations

import hashlib
import importlib.resources
import json
from pathlib import Path

import numpy as np

from mars_gym.observation import TRUTH_KEY, feature_names

from .base import Agent

__all__ = ["PPOAgent", "DEFAULT_MODEL", "model_env_options"]

#: the shipped model, package data of ``agents`` (``importlib.resources``), beside its JSON
DEFAULT_MODEL = Path(str(importlib.resources.files("agents") / "models" / "ppo_selector.zip"))

#: the env settings a model is bound to: they fix the shape and meaning of what it reads
BOUND_SETTINGS = ("max_markers", "observation", "marker_features")


def model_env_options(meta: dict) -> dict:
    """The env keywords a model's JSON records (models without one read observation v1, K = 32)."""
    return {"max_markers": int(meta.get("max_markers", 32)),
            "observation": str(meta.get("observation", "v1")),
            "marker_features": feature_names(meta.get("marker_features") or ()),
            "action_type": "slot"}


class PPOAgent(Agent):
    """Chooses a slot of the observation with the policy, never a masked one.

    The model's JSON (saved beside it by ``train.py --export``) records the env settings it reads
    (``BOUND_SETTINGS``: max_markers, observation, marker_features) and the robots and maps it was
    trained on. ``env_options`` carries them, ``make_env`` builds such an env, and an env made
    otherwise is refused at reset with the setting named. The robot preset is not bound: the
    observation is in the robot's units (design §14) and the model trains over several robots.
    """

    def __init__(self, model_path: str | Path = DEFAULT_MODEL, deterministic: bool = True, seed: int | None = None,
                 torch_threads: int | None = 1):
        super().__init__(seed)
        if torch_threads is not None:
            # one small network per decision: with more threads than free cores (an eval pool of
            # two workers on two cores) torch's threads contend, 0.3 ms per decision became 18 ms
            import torch

            torch.set_num_threads(int(torch_threads))
        self.model_path = Path(model_path)
        if not self.model_path.is_file():
            raise ValueError(f"ppo: no model at {self.model_path}; train one with: python train/train.py "
                             f"--export agents/models/ppo_selector.zip")
        meta_path = self.model_path.with_suffix(".json")
        self.meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
        self.env_options = model_env_options(self.meta)
        from sb3_contrib import MaskablePPO

        self.model = MaskablePPO.load(self.model_path, device="cpu")
        # eval.py keys runs by it: a retrained model is a new agent, its runs are made again
        self.identity = {"model_sha1": hashlib.sha1(self.model_path.read_bytes()).hexdigest()[:12]}
        self.deterministic = bool(deterministic)
        # greedy decisions under fixed weights: the actor as numba kernels (FrozenActor), faster than eager
        self.actor = self.model.policy.frozen_actor() if self.deterministic else None
        # a critic trained on the truth (critic_truth) reads a key no agent's env need give: the
        # actor never reads it, so zeros in its place leave the action distribution as it is
        spaces = self.model.observation_space.spaces
        self._truth_pad = (np.zeros(spaces[TRUTH_KEY].shape, dtype=np.float32) if TRUTH_KEY in spaces else None)
        self.name = "ppo"
        self._checked = None

    def make_env(self, **kwargs):
        """A ``MarsExploreEnv`` with the settings the model reads; ``kwargs`` add the rest (map,
        preset, robot, ...). A bound setting in ``kwargs`` must agree with the model's."""
        from mars_gym.envs import MarsExploreEnv

        for key in BOUND_SETTINGS:
            if key in kwargs and _normal(key, kwargs[key]) != _normal(key, self.env_options[key]):
                raise ValueError(f"ppo: the model at {self.model_path} reads {key}={self.env_options[key]!r}, "
                                 f"not {kwargs[key]!r}")
        return MarsExploreEnv(**{**self.env_options, **kwargs})

    def check_env(self, env) -> None:
        """Refuse an env whose observation is not the model's, naming the setting."""
        base = env.unwrapped
        have = {"max_markers": base.max_markers, "observation": base.observer.name,
                "marker_features": tuple(getattr(base.observer, "extra", ()))}
        for key in BOUND_SETTINGS:
            if _normal(key, have[key]) != _normal(key, self.env_options[key]):
                raise ValueError(f"ppo: the model at {self.model_path} was trained with {key}="
                                 f"{self.env_options[key]!r}, the env has {key}={have[key]!r}; make the env "
                                 f"with agent.env_options (or agent.make_env())")
        self._checked = base

    def reset(self, env, obs, info, seed: int | None = None) -> None:
        super().reset(env, obs, info, seed)
        self.check_env(env)

    def act(self, env, obs, info):
        if env.unwrapped is not self._checked:
            self.check_env(env)
        masks = np.asarray(env.unwrapped.action_masks(), dtype=bool)
        if self.deterministic:
            action = self.actor(obs, masks)
        else:
            if self._truth_pad is not None and TRUTH_KEY not in obs:
                obs = {**obs, TRUTH_KEY: self._truth_pad}
            action, _ = self.model.predict(obs, action_masks=masks, deterministic=False)
            action = int(np.asarray(action).reshape(()))
        if not masks[action]:  # cannot happen with masks applied; a guard, not a fallback
            raise RuntimeError(f"ppo picked masked slot {action}")
        return action


def _normal(key: str, value):
    return tuple(feature_names(value)) if key == "marker_features" else value
