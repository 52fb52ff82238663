"""Rollouts collected in the workers (``rollouts: workers``): what reaches PPO's buffer is what the
policy and the envs give, and the same for any number of processes."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch as th
import yaml

from mars_gym.training.rollouts import KernelWeights, WorkerRolloutPPO, collect_segment, sample_slot, segment_seed

TINY = {
    "env": {"size": [100, 140], "families": ["office", "cave"], "max_markers": 8},
    "curriculum": [{"timesteps": 64, "envs": [{}, {"robot": {"m2p": 10}}]}],
    "workers_per_entry": 2,
}
N_STEPS = 16


def test_a_slot_is_drawn_from_the_masked_softmax():
    from sb3_contrib.common.maskable.distributions import MaskableCategorical

    logits = np.array([0.5, -1.0, 2.0, 0.0], np.float32)
    mask = np.array([True, False, True, True, False, False])  # six slots, four occupied, one of them masked
    reference = MaskableCategorical(logits=th.tensor(np.r_[logits, 0.0, 0.0])[None], masks=mask[None])
    p = reference.probs[0].numpy()[:4]
    draws = 20_000
    counts = np.zeros(4)
    for u in (np.arange(draws) + 0.5) / draws:  # a grid over [0, 1): the frequencies are the probabilities
        slot, log_prob = sample_slot(logits, mask, u)
        counts[slot] += 1
        assert log_prob == pytest.approx(float(reference.log_prob(th.tensor([slot]))[0]), abs=1e-5)
    assert counts[1] == 0
    np.testing.assert_allclose(counts / draws, p, atol=2 / draws)
    assert sample_slot(logits, mask, 1.0 - 1e-16)[0] == 3  # the very end falls on the last allowed slot
    with pytest.raises(ValueError, match="allows slot 4, but the observation has 4 occupied"):
        sample_slot(logits, np.array([True, False, True, True, True, False]), 0.5)


def test_each_env_draws_from_its_own_generator():
    assert segment_seed(7, 1024, 3) == [7, 1024, 3] and segment_seed(None, 0, 1) == [0, 0, 1]
    assert np.random.default_rng(segment_seed(7, 1024, 3)).random() != np.random.default_rng(
        segment_seed(7, 1024, 2)).random()


def _cfg(tmp_path):
    from mars_gym.training.config import load_config

    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(TINY))
    return load_config(config)


def _model(venv, cfg):
    from mars_gym.training.config import policy_kwargs
    from mars_gym.training.policy import MarkerSetPolicy

    model = WorkerRolloutPPO(MarkerSetPolicy, venv, n_steps=N_STEPS, batch_size=32, n_epochs=1, seed=5,
                             device="cpu", policy_kwargs=policy_kwargs(cfg))
    model.worker_rollouts = True
    return model


class _Counter:
    """Counts the steps the callbacks see, and keeps their infos."""

    def __init__(self):
        from stable_baselines3.common.callbacks import BaseCallback

        class Counting(BaseCallback):
            def _on_step(inner) -> bool:
                self.steps.append(inner.num_timesteps)
                return True

        self.steps: list[int] = []
        self.callback = Counting()


def _collect(cfg, processes: int):
    from mars_gym.training.batched_vec_env import BatchedSubprocVecEnv
    from mars_gym.training.config import env_kwargs, stages
    from mars_gym.training.environments import ObservedActionMasks, make_env_fn

    fns = [make_env_fn(env_kwargs(cfg, env), rank, 3) for rank, env in enumerate(stages(cfg)[0][2])]
    venv = ObservedActionMasks(BatchedSubprocVecEnv(fns, processes))
    try:
        model = _model(venv, cfg)
        model._setup_learn(10 * N_STEPS * venv.num_envs, None)  # resets the envs, as learn does
        counter = _Counter()
        counter.callback.init_callback(model)
        assert model.collect_rollouts(venv, counter.callback, model.rollout_buffer, N_STEPS)
        return model, counter, fns
    finally:
        venv.close()


@pytest.mark.slow  # spawns worker processes
def test_worker_rollouts_fill_the_buffer_as_the_policy_and_the_envs_give_it(tmp_path):
    from stable_baselines3.common.vec_env import DummyVecEnv

    cfg = _cfg(tmp_path)
    model, counter, fns = _collect(cfg, 2)
    buffer, n_envs = model.rollout_buffer, 4
    assert counter.steps == [n_envs * (t + 1) for t in range(N_STEPS)] and model.num_timesteps == N_STEPS * n_envs
    obs = {key: th.as_tensor(v.reshape(N_STEPS * n_envs, *v.shape[2:])) for key, v in buffer.observations.items()}
    actions = th.as_tensor(buffer.actions.reshape(-1))
    masks = buffer.action_masks.reshape(N_STEPS * n_envs, -1)
    assert masks[np.arange(len(masks)), actions.numpy().astype(int)].all()  # every action allowed by its mask
    with th.no_grad():
        values, log_prob, _ = model.policy.evaluate_actions(obs, actions, action_masks=masks)
    np.testing.assert_allclose(buffer.values.reshape(-1), values.numpy().reshape(-1), atol=1e-4)
    np.testing.assert_allclose(buffer.log_probs.reshape(-1), log_prob.numpy(), atol=1e-4)
    # the same envs in this process, stepped with the actions drawn: the same episodes
    one = DummyVecEnv(fns)
    one.seed(model.seed)  # the model seeds its env (SB3's set_random_seed)
    replayed = one.reset()
    for t in range(N_STEPS):
        for key, value in replayed.items():
            np.testing.assert_array_equal(buffer.observations[key][t], value, err_msg=f"step {t} {key}")
        replayed, rewards, dones, _ = one.step(buffer.actions[t].reshape(-1).astype(int))
        np.testing.assert_allclose(buffer.rewards[t], rewards, rtol=1e-6)  # no episode is truncated this soon
        if t + 1 < N_STEPS:
            np.testing.assert_array_equal(buffer.episode_starts[t + 1], dones.astype(np.float32))
    one.close()
    # the draws are the envs' own: another number of processes gives the same buffer
    other, _, _ = _collect(cfg, 1)
    for name in ("actions", "rewards", "values", "log_probs", "episode_starts", "action_masks"):
        np.testing.assert_array_equal(getattr(other.rollout_buffer, name), getattr(buffer, name), err_msg=name)


def test_a_truncated_episode_gets_the_value_of_its_terminal_observation(tmp_path):
    from gymnasium.wrappers import TimeLimit
    from stable_baselines3.common.vec_env import DummyVecEnv

    from mars_gym.training.config import env_kwargs, worker_env
    from mars_gym.training.environments import make_training_env

    cfg = _cfg(tmp_path)
    env = TimeLimit(make_training_env(env_kwargs(cfg, worker_env(cfg, {}))), max_episode_steps=3)
    model = _model(DummyVecEnv([lambda: make_training_env(env_kwargs(cfg, worker_env(cfg, {})))]), cfg)
    observations = [env.reset(seed=2)[0]]
    weights = KernelWeights.of(model.policy)
    (segment,) = collect_segment([env], observations, [{}], weights, 5, [segment_seed(5, 0, 0)], 0.9)
    assert segment["dones"].tolist() == [False, False, True, False, False]
    terminal = segment["infos"][2]["terminal_observation"]
    assert segment["infos"][2]["TimeLimit.truncated"]
    with th.no_grad():
        value = float(model.policy.predict_values(model.policy.obs_to_tensor(terminal)[0])[0, 0])
    assert segment["bootstrap"][2] == pytest.approx(0.9 * value, abs=1e-4)
    assert segment["bootstrap"][[0, 1, 3, 4]].tolist() == [0.0] * 4
    np.testing.assert_array_equal(observations[0]["markers"], segment["last_obs"]["markers"])
    # a model saved by WorkerRolloutPPO is MaskablePPO's, without the collection setting
    from sb3_contrib import MaskablePPO

    model.save(tmp_path / "model.zip")
    loaded = MaskablePPO.load(tmp_path / "model.zip", device="cpu")
    assert not hasattr(loaded, "worker_rollouts")
    assert WorkerRolloutPPO.load(tmp_path / "model.zip", device="cpu").worker_rollouts is False


@pytest.mark.slow  # two interpreters, each compiling the kernels
def test_the_kernels_give_the_same_numbers_compiled_or_loaded_from_the_cache(tmp_path):
    # with fastmath the rollout kernel's values differed in their last bit between a fresh compile
    # and its cached copy, so the first run after a change trained other weights than the next
    script = (
        "import numpy as np, hashlib\n"
        "from sb3_contrib import MaskablePPO\n"
        "from mars_gym.training.policy import RolloutKernel, _rollout_outputs\n"
        "k = RolloutKernel(MaskablePPO.load('agents/models/ppo_selector.zip', device='cpu').policy)\n"
        "rng = np.random.default_rng(0)\n"
        "m = rng.uniform(-1, 1, (16, k.n_slots, k.n_slot_features)).astype(np.float32)\n"
        "r = rng.uniform(-1, 1, (16, 6)).astype(np.float32)\n"
        "c = rng.integers(1, k.n_slots + 1, 16).astype(np.int64)\n"
        "lo, va = _rollout_outputs(m, c, r, np.zeros((16, 0), np.float32), k.slot_weights, k.head, k.critic)\n"
        "print(hashlib.sha256(lo.tobytes() + va.tobytes()).hexdigest())\n"
    )
    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    runs = [subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=root, env=env,
                           timeout=300) for _ in range(2)]
    for run in runs:
        assert run.returncode == 0, run.stderr[-2000:]
    assert any((tmp_path / "numba").rglob("*.nbi"))  # the second run read what the first compiled
    assert runs[0].stdout == runs[1].stdout
