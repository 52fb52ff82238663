"""A tiny end-to-end training run: trains, saves, reloads, evaluates; the ppo agent obeys masks."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

import agents
from agents.ppo import PPOAgent
from mars_gym.envs import MarsExploreEnv
from mars_gym.training.train import DEFAULT_CONFIG

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("train")
    cfg = yaml.safe_load(DEFAULT_CONFIG.read_text())
    cfg["env"].update(size=[100, 140], families=["office", "cave"], max_markers=8)
    cfg.update(total_timesteps=256, n_envs=1, eval_freq=128, n_eval_episodes=1, checkpoint_freq=128)
    cfg["ppo"].update(n_steps=128, batch_size=64, n_epochs=1)
    config = tmp / "tiny.yaml"
    config.write_text(yaml.safe_dump(cfg))
    run = tmp / "run"
    export = tmp / "model" / "ppo_selector.zip"
    cmd = [sys.executable, str(ROOT / "train" / "train.py"), "--config", str(config), "--run", str(run),
           "--export", str(export), "--no-progress"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "env steps/s" in out.stdout and "simulated poses/s" in out.stdout
    return run, export, cmd, out


def test_training_writes_a_run_folder(tiny_model):
    run, export, _, _ = tiny_model
    for name in ("config.yaml", "model.zip", "best_model.zip", "evaluations.npz"):
        assert (run / name).is_file(), name
    assert list((run / "checkpoints").glob("ppo_*_steps.zip"))
    assert export.is_file() and export.with_suffix(".json").is_file()
    evals = np.load(run / "evaluations.npz")
    assert evals["timesteps"].size >= 1


def test_resume_goes_on_from_the_last_checkpoint(tiny_model):
    run, _, cmd, _ = tiny_model
    again = subprocess.run(cmd[:-1] + ["--no-progress", "--timesteps", "384", "--resume"], capture_output=True,
                           text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "resuming from" in again.stdout
    refused = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert refused.returncode == 2 and "--resume" in refused.stderr


def test_ppo_agent_reloads_evaluates_and_never_picks_a_masked_marker(tiny_model):
    _, export, _, _ = tiny_model
    agent = PPOAgent(export, seed=0)
    env = MarsExploreEnv(map=np.pad(np.full((90, 130), 255, np.uint8), 5), preset="map3", **agent.env_options)
    obs, info = env.reset(seed=0)
    for _ in range(200):
        action = agent.act(env, obs, info)
        assert env.action_masks()[action]
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    result = agents.run_episode(PPOAgent(export, seed=1), env, seed=1)
    assert result["poses"] > 0 and result["completeness"] > 50.0


def test_missing_model_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="no model at"):
        agents.make("ppo", model_path=tmp_path / "nothing.zip")
