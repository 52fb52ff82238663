"""Every module imports and every command answers ``--help`` without working; the training's parts
work one by one. The fast lane (``pytest -m "not slow"``) touches every module through these."""

import importlib
import pkgutil
import runpy
import sys
from pathlib import Path

import numpy as np
import pytest

import agents
import mars_gym

ROOT = Path(__file__).resolve().parents[1]
MODULES = sorted(m.name for pkg in (mars_gym, agents) for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."))
SCRIPTS = sorted(str(p.relative_to(ROOT)) for folder in ("eval", "train", "studies", "maps")
                 for p in (ROOT / folder).glob("*.py"))
#: the package's commands (``python -m ...``, the console scripts), each by its ``main``
MODULE_COMMANDS = ["mars_gym.__main__", "mars_gym.simulator_speed", "mars_gym.mapgen", "mars_gym.training.profile",
                   "mars_gym.training.train", "mars_gym.evaluation.cli", "mars_gym.evaluation.compare",
                   "mars_gym.evaluation.decision_cost", "mars_gym.training.plot_curve"]


@pytest.mark.parametrize("name", MODULES)
def test_every_module_imports(name):
    importlib.import_module(name)


def _help(run, monkeypatch, capsys, argv0):
    monkeypatch.setattr(sys, "argv", [argv0, "--help"])
    with pytest.raises(SystemExit) as stop:
        run()
    # a command that did work before answering would have printed it, or not stopped at all
    assert stop.value.code == 0
    assert "usage:" in capsys.readouterr().out


@pytest.mark.parametrize("script", SCRIPTS)
def test_every_script_answers_help_and_runs_nothing(script, monkeypatch, capsys):
    _help(lambda: runpy.run_path(str(ROOT / script), run_name="__main__"), monkeypatch, capsys, script)


@pytest.mark.parametrize("module", MODULE_COMMANDS)
def test_every_module_command_answers_help(module, monkeypatch, capsys):
    main = importlib.import_module(module).main
    if module == "mars_gym.__main__":
        _help(lambda: main(["run", "--help"]), monkeypatch, capsys, module)
    else:
        _help(lambda: main(["--help"]), monkeypatch, capsys, module)


# --- the training's parts, each on its own ------------------------------------------------------
def test_validation_and_training_envs_are_one_config_s_envs():
    from mars_gym.training.config import DEFAULT_CONFIG, env_kwargs, load_config
    from mars_gym.training.validation import validation_env

    cfg = load_config(DEFAULT_CONFIG)
    env = validation_env(cfg, "office", 900000)
    train = env_kwargs(cfg)
    assert (env.max_markers, env.observer.name, env.completion_check, env.reward_scale, env.shaping_gamma) == (
        train["max_markers"], train["observation"], train["completion_check"], train["reward_scale"],
        train["shaping_gamma"])
    assert env.config.name == train["preset"] and env.max_markers == 32


def test_run_folder_finds_the_newest_checkpoint_and_validation_rows_round_trip(tmp_path):
    from mars_gym.training.run_folder import latest_checkpoint
    from mars_gym.training.validation import VALIDATION_COLUMNS, append_validation, read_validation

    assert latest_checkpoint(tmp_path) is None
    (tmp_path / "checkpoints").mkdir()
    for steps in (64, 1024, 128):
        (tmp_path / "checkpoints" / f"ppo_{steps}_steps.zip").write_bytes(b"")
    (tmp_path / "checkpoints" / "ppo_final.zip").write_bytes(b"")
    assert latest_checkpoint(tmp_path).name == "ppo_1024_steps.zip"
    row = dict.fromkeys(VALIDATION_COLUMNS, 1)
    append_validation(tmp_path, {**row, "timesteps": 5})
    append_validation(tmp_path, {**row, "timesteps": 9})
    assert [r["timesteps"] for r in read_validation(tmp_path)] == ["5", "9"]


def test_callbacks_take_their_parameters_explicitly(tmp_path):
    from mars_gym.training.callbacks import AtomicCheckpointCallback, SpeedCallback, ValidationCallback

    assert AtomicCheckpointCallback(tmp_path, 64).freq == 64 and SpeedCallback(every_s=5).every_s == 5.0
    assert ValidationCallback({}, tmp_path, [], 128).run == tmp_path


def test_the_warm_start_collects_labels_of_the_rule():
    from mars_gym.mapgen import MapSampler
    from mars_gym.training.warm_start import collect_demos

    kwargs = {"map": MapSampler(("office",), (100, 140), "map3", range(0, 5)), "preset": "map3", "max_markers": 8}
    obs, masks, actions, driven = collect_demos(kwargs, 1, seed=0)
    assert len(obs) == len(actions) == masks.shape[0] and 0 < len(actions) <= driven
    assert np.all(masks[np.arange(len(actions)), actions])  # the rule's slot is an occupied one
