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

import copy

import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from mars_gym._jit import njit

__all__ = ["MarkerSetExtractor", "SlotActorCritic", "SlotLogits", "MarkerSetPolicy", "SlotActor", "FrozenActor"]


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
        """The most likely unmasked slot of one observation: what ``predict(deterministic=True)``
        returns, without its per-call checks and copies, from ``SlotActor`` (the eager network, as it
        is now). For many decisions under fixed weights ``frozen_actor()`` is several times as fast."""
        with th.no_grad():
            logits = SlotActor(self)(*_occupied(obs, self.features_extractor))[0].numpy()
        return _masked_argmax(logits, masks)

    def frozen_actor(self) -> FrozenActor:
        """The actor's forward pass as a numba kernel, over the weights as they are now (see ``FrozenActor``)."""
        return FrozenActor(self)

    def _get_constructor_parameters(self) -> dict:
        data = super()._get_constructor_parameters()
        data["critic_dim"] = self.critic_dim
        return data


class SlotActor(nn.Module):
    """The actor's path alone (encoder, attention, per-slot MLP, pointer head) over the occupied
    slots only: ``markers`` (B, n, F) and ``robot`` (B, R) give n logits per row.

    The occupied slots are the first n, and an empty slot enters attention only as a masked key,
    whose weight is exactly zero: so leaving the empty slots out, and the critic's pooling with them,
    changes each occupied slot's logit only by float rounding (tested against the policy's own
    logits), and a decision costs what its markers cost. The modules are the policy's, not copies.
    """

    def __init__(self, policy: MarkerSetPolicy):
        super().__init__()
        fx = policy.pi_features_extractor
        self.encoder, self.layers = fx.encoder, fx.layers
        self.actor, self.score = policy.mlp_extractor.actor, policy.action_net.score

    def forward(self, markers: th.Tensor, robot: th.Tensor) -> th.Tensor:
        x = self.encoder(th.cat([markers, robot.unsqueeze(1).expand(-1, markers.shape[1], -1)], dim=-1))
        for layer in self.layers:
            x = layer(x)
        return self.score(self.actor(x)).squeeze(-1)


class FrozenActor:
    """``SlotActor``'s forward pass as one numba kernel (``_actor_logits``) over a copy of the
    weights, for greedy decisions: what a sweep or a validation runs, decision after decision,
    under weights that do not change.

    Torch pays 5-20 us of dispatch for each of a decision's forty operations; the kernel pays one
    call, and its matrix products go to BLAS (docs/ppo.md has the figures; the trace and freeze used
    before are deprecated from torch 2.10 on). The weights are copied: a trained policy's later
    updates do not reach it, make another. A layer that the kernel does not know (not a post- or
    pre-norm ReLU ``TransformerEncoderLayer``) leaves the eager ``SlotActor`` to decide, with the
    same logits (``compiled`` says which).
    """

    def __init__(self, policy: MarkerSetPolicy):
        self.extractor = policy.features_extractor
        actor = SlotActor(policy)
        layers = list(actor.layers)
        self.compiled = (bool(layers) and all(_kernel_knows(layer) for layer in layers)
                         and len({layer.self_attn.num_heads for layer in layers}) == 1)
        if not self.compiled:
            self.eager = copy.deepcopy(actor).eval()
            return

        def matrix(linear: nn.Linear) -> np.ndarray:  # (in, out): x @ w, a copy (np.array copies)
            return np.array(linear.weight.detach().numpy().T, dtype=np.float32, order="C")

        def vector(t: th.Tensor) -> np.ndarray:
            return np.array(t.detach().numpy(), dtype=np.float32)

        def stacked(get) -> np.ndarray:  # one array over the layers
            return np.array(np.stack([get(layer) for layer in layers]), dtype=np.float32, order="C")

        f = self.extractor.n_slot_features
        first = matrix(actor.encoder[0])
        attention = [layer.self_attn for layer in layers]
        self.weights = (
            first[:f].copy(), first[f:].copy(), vector(actor.encoder[0].bias),
            matrix(actor.encoder[2]), vector(actor.encoder[2].bias),
            np.array(np.stack([a.in_proj_weight.detach().numpy().T for a in attention]), np.float32, order="C"),
            np.stack([vector(a.in_proj_bias) for a in attention]),
            np.stack([matrix(a.out_proj) for a in attention]), np.stack([vector(a.out_proj.bias) for a in attention]),
            stacked(lambda la: matrix(la.linear1)), stacked(lambda la: vector(la.linear1.bias)),
            stacked(lambda la: matrix(la.linear2)), stacked(lambda la: vector(la.linear2.bias)),
            stacked(lambda la: vector(la.norm1.weight)), stacked(lambda la: vector(la.norm1.bias)),
            stacked(lambda la: vector(la.norm2.weight)), stacked(lambda la: vector(la.norm2.bias)),
            np.array([layer.norm1.eps for layer in layers], np.float32),
            np.array([layer.norm_first for layer in layers], np.bool_), int(attention[0].num_heads),
            matrix(actor.actor[0]), vector(actor.actor[0].bias),
            np.array(matrix(actor.score)[:, 0]), np.float32(actor.score.bias.item()),
        )

    def logits(self, obs: dict) -> np.ndarray:
        """The occupied slots' logits of one observation (slot 0's alone when none is occupied)."""
        fx = self.extractor
        if not self.compiled:
            with th.no_grad():
                return self.eager(*_occupied(obs, fx))[0].numpy()
        n = max(1, int(np.count_nonzero(np.asarray(obs["mask"]) > 0.5)))
        markers = np.asarray(obs["markers"], dtype=np.float32).reshape(fx.n_slots, fx.n_slot_features)[:n]
        return _actor_logits(markers, np.asarray(obs["robot"], dtype=np.float32), *self.weights)

    def __call__(self, obs: dict, masks) -> int:
        """The most likely unmasked slot, as ``MarkerSetPolicy.greedy_slot``."""
        return _masked_argmax(self.logits(obs), masks)


def _kernel_knows(layer: nn.Module) -> bool:
    """Whether ``_actor_logits`` computes this layer: torch's encoder layer with ReLU, its attention
    with one packed input projection and biases, and no extra keys."""
    if not isinstance(layer, nn.TransformerEncoderLayer) or layer.activation is not th.nn.functional.relu:
        return False
    attention = layer.self_attn
    return bool(attention._qkv_same_embed_dim and attention.in_proj_bias is not None and attention.bias_k is None
                and layer.linear1.bias is not None and layer.norm1.weight is not None)


@njit(fastmath=True)
def _layer_norm_rows(x, weight, bias, eps):
    """torch's LayerNorm over each row of ``x``, in place."""
    n, d = x.shape
    for i in range(n):
        mean = 0.0
        for j in range(d):
            mean += x[i, j]
        mean /= d
        variance = 0.0
        for j in range(d):
            c = x[i, j] - mean
            variance += c * c
        inverse = 1.0 / np.sqrt(variance / d + eps)
        for j in range(d):
            x[i, j] = (x[i, j] - mean) * inverse * weight[j] + bias[j]


@njit(fastmath=True)
def _relu(x):
    """max(x, 0) in place."""
    for i in range(x.shape[0]):
        for j in range(x.shape[1]):
            if x[i, j] < 0.0:
                x[i, j] = 0.0


@njit(fastmath=True)
def _self_attention(x, in_w, in_b, out_w, out_b, heads):
    """Multi-head self-attention over the n rows of ``x``: every row is a key (the empty slots are
    left out, where the network masks them, which gives them weight zero either way)."""
    n, d = x.shape
    width = d // heads
    qkv = np.dot(x, in_w) + in_b
    mixed = np.empty((n, d), np.float32)
    scale = np.float32(1.0 / np.sqrt(width))  # float32 throughout: exp in float64 costs twice as much
    for h in range(heads):
        q = np.ascontiguousarray(qkv[:, h * width:(h + 1) * width])
        k = np.ascontiguousarray(qkv[:, d + h * width:d + (h + 1) * width])
        v = np.ascontiguousarray(qkv[:, 2 * d + h * width:2 * d + (h + 1) * width])
        scores = np.dot(q, k.T)
        for i in range(n):  # softmax of each row of the scaled scores
            top = scores[i, 0]
            for j in range(1, n):
                top = max(top, scores[i, j])
            total = np.float32(0.0)
            for j in range(n):
                e = np.exp((scores[i, j] - top) * scale)
                scores[i, j] = e
                total += e
            inverse = np.float32(1.0) / total
            for j in range(n):
                scores[i, j] *= inverse
        mixed[:, h * width:(h + 1) * width] = np.dot(scores, v)
    return np.dot(mixed, out_w) + out_b


@njit(fastmath=True)
def _actor_logits(markers, robot, enc_w_markers, enc_w_robot, enc_b, enc2_w, enc2_b, in_w, in_b, out_w, out_b,
                  ff1_w, ff1_b, ff2_w, ff2_b, norm1_w, norm1_b, norm2_w, norm2_b, eps, norm_first, heads,
                  act_w, act_b, score_w, score_b):
    """``SlotActor.forward`` of one observation: n logits of the n occupied slots ``markers`` (n, F)
    beside the robot row (R,). The encoder's first layer reads [markers, robot] as two products."""
    x = np.dot(markers, enc_w_markers) + (np.dot(robot, enc_w_robot) + enc_b)
    _relu(x)
    x = np.dot(x, enc2_w) + enc2_b
    for layer in range(in_w.shape[0]):
        if norm_first[layer]:
            y = x.copy()
            _layer_norm_rows(y, norm1_w[layer], norm1_b[layer], eps[layer])
            x = x + _self_attention(y, in_w[layer], in_b[layer], out_w[layer], out_b[layer], heads)
            y = x.copy()
            _layer_norm_rows(y, norm2_w[layer], norm2_b[layer], eps[layer])
            hidden = np.dot(y, ff1_w[layer]) + ff1_b[layer]
            _relu(hidden)
            x = x + (np.dot(hidden, ff2_w[layer]) + ff2_b[layer])
        else:
            x = x + _self_attention(x, in_w[layer], in_b[layer], out_w[layer], out_b[layer], heads)
            _layer_norm_rows(x, norm1_w[layer], norm1_b[layer], eps[layer])
            hidden = np.dot(x, ff1_w[layer]) + ff1_b[layer]
            _relu(hidden)
            x = x + (np.dot(hidden, ff2_w[layer]) + ff2_b[layer])
            _layer_norm_rows(x, norm2_w[layer], norm2_b[layer], eps[layer])
    hidden = np.dot(x, act_w) + act_b
    _relu(hidden)
    return np.dot(hidden, score_w) + score_b


def _occupied(obs: dict, fx: MarkerSetExtractor) -> tuple[th.Tensor, th.Tensor]:
    """One observation's occupied slots (1, n, F) and its robot row (1, R); n >= 1: with no
    occupied slot, slot 0 alone, as the extractor keeps it."""
    k, f = fx.n_slots, fx.n_slot_features
    n = max(1, int(np.count_nonzero(np.asarray(obs["mask"]) > 0.5)))
    # views of the observation's arrays with the batch axis added in numpy: two torch calls, not four
    markers = th.from_numpy(np.asarray(obs["markers"], dtype=np.float32).reshape(1, k, f)[:, :n])
    robot = th.from_numpy(np.asarray(obs["robot"], dtype=np.float32)[None])
    return markers, robot


def _masked_argmax(logits: np.ndarray, masks) -> int:
    """The best of the n occupied slots' logits that ``masks`` allows; a mask allowing a slot past
    them belongs to another step's observation."""
    n = logits.shape[0]
    masks = np.asarray(masks, dtype=bool)
    if masks[n:].any():
        raise ValueError(f"the action mask allows slot {int(np.flatnonzero(masks[n:])[0]) + n}, but the "
                         f"observation has {n} occupied slot(s): mask and observation are of different steps")
    return int(np.argmax(np.where(masks[:n], logits, -np.inf)))
