"""The warm start of training (``warm_start`` of the config), before any PPO step:

1. behaviour cloning of a scripted rule (``ttr``) on its own episodes;
2. DAgger rounds: the cloned policy drives, the rule relabels what it saw, every round's labels
   are aggregated and cloned again;
3. the critic fitted to the Monte Carlo returns of the cloned policy (the shared encoder frozen).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from mars_gym.files import atomic_path, write_atomic

from .config import env_kwargs, stages

__all__ = ["warm_start", "collect_demos", "behaviour_clone", "agreement", "collect_returns", "fit_value"]


def collect_demos(kwargs: dict, episodes: int, seed: int, rule: str = "ttr", policy=None, rng_seed: int = 0):
    """Observations, masks and the slot ``rule`` picks, over ``episodes`` episodes on training maps.

    With ``policy`` None the rule drives (behaviour cloning); else the policy's greedy choice drives
    and the rule only labels (DAgger). States where the rule's marker is in no slot are not kept.
    Returns (observations, masks, actions, decisions driven).
    """
    from mars_gym.envs import MarsExploreEnv
    from mars_gym.selection import select

    env = MarsExploreEnv(**{**kwargs, "shaping_gamma": None, "action_type": "marker"})
    rng = np.random.default_rng(rng_seed)
    greedy = policy.frozen_actor() if policy is not None else None  # fixed weights while it drives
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
                marker = int(slots[greedy(obs, mask)])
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
