"""Every module imports and every command answers ``--help`` without working; the training's parts
work one by one. The fast lane (``pytest -m "not slow"``) touches every module through these."""

import importlib
import json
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
    assert (env.max_markers, env.observer.name, env.completion_check, env.reward_scale, env.reward_unit,
            env.shaping_gamma) == (train["max_markers"], train["observation"], train["completion_check"],
                                   train["reward_scale"], train["reward_unit"], train["shaping_gamma"])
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


def test_validation_spans_the_config_s_sets_of_robots_and_sensors(tmp_path):
    import yaml

    from mars_gym.training import validation as val
    from mars_gym.training.config import DEFAULT_CONFIG, load_config

    cfg = load_config(DEFAULT_CONFIG)
    sets = val.validation_sets(cfg)
    assert {e["preset"] for e in sets} == {"map1", "map2", "map3"}
    assert {e["sensor"] for e in sets} == {"ideal", "lds01"}
    assert len({json.dumps(e["robot"], sort_keys=True) for e in sets}) >= 5  # robots between the presets too
    episodes = val.validation_episodes(cfg)
    assert len(episodes) == len(sets) * 4 * 2 and {e[0] for e in episodes} == set(range(len(sets)))
    lds = next(i for i, e in enumerate(sets) if e["sensor"] == "lds01" and e["preset"] == "map2")
    env = val.validation_env(cfg, "cave", 900000, set_index=lds)
    env.reset(seed=0)
    assert env.config.name == "map2" and env.explorer.realism and env.explorer.world.free.shape == (400, 600)
    # a run made before the sets validated the base env alone; its validation.csv takes new rows
    (tmp_path / "validation.csv").write_text("timesteps,ratio,worst,wins,episodes,truncated,completeness_gap,"
                                             "decisions,poses,seconds,best\n0,0.9,1.2,3,4,0,0.0,10,20,1.0,1\n")
    val.append_validation(tmp_path, {**dict.fromkeys(val.VALIDATION_COLUMNS, 1), "timesteps": 7,
                                     "set_ratios": "0.9;1.1"})
    rows = val.read_validation(tmp_path)
    assert [r["set_ratios"] for r in rows] == ["", "0.9;1.1"]
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"validation": {"sets": [{}, {"sensor": "nope"}]}}))
    with pytest.raises(ValueError, match=r"validation.sets\[1\]"):
        load_config(bad)
