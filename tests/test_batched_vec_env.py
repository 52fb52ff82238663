"""BatchedSubprocVecEnv: the envs dealt out to fewer processes step exactly as in one process."""

from __future__ import annotations

import functools

import numpy as np
import pytest
import yaml

from mars_gym.training.batched_vec_env import BatchedSubprocVecEnv, process_groups

TINY = {
    "env": {"size": [100, 140], "families": ["office", "cave"], "max_markers": 8},
    "curriculum": [{"timesteps": 64, "envs": [{}, {"robot": {"m2p": 10}}]}],
    "workers_per_entry": 2,  # 4 envs: in 3 processes, one process steps two
}


def test_the_envs_are_dealt_out_to_the_processes_in_turn():
    assert process_groups(8, 2) == [[0, 2, 4, 6], [1, 3, 5, 7]]
    assert process_groups(4, 3) == [[0, 3], [1], [2]]
    assert process_groups(2, 5) == [[0], [1]]  # never a process without an env
    for n_envs in range(1, 10):
        for n_processes in range(1, 10):
            groups = process_groups(n_envs, n_processes)
            assert sorted(i for g in groups for i in g) == list(range(n_envs))
            assert max(map(len, groups)) - min(map(len, groups)) <= 1
    with pytest.raises(ValueError, match="n_processes >= 1"):
        process_groups(4, 0)


def _env_fns(tmp_path):
    from mars_gym.training.config import env_kwargs, load_config, stages
    from mars_gym.training.environments import make_env_fn

    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(TINY))
    cfg = load_config(config)
    return [make_env_fn(env_kwargs(cfg, env), rank, 3) for rank, env in enumerate(stages(cfg)[0][2])]


def _same(a, b, where="") -> None:
    """Observations, infos and their terminal observations equal to the last bit."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            if not (key == "t" and where.endswith(".episode")):  # Monitor's wall time of the episode
                _same(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, where
        np.testing.assert_array_equal(a, b, err_msg=where)
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and np.isnan(a):
        assert np.isnan(b), where
    else:
        assert a == b, where


@pytest.mark.slow  # spawns worker processes
def test_batched_processes_step_the_episodes_of_one_process(tmp_path):
    from stable_baselines3.common.vec_env import DummyVecEnv

    fns = _env_fns(tmp_path)
    one = DummyVecEnv(fns)
    batched = BatchedSubprocVecEnv(fns, 3)
    try:
        assert batched.groups == [[0, 3], [1], [2]] and batched.num_envs == 4
        assert batched.observation_space == one.observation_space and batched.action_space == one.action_space
        for venv in (one, batched):
            venv.seed(11)
        obs = one.reset()
        _same(obs, batched.reset(), "reset")
        _same(list(one.reset_infos), list(batched.reset_infos), "reset_infos")
        rng = np.random.default_rng(0)
        episodes = 0
        for step in range(200):
            actions = np.array([rng.choice(np.flatnonzero(m > 0.5)) if (m > 0.5).any() else 0 for m in obs["mask"]])
            obs, rewards, dones, infos = one.step(actions)
            b_obs, b_rewards, b_dones, b_infos = batched.step(actions)
            _same(obs, b_obs, f"step {step}: obs")
            # DummyVecEnv keeps rewards in float32, SubprocVecEnv (and this VecEnv) stacks the envs' floats
            assert b_rewards.dtype == np.float64
            _same(rewards, b_rewards.astype(rewards.dtype), f"step {step}: rewards")
            _same(dones, b_dones, f"step {step}: dones")
            _same(list(infos), list(b_infos), f"step {step}: infos")  # terminal_observation, episode included
            episodes += int(dones.sum())
        assert episodes >= 2, "the test should cross episode ends (the auto-reset)"
        # the other calls reach the envs they name, answered in the order asked
        assert batched.env_method("get_wrapper_attr", "max_markers", indices=[3, 0]) == [8, 8]
        assert batched.get_attr("render_mode") == one.get_attr("render_mode")
        batched.set_attr("mark", 7, indices=[1, 3])
        assert batched.env_method("get_wrapper_attr", "mark", indices=[3, 1]) == [7, 7]
        assert batched.has_attr("mark") is False  # envs 0 and 2 have none
        with pytest.raises(AttributeError, match=r"envs \[0, 3\]"):
            batched.get_attr("mark", indices=[0])
        from stable_baselines3.common.monitor import Monitor

        assert batched.env_is_wrapped(Monitor) == [True] * 4
        _same(batched.env_method("action_masks"), one.env_method("action_masks"), "masks")
    finally:
        one.close()
        batched.close()
    assert all(not p.is_alive() for p in batched.processes)


def _failing(fn):
    import gymnasium as gym

    class Failing(gym.Wrapper):
        steps = 0

        def step(self, action):
            type(self).steps += 1
            if type(self).steps == 2:
                raise ValueError("the env broke on its second step")
            return self.env.step(action)

    return Failing(fn())


@pytest.mark.slow  # spawns worker processes
def test_an_env_that_fails_is_named_and_the_others_close(tmp_path):
    fns = _env_fns(tmp_path)[:2]
    venv = BatchedSubprocVecEnv([fns[0], functools.partial(_failing, fns[1])], 2)
    venv.seed(0)
    venv.reset()
    venv.step(np.zeros(2, dtype=int))
    with pytest.raises(RuntimeError, match=r"(?s)'step' failed in worker process 1 \(envs \[1\]\).*second step"):
        venv.step(np.zeros(2, dtype=int))
    venv.close()
    assert all(not p.is_alive() for p in venv.processes)


def _unmakeable():
    raise ValueError("no such map: nowhere.png")


@pytest.mark.slow  # spawns worker processes
def test_an_env_that_cannot_be_made_is_named(tmp_path):
    fns = _env_fns(tmp_path)[:1]
    with pytest.raises(RuntimeError, match=r"(?s)'get_spaces' failed in worker process 1 .*nowhere.png"):
        BatchedSubprocVecEnv([fns[0], _unmakeable], 2)


def _dying():
    import os

    os._exit(3)


@pytest.mark.slow  # spawns worker processes
def test_a_process_that_dies_is_named_with_its_exit_code(tmp_path):
    fns = _env_fns(tmp_path)[:1]
    with pytest.raises(RuntimeError, match=r"worker process 1 \(envs \[1\]\) ended before answering 'get_spaces', "
                                           r"exit code 3"):
        BatchedSubprocVecEnv([fns[0], _dying], 2)
