"""The learned marker selector: a MaskablePPO policy (train/train.py) that acts with masks."""

from __future__ import annotations

import importlib.resources
import json
from pathlib import Path

import numpy as np

from mars_gym.observation import feature_names

from .base import Agent

__all__ = ["PPOAgent", "DEFAULT_MODEL"]

#: the shipped model, package data of ``agents`` (``importlib.resources``), beside its JSON
DEFAULT_MODEL = Path(str(importlib.resources.files("agents") / "models" / "ppo_selector.zip"))


class PPOAgent(Agent):
    """Chooses a slot of the observation with the policy, never a masked one.

    The env must be made with the observation the model was trained on: ``env_options`` comes
    from the JSON file saved beside the model (max_markers, observation, marker_features).
    """

    def __init__(self, model_path: str | Path = DEFAULT_MODEL, deterministic: bool = True, seed: int | None = None,
                 torch_threads: int | None = 1):
        super().__init__(seed)
        if torch_threads is not None:
            # one small MLP per decision: with more threads than free cores (an eval pool of two
            # workers on two cores) torch's threads contend, 0.3 ms per decision became 18 ms
            import torch

            torch.set_num_threads(int(torch_threads))
        self.model_path = Path(model_path)
        if not self.model_path.is_file():
            raise ValueError(f"ppo: no model at {self.model_path}; train one with: python train/train.py "
                             f"--export agents/models/ppo_selector.zip")
        meta_path = self.model_path.with_suffix(".json")
        meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
        self.env_options = {"max_markers": int(meta.get("max_markers", 32)),
                            "observation": str(meta.get("observation", "v1")),  # models before v2 read v1
                            "marker_features": feature_names(meta.get("marker_features") or ())}
        from sb3_contrib import MaskablePPO

        self.model = MaskablePPO.load(self.model_path, device="cpu")
        self.deterministic = bool(deterministic)
        self.name = "ppo"

    def _greedy(self, obs, masks: np.ndarray) -> int:
        """The most likely unmasked slot, from the policy's logits directly (what
        ``predict(deterministic=True)`` returns, without its per-call checks and copies: a decision
        in a sweep costs the network's forward pass, about 0.1 ms, not SB3's overhead)."""
        import torch

        policy = self.model.policy
        with torch.no_grad():
            tensors = {k: torch.as_tensor(np.asarray(v, dtype=np.float32)).unsqueeze(0) for k, v in obs.items()}
            latent = policy.mlp_extractor.forward_actor(policy.extract_features(tensors, policy.pi_features_extractor))
            logits = policy.action_net(latent)[0].numpy()
        return int(np.argmax(np.where(masks, logits, -np.inf)))

    def act(self, env, obs, info):
        masks = np.asarray(env.unwrapped.action_masks(), dtype=bool)
        if self.deterministic:
            action = self._greedy(obs, masks)
        else:
            action, _ = self.model.predict(obs, action_masks=masks, deterministic=False)
            action = int(np.asarray(action).reshape(()))
        if not masks[action]:  # cannot happen with masks applied; a guard, not a fallback
            raise RuntimeError(f"ppo picked masked slot {action}")
        return action
