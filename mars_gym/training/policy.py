"""A policy over the set of markers: per-slot encoder, self-attention, pointer head, pooled critic.

The slots of the observation hold markers in an order that changes at almost every pose (soonest
reached first), so a network that reads slot i as a fixed input learns an order, not a marker.
``MarkerSetPolicy`` treats the slots as a set instead:

1. each occupied slot's features, with the robot's, go through one shared encoder (an MLP);
2. self-attention layers mix the slots, with the empty slots masked out as keys (``key_padding_mask``),
   so that a marker is judged beside the others (a lone marker left behind, a cluster);
3. the actor scores each slot with one shared head: one logit per slot (a pointer network,
   Vinyals et al. 2015), so that permuting the slots permutes the logits;
4. the critic reads the mean and max over the occupied slots and the robot's features.

It is a ``MaskableActorCriticPolicy`` of sb3-contrib: MaskablePPO trains it as it is, and the
action masks of the env set the empty slots' logits to -inf.
"""

from __future__ import annotations

import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

__all__ = ["MarkerSetExtractor", "SlotActorCritic", "SlotLogits", "MarkerSetPolicy"]


def _slot_layout(observation_space: spaces.Dict) -> tuple[int, int, int]:
    """(K slots, F features per slot, R robot features) of a marker observation space."""
    for key in ("markers", "mask", "robot"):
        if key not in observation_space.spaces:
            raise ValueError(f"MarkerSetPolicy needs an observation with 'markers', 'mask' and 'robot', "
                             f"got keys {sorted(observation_space.spaces)}")
    k = int(observation_space["mask"].shape[0])
    total = int(observation_space["markers"].shape[0])
    if total % k:
        raise ValueError(f"markers ({total} values) is not a multiple of the {k} slots")
    return k, total // k, int(observation_space["robot"].shape[0])


class MarkerSetExtractor(BaseFeaturesExtractor):
    """Slot embeddings after self-attention, flattened, followed by the pooled summary.

    The features are ``K * d`` slot values then ``pool_dim`` summary values; ``SlotActorCritic``
    splits them again. An observation with no occupied slot (a finished episode) keeps slot 0
    as a key, so that attention never divides by zero.
    """

    def __init__(self, observation_space: spaces.Dict, embed_dim: int = 64, n_heads: int = 4, n_layers: int = 2):
        k, f, r = _slot_layout(observation_space)
        self.n_slots, self.n_slot_features, self.n_robot = k, f, r
        self.embed_dim = int(embed_dim)
        self.pool_dim = 3 * self.embed_dim
        super().__init__(observation_space, features_dim=k * self.embed_dim + self.pool_dim)
        d = self.embed_dim
        self.encoder = nn.Sequential(nn.Linear(f + r, d), nn.ReLU(), nn.Linear(d, d))
        self.robot_encoder = nn.Sequential(nn.Linear(r, d), nn.ReLU())
        self.layers = nn.ModuleList(
            nn.TransformerEncoderLayer(d, n_heads, dim_feedforward=2 * d, dropout=0.0, batch_first=True)
            for _ in range(int(n_layers)))

    def forward(self, obs: dict[str, th.Tensor]) -> th.Tensor:
        markers = obs["markers"].reshape(-1, self.n_slots, self.n_slot_features)
        robot = obs["robot"]
        present = obs["mask"] > 0.5
        keep = present.clone()
        keep[:, 0] |= ~present.any(dim=1)  # one key always
        x = self.encoder(th.cat([markers, robot.unsqueeze(1).expand(-1, self.n_slots, -1)], dim=-1))
        for layer in self.layers:
            x = layer(x, src_key_padding_mask=~keep)
        weight = keep.unsqueeze(-1).float()
        mean = (x * weight).sum(dim=1) / weight.sum(dim=1)
        peak = x.masked_fill(~keep.unsqueeze(-1), -1e4).amax(dim=1)
        pooled = th.cat([mean, peak, self.robot_encoder(robot)], dim=-1)
        return th.cat([x.flatten(1), pooled], dim=-1)


class SlotActorCritic(nn.Module):
    """The mlp_extractor of the policy: a per-slot MLP for the actor, an MLP over the pooled
    summary for the critic (SB3's ``forward_actor`` / ``forward_critic`` interface)."""

    def __init__(self, n_slots: int, embed_dim: int, pool_dim: int, critic_dim: int = 128):
        super().__init__()
        self.n_slots, self.embed_dim = n_slots, embed_dim
        self.slot_dim = n_slots * embed_dim
        self.latent_dim_pi = self.slot_dim
        self.latent_dim_vf = critic_dim
        self.actor = nn.Sequential(nn.Linear(embed_dim, embed_dim), nn.ReLU())
        self.critic = nn.Sequential(nn.Linear(pool_dim, critic_dim), nn.ReLU(), nn.Linear(critic_dim, critic_dim),
                                    nn.ReLU())

    def forward(self, features: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features: th.Tensor) -> th.Tensor:
        slots = features[:, : self.slot_dim].reshape(-1, self.n_slots, self.embed_dim)
        return self.actor(slots).flatten(1)

    def forward_critic(self, features: th.Tensor) -> th.Tensor:
        return self.critic(features[:, self.slot_dim :])


class SlotLogits(nn.Module):
    """The pointer head: one shared linear score per slot embedding, so K logits for K slots."""

    def __init__(self, n_slots: int, embed_dim: int):
        super().__init__()
        self.n_slots, self.embed_dim = n_slots, embed_dim
        self.score = nn.Linear(embed_dim, 1)

    def forward(self, latent: th.Tensor) -> th.Tensor:
        return self.score(latent.reshape(-1, self.n_slots, self.embed_dim)).squeeze(-1)


class MarkerSetPolicy(MaskableActorCriticPolicy):
    """MaskablePPO's actor-critic with ``MarkerSetExtractor``, ``SlotActorCritic`` and ``SlotLogits``.

    ``features_extractor_kwargs`` sets the extractor's ``embed_dim``, ``n_heads`` and ``n_layers``;
    ``net_arch`` is not used. Orthogonal initialisation is off by default (PyTorch's own suits
    attention layers).
    """

    def __init__(self, observation_space, action_space, lr_schedule, critic_dim: int = 128, **kwargs):
        if not isinstance(action_space, spaces.Discrete):
            raise ValueError(f"MarkerSetPolicy needs slot actions (Discrete), got {action_space}")
        self.critic_dim = int(critic_dim)
        kwargs.setdefault("features_extractor_class", MarkerSetExtractor)
        kwargs.setdefault("ortho_init", False)
        kwargs.pop("net_arch", None)
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)
        k = self.features_extractor.n_slots
        if action_space.n != k:
            raise ValueError(f"MarkerSetPolicy: {action_space.n} actions for {k} slots")

    def _build_mlp_extractor(self) -> None:
        fx = self.features_extractor
        self.mlp_extractor = SlotActorCritic(fx.n_slots, fx.embed_dim, fx.pool_dim, self.critic_dim)

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        fx = self.features_extractor
        self.action_net = SlotLogits(fx.n_slots, fx.embed_dim)
        # the optimizer of super()._build holds the replaced head's parameters: make it again
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)

    def greedy_slot(self, obs: dict, masks) -> int:
        """The most likely unmasked slot of one observation, from the logits directly: what
        ``predict(deterministic=True)`` returns, without its per-call checks and copies, so that a
        decision costs the network's forward pass and not SB3's overhead."""
        with th.no_grad():
            tensors = {k: th.as_tensor(np.asarray(v, dtype=np.float32)).unsqueeze(0) for k, v in obs.items()}
            latent = self.mlp_extractor.forward_actor(self.extract_features(tensors, self.pi_features_extractor))
            logits = self.action_net(latent)[0].numpy()
        return int(np.argmax(np.where(np.asarray(masks, dtype=bool), logits, -np.inf)))

    def _get_constructor_parameters(self) -> dict:
        data = super()._get_constructor_parameters()
        data["critic_dim"] = self.critic_dim
        return data
