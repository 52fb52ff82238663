"""Every command checks before it works (issue "Every command checks before it works"): a wrong
value is one line on stderr naming the culprit, exit status 2, before any episode or training
step, and nothing written."""

import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

import agents
import mars_gym  # noqa: F401 (registers the env)
from mars_gym.__main__ import main as run_main
from mars_gym.evaluation import cli as eval_cli
from mars_gym.render import write_png
from mars_gym.training import profile
from mars_gym.training import train as train_cli
from mars_gym.world import MapError, World

from .conftest import rooms_map

FAIL_WITHIN_S = 8.0  # a check, not an episode: map3's runs take minutes


def _refused(main, argv, named, capsys, root: Path, within_s: float = FAIL_WITHIN_S):
    """``main(argv)`` exits 2 quickly with one error line naming ``named``; nothing new under ``root``."""
    before = sorted(root.rglob("*"))
    t0 = time.perf_counter()
    code = main(argv)
    took = time.perf_counter() - t0
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert err.startswith("error: ") and "\n" not in err and "Traceback" not in err, err
    assert named in err, err
    assert took < within_s, f"{took:.1f} s to fail"
    assert sorted(root.rglob("*")) == before, "something was written"
    return err


@pytest.fixture
def rooms(tmp_path):
    return write_png(tmp_path / "rooms.png", rooms_map())


@pytest.fixture
def a_file(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    return blocker


@pytest.mark.parametrize("option", ["--out", "--video", "--log", "--ros-map"])
def test_run_checks_every_output_before_the_episode(option, rooms, a_file, tmp_path, capsys):
    target = {"--out": a_file / "out", "--video": a_file / "run.gif", "--log": a_file / "run.csv",
              "--ros-map": a_file / "g"}[option]
    argv = ["run", "--map", str(rooms), "--preset", "map3", "--out", str(tmp_path / "out")]
    argv = [*argv, option, str(target)] if option != "--out" else [*argv[:-2], "--out", str(target)]
    _refused(run_main, argv, option, capsys, tmp_path)


@pytest.mark.parametrize("argv, named", [
    (["--seed", "-1"], "--seed"),
    (["--agent", "mst:zz=1"], "never reads ['zz']"),
    (["--agent", "teleport"], "--agent: unknown agent 'teleport'"),
    (["--set", "name=foo"], "'name' is the preset's own name"),
])
def test_run_names_a_bad_value(argv, named, rooms, tmp_path, capsys):
    _refused(run_main, ["run", "--map", str(rooms), "--preset", "map3", "--out", str(tmp_path / "o"), *argv], named,
             capsys, tmp_path)


def test_run_takes_an_agent_with_parameters_as_eval_does(rooms, tmp_path, capsys):
    assert run_main(["run", "--map", str(rooms), "--preset", "map3", "--agent", "mst:rho=5",
                     "--out", str(tmp_path / "o")]) == 0
    assert "agent mst:rho=5" in capsys.readouterr().out


@pytest.mark.parametrize("argv, named", [
    (["--agents", "msp", "msp:turn_weight=9"], "never reads ['turn_weight']"),
    (["--agents", "msp:mu=3"], "never reads ['mu']"),
    (["--set", "name=foo"], "'name' is the preset's own name"),
])
def test_eval_refuses_what_no_run_would_read(argv, named, rooms, tmp_path, capsys):
    _refused(eval_cli.main, ["--maps", str(rooms), "--preset", "map3", "--out", str(tmp_path / "res"), *argv],
             named, capsys, tmp_path)


def test_the_robot_s_name_is_no_robot_setting():
    with pytest.raises(ValueError, match="'name' is the preset's own name"):
        gym.make("MarsExplore-v0", map=rooms_map(), robot={"name": "foo"})
    assert agents.make("ttr", turn_weight=2).turn_weight == 2.0
    with pytest.raises(ValueError, match="never reads"):
        agents.make("msa", mu=2)


def _config(tmp_path, text: str) -> Path:
    path = tmp_path / "cfg.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("text, named", [
    ("ppo: {learning_rat: 0.1}\n", "ppo.learning_rat"),
    ("policy: {n_head: 4}\n", "policy.n_head"),
    ("warm_start: {rule: tsp}\n", "'warm_start.rule'"),
    ("ppo: {n_steps: abc}\n", "'ppo.n_steps'"),
    ("ppo: {gamma: 1.5}\n", "'ppo.gamma'"),
    ("policy: {embed_dim: 30, n_heads: 4}\n", "multiple of 'policy.n_heads'"),
])
def test_train_validates_every_section_before_anything_is_written(text, named, tmp_path, capsys):
    config = _config(tmp_path, text)
    _refused(train_cli.main, ["--config", str(config), "--run", str(tmp_path / "run")], named, capsys, tmp_path)


def test_train_resume_with_nothing_to_resume_is_refused(tmp_path, capsys):
    (tmp_path / "typo").mkdir()
    _refused(train_cli.main, ["--run", str(tmp_path / "typo"), "--resume"], "nothing to resume in", capsys, tmp_path)


@pytest.mark.parametrize("option", ["--run", "--export"])
def test_train_checks_its_outputs_first(option, a_file, tmp_path, capsys):
    argv = {"--run": ["--run", str(a_file / "run")],
            "--export": ["--run", str(tmp_path / "run"), "--export", str(a_file / "model.zip")]}[option]
    _refused(train_cli.main, argv, option, capsys, tmp_path)


def test_the_ppo_names_in_the_config_are_maskable_ppo_s_own():
    import inspect

    from sb3_contrib import MaskablePPO

    from mars_gym.training.config import PPO_KEYS

    assert set(PPO_KEYS) <= set(inspect.signature(MaskablePPO.__init__).parameters)


def test_profile_names_a_model_of_another_env(tmp_path, capsys):
    # the shipped model reads K = 32 slots; a config of 8 gives another observation space
    from agents.ppo import DEFAULT_MODEL

    config = _config(tmp_path, "env: {max_markers: 8}\n")
    _refused(profile.main, ["--config", str(config), "--model", str(DEFAULT_MODEL), "--steps", "8"],
             "does not read the env of", capsys, tmp_path, within_s=30)


@pytest.mark.parametrize("argv, named", [
    (["--workers", "--stage", "0"], "--stage must be 1-"),
    (["--workers", "--stage", "9"], "--stage must be 1-"),
    (["--stage", "2"], "--stage needs --workers"),
])
def test_profile_names_a_stage_it_cannot_run(argv, named, tmp_path, capsys):
    _refused(profile.main, [*argv, "--steps", "8"], named, capsys, tmp_path)


def test_profile_refuses_an_adaptive_stage_naming_it(tmp_path, capsys):
    config = _config(tmp_path, "curriculum:\n  - {timesteps: 64, envs: [{}]}\n  - {timesteps: 64, envs: validation}\n")
    _refused(profile.main, ["--config", str(config), "--workers", "--stage", "2", "--steps", "8"],
             "draws its envs from validation", capsys, tmp_path)


@pytest.mark.parametrize("missing", ["resolution", "origin"])
def test_a_ros_yaml_without_resolution_or_origin_is_refused_as_map_server_does(missing, tmp_path):
    import cv2

    cv2.imwrite(str(tmp_path / "m.pgm"), np.full((40, 40), 254, np.uint8))
    meta = {"image": "m.pgm", "resolution": 0.05, "origin": [0.0, 0.0, 0.0]}
    del meta[missing]
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(meta))
    with pytest.raises(MapError, match=rf"m\.yaml.*needs \['{missing}'\]"):
        World.from_file(tmp_path / "m.yaml")


@pytest.mark.parametrize("address, named", [("127.0.0.1:1", "cannot reach a Ray cluster at 127.0.0.1:1"),
                                            ("auto", "cannot reach a Ray cluster at 'auto'"),
                                            ("nowhere", "expected auto, HOST:PORT")])
def test_eval_with_no_ray_cluster_says_so_at_once_and_makes_no_folder(address, named, rooms, tmp_path, capsys,
                                                                      monkeypatch):
    pytest.importorskip("ray")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    _refused(eval_cli.main, ["--maps", str(rooms), "--preset", "map3", "--agents", "msp", "--backend", "ray",
                             "--address", address, "--out", str(tmp_path / "res")], named, capsys, tmp_path,
             within_s=20)


def test_eval_notes_a_map_given_twice_and_a_corrupt_png_is_one_line(tmp_path, capfd):
    capsys = capfd  # the C library's own lines go to file descriptor 2: capture at that level
    folder = tmp_path / "maps"
    folder.mkdir()
    write_png(folder / "a.png", rooms_map())
    write_png(folder / "b.png", rooms_map())  # a copy under another name
    args = eval_cli.build_parser().parse_args(["--maps", str(folder), "--preset", "map3", "--agents", "msp",
                                               "--seeds", "1"])
    tasks, _, _ = eval_cli.build_tasks(args)
    assert len(tasks) == 1 and "b.png has the same contents as" in capsys.readouterr().out
    good = (folder / "a.png").read_bytes()
    broken = bytearray(good)
    broken[len(broken) // 2] ^= 0xFF  # a CRC error: libpng prints its own line unless silenced
    (tmp_path / "broken.png").write_bytes(bytes(broken))
    _refused(eval_cli.main, ["--maps", str(tmp_path / "broken.png"), "--out", str(tmp_path / "res")],
             "not a readable image", capsys, tmp_path)


@pytest.mark.slow  # two whole sweeps, with their summary and figure
def test_a_sweep_in_this_process_says_so_and_an_edited_map_keeps_its_earlier_image(tmp_path, capsys):
    path = tmp_path / "rooms.png"
    write_png(path, rooms_map())
    out = tmp_path / "res"
    argv = ["--maps", str(path), "--preset", "map3", "--agents", "msp", "--seeds", "1", "--jobs", "0",
            "--out", str(out)]
    assert eval_cli.main(argv) == 0
    assert "1 to do, in this process (--jobs 0)" in capsys.readouterr().out
    edited = rooms_map()
    edited[60:70, 30:40] = 0  # the same file name, other contents
    write_png(path, edited)
    assert eval_cli.main(argv) == 0
    images = sorted(p.name for p in (out / "maps").glob("*.png"))
    assert len(images) == 2 and "rooms_msp.png" in images and any(n.startswith("rooms@") for n in images)


@pytest.mark.parametrize("kwargs, named", [
    ({"planner": "x"}, "unknown planner 'x'"),
    ({"completion_check": "yes"}, "completion_check must be True or False"),
    ({"end_on_empty": "no"}, "end_on_empty must be True or False"),  # bool("no") would be True
    ({"critic_truth": "no"}, "critic_truth must be True or False"),
    ({"follow_replan": "no"}, "follow_replan must be True or False"),
    ({"map": 5}, "map must be a built-in name"),
    ({"robot": "x"}, "robot must be a dict"),
    ({"plan_on": "dreams"}, "unknown plan_on"),
])
def test_gym_make_names_a_bad_keyword_before_any_episode(kwargs, named):
    with pytest.raises(ValueError, match=named):
        gym.make("MarsExplore-v0", **{"map": rooms_map(), "preset": "map3", **kwargs})


def test_a_route_agent_refuses_a_count_below_one():
    with pytest.raises(ValueError, match="n_ants must be an integer >= 1"):
        agents.make("aco", n_ants=0)


@pytest.mark.parametrize("module, argv, named", [
    ("mars_gym.evaluation.decision_cost", ["--map", "/no/map.png"], "no such file"),
    ("mars_gym.evaluation.decision_cost", ["--decisions", "-3"], "--decisions must be >= 1"),
    ("mars_gym.evaluation.decision_cost", ["--agents", "ppo", "--model", "/no/model.zip"], "no model file"),
])
def test_the_decision_cost_command_checks_first(module, argv, named, tmp_path, capsys):
    import importlib

    _refused(importlib.import_module(module).main, argv, named, capsys, tmp_path)


@pytest.mark.parametrize("module, argv, named", [
    ("mars_gym.mapgen", ["--out", "{file}/g"], "is a file, not a folder"),
    ("mars_gym.simulator_speed", ["--presets", "map9"], "unknown ['map9']"),
    ("mars_gym.simulator_speed", ["--poses", "0"], "--poses and --decisions must be >= 1"),
])
def test_the_map_and_speed_commands_check_first(module, argv, named, a_file, capsys):
    import importlib

    argv = [a.replace("{file}", str(a_file)) for a in argv]
    with pytest.raises(SystemExit) as stop:  # argparse's error: exit 2 and one line naming the option
        importlib.import_module(module).main(argv)
    assert stop.value.code == 2 and named in capsys.readouterr().err
