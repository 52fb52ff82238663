"""Rollouts collected inside the worker processes (``rollouts: workers``; docs/ppo.md, issue 25 item 1).

SB3 collects a rollout in lockstep: at every step the learner computes the actions of all envs,
sends them, and waits for the slowest env before the next step. On 2 cores the learner then waits
far longer than the envs work (a drawn robot's step costs from a fraction of a millisecond to
many, and each step waits for the dearest). But under PPO the weights do not change while a
rollout is collected, so each env's rollout needs nothing of the others: each worker process gets
a copy of the weights (``KernelWeights``, the numba kernels of ``policy.RolloutKernel``) and runs
its envs for the whole rollout on its own (``collect_segment``), drawing each env's actions from
that env's own generator, seeded by (the model's seed, its step count, the env's index). The
learner then fills SB3's buffer with what came back, step by step, calling the callbacks as SB3
does (``WorkerRolloutPPO.collect_rollouts``).

What changes is only where the actions' random draws come from, so a run is as reproducible as
before, does not depend on the number of processes, and trains on the same distribution; the
values, log-probabilities and masks are those the learner's kernels would give (float rounding).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib import MaskablePPO
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.subproc_vec_env import _stack_obs  # SubprocVecEnv's own stacking

from mars_gym.observation import TRUTH_KEY

from .batched_vec_env import _step
from .environments import observed_masks

__all__ = ["KernelWeights", "collect_segment", "sample_slot", "segment_seed", "WorkerRolloutPPO", "ROLLOUTS"]

#: the ways a rollout is collected (config key ``rollouts``)
ROLLOUTS = ("lockstep", "workers")

#: the logit SB3's MaskableCategorical gives a masked action
MASKED_LOGIT = -1e8


class KernelWeights(NamedTuple):
    """A picklable copy of the policy's rollout kernels' weights (``policy.RolloutKernel``)."""

    n_slots: int
    n_slot_features: int
    n_truth: int
    slot_weights: tuple
    head: tuple
    critic: tuple

    @classmethod
    def of(cls, policy) -> KernelWeights | None:
        """The weights of ``policy`` (a ``MarkerSetPolicy``) as they are now, or None where its kernels
        cannot compute them (a layer they do not know): then the rollout stays in lockstep."""
        from .policy import RolloutKernel

        kernel = RolloutKernel(policy)
        if not kernel.compiled:
            return None
        return cls(kernel.n_slots, kernel.n_slot_features, kernel.n_truth, kernel.slot_weights, kernel.head,
                   kernel.critic)

    def outputs(self, obs: dict) -> tuple[np.ndarray, float]:
        """One observation's logits over its occupied slots (slot 0's alone when none is) and its value."""
        from .policy import _rollout_outputs

        n = max(1, int(np.count_nonzero(np.asarray(obs["mask"]) > 0.5)))
        markers = np.ascontiguousarray(np.asarray(obs["markers"], dtype=np.float32)
                                       .reshape(1, self.n_slots, self.n_slot_features))
        robot = np.ascontiguousarray(np.asarray(obs["robot"], dtype=np.float32)[None])
        truth = (np.ascontiguousarray(np.asarray(obs[TRUTH_KEY], dtype=np.float32)[None]) if self.n_truth
                 else np.zeros((1, 0), np.float32))
        logits, values = _rollout_outputs(markers, np.array([n], np.int64), robot, truth, self.slot_weights,
                                          self.head, self.critic)
        return logits[0, :n], float(values[0])


def sample_slot(logits: np.ndarray, mask: np.ndarray, u: float) -> tuple[int, float]:
    """A slot drawn from the masked softmax of ``logits`` (the occupied slots') by inverse transform
    of ``u`` in [0, 1), and its log-probability, as SB3's MaskableCategorical gives it."""
    from .policy import check_mask

    n = logits.shape[0]
    mask = check_mask(mask, n)
    masked = np.where(mask[:n], logits.astype(np.float64), MASKED_LOGIT)
    top = masked.max()
    log_norm = top + np.log(np.exp(masked - top).sum())
    cumulative = np.cumsum(np.exp(masked - log_norm))
    slot = int(np.searchsorted(cumulative, u * cumulative[-1], side="right"))
    slot = min(slot, n - 1)
    while not mask[slot]:  # u at the very end of the cumulative sum, past the last allowed slot
        slot -= 1
    return slot, float(masked[slot] - log_norm)


def segment_seed(seed: int | None, num_timesteps: int, env_index: int) -> list[int]:
    """The entropy of one env's generator for the rollout that starts at ``num_timesteps``: the same
    for any number of processes, and the same when a run resumes from a checkpoint there."""
    return [0 if seed is None else int(seed), int(num_timesteps), int(env_index)]


def collect_segment(envs: list, observations: list[dict], reset_infos: list[dict], weights: KernelWeights,
                    n_steps: int, seeds: list[list[int]], gamma: float) -> list[dict]:
    """``n_steps`` steps of each env in ``envs``, one env after the other, each from its observation
    in ``observations`` (updated in place, as ``reset_infos``), its actions drawn under ``weights``
    by ``np.random.default_rng(seeds[i])``. Each env steps and auto-resets as in SB3's VecEnvs
    (``batched_vec_env._step``). Per env: the observations acted on (stacked, key by key), the
    masks, actions, values, log-probabilities, rewards, dones and infos of each step, the value
    term that SB3 adds to a truncated episode's last reward (gamma times the value of its terminal
    observation; 0 elsewhere), the observation after the last step, and the info of the env's last
    reset."""
    out = []
    for i, env in enumerate(envs):
        rng = np.random.default_rng(seeds[i])
        obs = observations[i]
        seen, masks, infos = [], [], []
        actions = np.empty(n_steps, np.int64)
        values, log_probs, rewards, bootstrap = (np.zeros(n_steps, np.float64) for _ in range(4))
        dones = np.zeros(n_steps, bool)
        for t in range(n_steps):
            mask = observed_masks(obs)
            logits, values[t] = weights.outputs(obs)
            actions[t], log_probs[t] = sample_slot(logits, mask, rng.random())
            seen.append(obs)
            masks.append(mask)
            obs, rewards[t], dones[t], info, reset_infos[i] = _step(env, actions[t], reset_infos[i])
            if dones[t] and info.get("terminal_observation") is not None and info.get("TimeLimit.truncated", False):
                bootstrap[t] = gamma * weights.outputs(info["terminal_observation"])[1]
            infos.append(info)
        observations[i] = obs
        out.append({"obs": {key: np.stack([o[key] for o in seen]) for key in seen[0]}, "masks": np.stack(masks),
                    "actions": actions, "values": values, "log_probs": log_probs, "rewards": rewards,
                    "bootstrap": bootstrap, "dones": dones, "infos": infos, "last_obs": obs,
                    "reset_info": reset_infos[i]})
    return out


def _segment_env(env: VecEnv):
    """``env`` where it and every VecEnv under it collect segments in their own class
    (``collect_segments``), else None. A VecEnvWrapper answers any attribute of the env it wraps,
    but one that changes observations or rewards (VecNormalize) must not be bypassed."""
    inner = env
    while callable(getattr(type(inner), "collect_segments", None)):
        if not isinstance(inner, VecEnvWrapper):
            return env
        inner = inner.venv
    return None


class WorkerRolloutPPO(MaskablePPO):
    """MaskablePPO whose rollouts are collected inside the worker processes (``worker_rollouts``,
    module docstring) where its env can (a ``BatchedSubprocVecEnv`` under ``ObservedActionMasks``)
    and its policy's kernels know the layers; in lockstep, as MaskablePPO's own, otherwise. It
    trains, saves and loads as MaskablePPO: a model it saved loads in either class."""

    #: whether to collect in the workers (train.py sets it from the config's ``rollouts``; not saved)
    worker_rollouts: bool = False

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "worker_rollouts"]

    def collect_rollouts(self, env, callback, rollout_buffer, n_rollout_steps: int, use_masking: bool = True) -> bool:
        segment_env = _segment_env(env) if self.worker_rollouts and use_masking else None
        weights = KernelWeights.of(self.policy) if segment_env is not None else None
        if weights is None or self.use_sde or not isinstance(self.action_space, spaces.Discrete):
            return super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps, use_masking)
        self.policy.set_training_mode(False)
        rollout_buffer.reset()
        callback.on_rollout_start()
        n_envs = env.num_envs
        seeds = [segment_seed(self.seed, self.num_timesteps, i) for i in range(n_envs)]
        segments = segment_env.collect_segments(weights, n_rollout_steps, seeds, self.gamma)
        stacked = {key: np.stack([s[key] for s in segments], axis=1)
                   for key in ("masks", "actions", "values", "log_probs", "rewards", "bootstrap", "dones")}
        obs = {key: np.stack([s["obs"][key] for s in segments], axis=1) for key in segments[0]["obs"]}
        last_obs = _stack_obs([s["last_obs"] for s in segments], env.observation_space)
        for t in range(n_rollout_steps):
            actions, dones = stacked["actions"][t], stacked["dones"][t]
            rewards = stacked["rewards"][t].copy()
            infos = [s["infos"][t] for s in segments]
            new_obs = last_obs if t == n_rollout_steps - 1 else {key: v[t + 1] for key, v in obs.items()}
            self.num_timesteps += n_envs
            callback.update_locals({"actions": actions, "new_obs": new_obs, "rewards": rewards, "dones": dones,
                                    "infos": infos, "n_steps": t})
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            rollout_buffer.add({key: v[t] for key, v in obs.items()}, actions.reshape(-1, 1),
                               rewards + stacked["bootstrap"][t], self._last_episode_starts,
                               th.as_tensor(stacked["values"][t], dtype=th.float32),
                               th.as_tensor(stacked["log_probs"][t], dtype=th.float32),
                               action_masks=stacked["masks"][t])
            self._last_episode_starts = dones
        self._last_obs = last_obs
        with th.no_grad():
            values = self.policy.predict_values(self.policy.obs_to_tensor(last_obs)[0])
        rollout_buffer.compute_returns_and_advantage(last_values=values, dones=stacked["dones"][-1])
        callback.on_rollout_end()
        return True
