"""A policy over the set of markers: per-slot encoder, self-attention, pointer head, pooled critic.

The slots of the observation hold markers in an order that changes at almost every pose (soonest
reached first), so a network that reads slot i as a fixed input learns an order, not a marker.
``MarkerSetPolicy`` treats the slots as a set instead:

1. each occupied slot's features, with the robot's, go through one shared encoder (an MLP);
2. self-attention layers mix the slots, with the empty slots masked out as keys (``key_padding_mask``),
   so that a marker is judged beside the others (a lone marker left behind, a cluster);
3. the actor scores each slot with one shared head: one logit per slot (a pointer network,
   Vinyals et al. 2015), so that permuting the slots permutes the logits;
4. the critic reads the mean and max over the occupied slots and the robot's features, and,
   where the observation has it (``MarsExploreEnv(critic_truth=True)``), the truth's unexplored
   free space (``observation.CriticTruth``): privileged, for training only, as the actor never
   reads it.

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
from mars_gym.observation import TRUTH_KEY

__all__ = ["MarkerSetExtractor", "SlotActorCritic", "SlotLogits", "MarkerSetPolicy", "SlotActor", "FrozenActor",
           "RolloutKernel", "add_critic_truth"]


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
    as a key, so that attention never divides by zero. With the critic's privileged key
    (``TRUTH_KEY``) in the observation space, its encoding joins the summary (``pool_dim`` 4 d,
    else 3 d), which only the critic reads.
    """

    def __init__(self, observation_space: spaces.Dict, embed_dim: int = 64, n_heads: int = 4, n_layers: int = 2):
        k, f, r = _slot_layout(observation_space)
        self.n_slots, self.n_slot_features, self.n_robot = k, f, r
        self.embed_dim = int(embed_dim)
        self.n_truth = int(observation_space[TRUTH_KEY].shape[0]) if TRUTH_KEY in observation_space.spaces else 0
        self.pool_dim = (4 if self.n_truth else 3) * self.embed_dim
        super().__init__(observation_space, features_dim=k * self.embed_dim + self.pool_dim)
        d = self.embed_dim
        self.encoder = nn.Sequential(nn.Linear(f + r, d), nn.ReLU(), nn.Linear(d, d))
        self.robot_encoder = nn.Sequential(nn.Linear(r, d), nn.ReLU())
        self.truth_encoder = nn.Sequential(nn.Linear(self.n_truth, d), nn.ReLU()) if self.n_truth else None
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
        parts = [mean, peak, self.robot_encoder(robot)]
        if self.truth_encoder is not None:
            parts.append(self.truth_encoder(obs[TRUTH_KEY]))
        pooled = th.cat(parts, dim=-1)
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

    def __init__(self, observation_space, action_space, lr_schedule, critic_dim: int = 128,
                 rollout_kernel: bool = True, **kwargs):
        if not isinstance(action_space, spaces.Discrete):
            raise ValueError(f"MarkerSetPolicy needs slot actions (Discrete), got {action_space}")
        self.critic_dim = int(critic_dim)
        self.rollout_kernel = bool(rollout_kernel)
        self._kernel = None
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

    def forward(self, obs: dict, deterministic: bool = False, action_masks=None):
        """SB3's forward pass (actions, values, log-probabilities). While collecting rollouts (eval
        mode, no gradient, masks given) the logits and values come from the numba kernels
        (``RolloutKernel``: 1.6 s against torch's 2.1-2.6 s over 8,192 steps of 8 envs, docs/ppo.md),
        and SB3's masked distribution draws the actions from them as before; otherwise torch
        computes them."""
        outputs = self._kernel_outputs(obs, action_masks)
        if outputs is None:
            return super().forward(obs, deterministic=deterministic, action_masks=action_masks)
        logits, values = outputs
        distribution = self.action_dist.proba_distribution(action_logits=logits)
        distribution.apply_masking(action_masks)
        actions = distribution.get_actions(deterministic=deterministic)
        log_prob = distribution.log_prob(actions)
        return actions.reshape((-1, *self.action_space.shape)), values, log_prob

    def _kernel_outputs(self, obs: dict, action_masks):
        """(logits, values) from the kernels, or None where torch must compute them: in training
        mode, with gradients, without masks, or with a mask that allows an empty slot."""
        if (self.training or th.is_grad_enabled() or action_masks is None or not self.rollout_kernel
                or not isinstance(obs, dict) or not self.share_features_extractor):
            return None
        if self._kernel is None or not self._kernel.current():
            self._kernel = RolloutKernel(self)
        if not self._kernel.compiled:
            return None
        return self._kernel(obs, np.asarray(action_masks, dtype=bool).reshape(-1, self.features_extractor.n_slots))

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
        data["rollout_kernel"] = self.rollout_kernel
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
    """``SlotActor``'s forward pass in numba (``_slot_embeddings``, then ``_pointer_head``) over a
    copy of the weights, for greedy decisions: what a sweep or a validation runs, decision after
    decision, under weights that do not change.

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
        self.compiled = _kernel_knows_all(layers)
        if not self.compiled:
            self.eager = copy.deepcopy(actor).eval()
            return
        self.weights = _slot_weights(actor, self.extractor.n_slot_features)
        self.head = _head_weights(actor)

    def logits(self, obs: dict) -> np.ndarray:
        """The occupied slots' logits of one observation (slot 0's alone when none is occupied)."""
        if not self.compiled:
            with th.no_grad():
                return self.eager(*_occupied(obs, self.extractor))[0].numpy()
        markers, robot = _occupied_rows(obs, self.extractor)
        return _pointer_head(_slot_embeddings(markers, robot, *self.weights), *self.head)

    def __call__(self, obs: dict, masks) -> int:
        """The most likely unmasked slot, as ``MarkerSetPolicy.greedy_slot``."""
        return _masked_argmax(self.logits(obs), masks)


class RolloutKernel:
    """The policy's logits and values for a batch of observations in numba, for the rollouts:
    ``_rollout_outputs`` over a copy of the weights (``FrozenActor``'s slot kernels, then the
    critic's pooling and MLP). The copy is keyed by the parameters' version counters, which every
    optimiser step and in-place change bumps (``current``), so the policy remakes it after each
    update; making it costs about a millisecond."""

    def __init__(self, policy: MarkerSetPolicy):
        self._parameters = list(policy.parameters())
        self._versions = self._now()
        fx = policy.features_extractor
        self.n_slots, self.n_slot_features = fx.n_slots, fx.n_slot_features
        actor = SlotActor(policy)
        self.compiled = _kernel_knows_all(list(actor.layers))
        if not self.compiled:
            return
        self.slot_weights = _slot_weights(actor, fx.n_slot_features)
        self.head = _head_weights(actor)
        robot, critic = fx.robot_encoder[0], policy.mlp_extractor.critic
        if fx.truth_encoder is not None:
            truth_w, truth_b = _matrix(fx.truth_encoder[0]), _vector(fx.truth_encoder[0].bias)
        else:  # no privileged input: empty weights, which the kernel skips
            truth_w, truth_b = np.zeros((0, 0), np.float32), np.zeros(0, np.float32)
        self.n_truth = fx.n_truth
        self.critic = (_matrix(robot), _vector(robot.bias), truth_w, truth_b, _matrix(critic[0]),
                       _vector(critic[0].bias), _matrix(critic[2]), _vector(critic[2].bias),
                       np.array(_matrix(policy.value_net)[:, 0]), np.float32(policy.value_net.bias.item()))

    def _now(self) -> tuple[int, ...]:
        return tuple(p._version for p in self._parameters)

    def current(self) -> bool:
        """Whether the weights copied are still the policy's."""
        return self._now() == self._versions

    def __call__(self, obs: dict, masks: np.ndarray):
        """(logits (B, K), values (B, 1)) as tensors, or None where a mask allows an empty slot."""
        occupied = obs["mask"].numpy() > 0.5
        counts = np.maximum(1, occupied.sum(axis=1))
        if (masks & (np.arange(self.n_slots) >= counts[:, None])).any():
            return None
        markers = np.ascontiguousarray(obs["markers"].numpy().reshape(-1, self.n_slots, self.n_slot_features),
                                       dtype=np.float32)
        robot = np.ascontiguousarray(obs["robot"].numpy(), dtype=np.float32)
        truth = (np.ascontiguousarray(obs[TRUTH_KEY].numpy(), dtype=np.float32) if self.n_truth
                 else np.zeros((robot.shape[0], 0), np.float32))
        logits, values = _rollout_outputs(markers, counts.astype(np.int64), robot, truth, self.slot_weights,
                                          self.head, self.critic)
        return th.from_numpy(logits), th.from_numpy(values).reshape(-1, 1)


def add_critic_truth(model, observation_space: spaces.Dict):
    """Give a trained MaskablePPO ``model`` of ``MarkerSetPolicy`` the critic's privileged input:
    its policy is made again for ``observation_space`` (the old one with ``TRUTH_KEY``) and takes
    the old weights, the truth encoder's own freshly drawn, and the critic's first layer zero on
    the new encoding, so the values, logits and actions are the old policy's until training moves
    them. Adam's moments go with their parameters (by name; zero for what is new). For a run that
    branches from a checkpoint made without the input (docs/ppo.md, the privileged critic's A/B).
    Returns ``model``, changed in place."""
    if TRUTH_KEY not in observation_space.spaces:
        raise ValueError(f"add_critic_truth: the observation space has no {TRUTH_KEY!r} key "
                         f"(make the env with critic_truth=True), keys {sorted(observation_space.spaces)}")
    old = model.policy
    if old.features_extractor.n_truth:
        raise ValueError("add_critic_truth: the model's critic reads the truth already")
    old_names = [name for name, _ in old.named_parameters()]
    old_state = old.optimizer.state_dict()
    model.observation_space = observation_space
    model._setup_model()  # SB3's own: the policy and the rollout buffer for the new space
    new = model.policy
    widened = "mlp_extractor.critic.0.weight"
    target = new.state_dict()
    with th.no_grad():
        for name, value in old.state_dict().items():
            if name == widened:
                target[name].zero_()
                target[name][:, : value.shape[1]] = value
            else:
                target[name].copy_(value)
    new.load_state_dict(target)
    moments = dict(zip(old_names, (old_state["state"].get(i) for i in range(len(old_names)))))
    state = new.optimizer.state_dict()
    for i, (name, param) in enumerate(new.named_parameters()):
        carried = moments.get(name)
        if carried is None:
            continue
        if name == widened:
            carried = {key: (th.cat([v, th.zeros(v.shape[0], param.shape[1] - v.shape[1])], dim=1)
                             if th.is_tensor(v) and v.dim() == 2 else v) for key, v in carried.items()}
        state["state"][i] = carried
    new.optimizer.load_state_dict(state)
    return model


def _kernel_knows(layer: nn.Module) -> bool:
    """Whether ``_slot_embeddings`` computes this layer: torch's encoder layer with ReLU, its attention
    with one packed input projection and biases, and no extra keys."""
    if not isinstance(layer, nn.TransformerEncoderLayer) or layer.activation is not th.nn.functional.relu:
        return False
    attention = layer.self_attn
    return bool(attention._qkv_same_embed_dim and attention.in_proj_bias is not None and attention.bias_k is None
                and layer.linear1.bias is not None and layer.norm1.weight is not None)


def _kernel_knows_all(layers) -> bool:
    return bool(layers) and all(_kernel_knows(layer) for layer in layers) and len(
        {layer.self_attn.num_heads for layer in layers}) == 1


def _matrix(linear: nn.Linear) -> np.ndarray:
    """A linear layer's weight as (in, out) for ``x @ w``, a float32 copy (np.array copies)."""
    return np.array(linear.weight.detach().numpy().T, dtype=np.float32, order="C")


def _vector(t: th.Tensor) -> np.ndarray:
    return np.array(t.detach().numpy(), dtype=np.float32)


def _slot_weights(actor: SlotActor, n_slot_features: int) -> tuple:
    """``_slot_embeddings``' weights after its two inputs: the encoder's (its first layer split into
    the markers' rows and the robot's), then each attention layer's, stacked over the layers."""
    layers = list(actor.layers)

    def stacked(get) -> np.ndarray:
        return np.array(np.stack([get(layer) for layer in layers]), dtype=np.float32, order="C")

    first = _matrix(actor.encoder[0])
    return (
        first[:n_slot_features].copy(), first[n_slot_features:].copy(), _vector(actor.encoder[0].bias),
        _matrix(actor.encoder[2]), _vector(actor.encoder[2].bias),
        stacked(lambda la: la.self_attn.in_proj_weight.detach().numpy().T),
        stacked(lambda la: _vector(la.self_attn.in_proj_bias)),
        stacked(lambda la: _matrix(la.self_attn.out_proj)), stacked(lambda la: _vector(la.self_attn.out_proj.bias)),
        stacked(lambda la: _matrix(la.linear1)), stacked(lambda la: _vector(la.linear1.bias)),
        stacked(lambda la: _matrix(la.linear2)), stacked(lambda la: _vector(la.linear2.bias)),
        stacked(lambda la: _vector(la.norm1.weight)), stacked(lambda la: _vector(la.norm1.bias)),
        stacked(lambda la: _vector(la.norm2.weight)), stacked(lambda la: _vector(la.norm2.bias)),
        np.array([layer.norm1.eps for layer in layers], np.float32),
        np.array([layer.norm_first for layer in layers], np.bool_), int(layers[0].self_attn.num_heads),
    )


def _head_weights(actor: SlotActor) -> tuple:
    """``_pointer_head``'s weights: the per-slot MLP's and the score's."""
    return (_matrix(actor.actor[0]), _vector(actor.actor[0].bias), np.array(_matrix(actor.score)[:, 0]),
            np.float32(actor.score.bias.item()))


@njit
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


@njit
def _relu(x):
    """max(x, 0) in place."""
    for i in range(x.shape[0]):
        for j in range(x.shape[1]):
            if x[i, j] < 0.0:
                x[i, j] = 0.0


@njit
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


@njit
def _slot_embeddings(markers, robot, enc_w_markers, enc_w_robot, enc_b, enc2_w, enc2_b, in_w, in_b, out_w, out_b,
                     ff1_w, ff1_b, ff2_w, ff2_b, norm1_w, norm1_b, norm2_w, norm2_b, eps, norm_first, heads):
    """The extractor's slot embeddings (n, d) of the n occupied slots ``markers`` (n, F) beside the
    robot row (R,): encoder, then the attention layers. The encoder's first layer reads
    [markers, robot] as two products."""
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
    return x


@njit
def _pointer_head(x, act_w, act_b, score_w, score_b):
    """The actor's per-slot MLP and score: one logit per row of the embeddings ``x``."""
    hidden = np.dot(x, act_w) + act_b
    _relu(hidden)
    return np.dot(hidden, score_w) + score_b


@njit
def _pooled_value(x, robot, truth, robot_w, robot_b, truth_w, truth_b, c1_w, c1_b, c2_w, c2_b, value_w, value_b):
    """The critic's value of one observation from its occupied slots' embeddings ``x``: mean and
    max over the rows, the robot's encoding, the privileged ``truth``'s (where ``truth_w`` is not
    empty), the critic's MLP and the value head."""
    n, d = x.shape
    extra = truth_w.shape[1]
    pooled = np.empty((1, 3 * d + extra), np.float32)
    for j in range(d):
        total = np.float32(0.0)
        top = x[0, j]
        for i in range(n):
            total += x[i, j]
            top = max(top, x[i, j])
        pooled[0, j] = total / n
        pooled[0, d + j] = top
    encoded = np.dot(robot, robot_w) + robot_b
    for j in range(d):
        pooled[0, 2 * d + j] = max(encoded[j], np.float32(0.0))
    if extra:
        encoded = np.dot(truth, truth_w) + truth_b
        for j in range(extra):
            pooled[0, 3 * d + j] = max(encoded[j], np.float32(0.0))
    hidden = np.dot(pooled, c1_w) + c1_b
    _relu(hidden)
    hidden = np.dot(hidden, c2_w) + c2_b
    _relu(hidden)
    return np.dot(hidden[0], value_w) + value_b


@njit
def _rollout_outputs(markers, counts, robot, truth, slot_weights, head, critic):
    """Logits (B, K; 0 for the empty slots, which the masks rule out) and values (B,) of a batch."""
    b, k = markers.shape[0], markers.shape[1]
    logits = np.zeros((b, k), np.float32)
    values = np.empty(b, np.float32)
    for row in range(b):
        n = counts[row]
        x = _slot_embeddings(np.ascontiguousarray(markers[row, :n]), robot[row], *slot_weights)
        logits[row, :n] = _pointer_head(x, *head)
        values[row] = _pooled_value(x, robot[row], truth[row], *critic)
    return logits, values


def _occupied_rows(obs: dict, fx: MarkerSetExtractor) -> tuple[np.ndarray, np.ndarray]:
    """One observation's occupied slots (n, F) and its robot row (R,), float32 views; n >= 1: with
    no occupied slot, slot 0 alone, as the extractor keeps it."""
    n = max(1, int(np.count_nonzero(np.asarray(obs["mask"]) > 0.5)))
    markers = np.asarray(obs["markers"], dtype=np.float32).reshape(fx.n_slots, fx.n_slot_features)[:n]
    return markers, np.asarray(obs["robot"], dtype=np.float32)


def _occupied(obs: dict, fx: MarkerSetExtractor) -> tuple[th.Tensor, th.Tensor]:
    """``_occupied_rows`` as tensors with a batch axis: (1, n, F) and (1, R)."""
    markers, robot = _occupied_rows(obs, fx)
    # views with the batch axis added in numpy: two torch calls, not four
    return th.from_numpy(markers[None]), th.from_numpy(robot[None])


def check_mask(masks, n: int) -> np.ndarray:
    """``masks`` as booleans, checked against an observation with ``n`` occupied slots: a mask allowing
    a slot past them belongs to another step's observation."""
    masks = np.asarray(masks, dtype=bool)
    if masks[n:].any():
        raise ValueError(f"the action mask allows slot {int(np.flatnonzero(masks[n:])[0]) + n}, but the "
                         f"observation has {n} occupied slot(s): mask and observation are of different steps")
    return masks


def _masked_argmax(logits: np.ndarray, masks) -> int:
    """The best of the n occupied slots' logits that ``masks`` allows (``check_mask``)."""
    n = logits.shape[0]
    masks = check_mask(masks, n)
    return int(np.argmax(np.where(masks[:n], logits, -np.inf)))
