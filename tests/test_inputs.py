"""Bad or unusual input: a named error before any work, or the right behaviour."""

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from mars_gym.__main__ import main as run_main
from mars_gym.config import preset
from mars_gym.envs import MarsExploreEnv
from mars_gym.world import MapError, World

from .conftest import rooms_map

ROOT = Path(__file__).resolve().parents[1]


def _trinary() -> np.ndarray:
    """map_saver's form: free 254, occupied 0, unknown 205 (the outside of the building)."""
    g = np.full((60, 80), 205, np.uint8)
    g[10:50, 10:70] = 0
    g[12:48, 12:68] = 254
    return g


@pytest.mark.parametrize("suffix", [".png", ".pgm"])
def test_map_server_unknown_grey_is_not_free_without_its_yaml(tmp_path, suffix):
    path = tmp_path / f"map{suffix}"
    cv2.imwrite(str(path), _trinary())
    w = World.from_file(path)
    assert w.free.sum() == 36 * 56 and not w.free[0, 0]
    plain = _trinary()
    plain[0, 0] = 128  # not map_server's form: design §1's >= 128 rule
    assert World.from_image(plain).free[5, 5]


def _yaml(tmp_path, **fields) -> Path:
    cv2.imwrite(str(tmp_path / "m.pgm"), _trinary())
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump({"image": "m.pgm", "resolution": 0.05, "origin": [1.5, -2.0, 0.0], **fields}))
    return path


def test_ros_yaml_fields_are_read_as_map_server_reads_them(tmp_path):
    assert World.from_file(_yaml(tmp_path, negate="no")).free.sum() == 36 * 56
    assert World.from_file(_yaml(tmp_path, negate=False)).meta["origin"] == [1.5, -2.0, 0.0]


@pytest.mark.parametrize("field, value", [("negate", "maybe"), ("free_thresh", "low"), ("origin", "here"),
                                          ("resolution", [1, 2])])
def test_a_bad_ros_yaml_field_is_named_with_its_file(tmp_path, field, value):
    path = _yaml(tmp_path, **{field: value})
    with pytest.raises(MapError, match=rf"m\.yaml.*{field}: .* is not a valid value"):
        World.from_file(path)


def test_numpy_scalars_are_numbers():
    cfg = preset("map2", max_range=np.float32(60.0), n_beams=np.int64(91))
    assert cfg.max_range == 60.0 and type(cfg.max_range) is float and cfg.n_beams == 91
    env = MarsExploreEnv(map=rooms_map(), max_markers=np.int64(8), reward_scale=np.float32(100.0))
    assert env.action_space.n == 8


def test_one_marker_feature_is_one_name():
    env = MarsExploreEnv(map=rooms_map(), marker_features="path_distance", max_markers=4)
    both = MarsExploreEnv(map=rooms_map(), marker_features=("path_distance",), max_markers=4)
    assert env.observation_space == both.observation_space


def test_run_cli_refuses_a_log_it_would_misname_and_keeps_the_map_origin(tmp_path, capsys):
    out = tmp_path / "out"
    assert run_main(["run", "--map", "map1", "--log", str(tmp_path / "x.json"), "--out", str(out)]) == 2
    assert "written as .parquet or .csv" in capsys.readouterr().err and not out.exists()
    ros = tmp_path / "g"
    assert run_main(["run", "--map", str(_yaml(tmp_path)), "--preset", "map3", "--out", str(out),
                     "--ros-map", str(ros)]) == 0
    meta = yaml.safe_load((tmp_path / "g.yaml").read_text())
    assert meta["origin"] == [1.5, -2.0, 0.0] and meta["resolution"] == 0.05


def test_a_partial_training_config_runs_over_the_defaults_and_a_typo_fails_first(tmp_path):
    from mars_gym.training import config as train
    partial = tmp_path / "partial.yaml"
    partial.write_text("curriculum: [{timesteps: 64, envs: [{}, {size: [150, 200]}]}]\nenv: {max_markers: 8}\n"
                       "ppo: {n_steps: 32}\n")
    cfg = train.load_config(partial)
    assert train.total_timesteps(cfg) == 64 and cfg["env"]["max_markers"] == 8
    # each entry in workers_per_entry (2) workers, in the entries' order
    assert [env["size"] for env in train.stages(cfg)[0][2]] == [[200, 300], [200, 300], [150, 200], [150, 200]]
    assert cfg["ppo"]["n_steps"] == 32 and cfg["ppo"]["batch_size"] == 256
    for text, named in (("curriculum: [{timesteps: 8, envs: [{sise: [1, 2]}]}]", "unknown env key 'sise'"),
                        ("curriculum: [{timesteps: 8, envs: [{}]}, {timesteps: 8, envs: [{}, {}]}]",
                         "every stage needs the same number"),
                        ("validation: {map_seeds: [50, 60]}", "overlap 'env.train_seeds'"),
                        ("curriculum: [{timesteps: 8, envs: [{}], learning_rate: 0}]",
                         r"'curriculum\[0\].learning_rate' must be a number > 0"),
                        ("curriculum: [{timesteps: 8, envs: [{}], lr: 0.1}]", "may have 'learning_rate'"),
                        ("warm_start: {epochs: -1}", "'warm_start.epochs'")):
        bad = tmp_path / "bad.yaml"
        bad.write_text(text + "\n")
        with pytest.raises(ValueError, match=named):
            train.load_config(bad)
    typo = tmp_path / "typo.yaml"
    typo.write_text("env: {max_marker: 8}\n")
    run = tmp_path / "run"
    done = subprocess.run([sys.executable, str(ROOT / "train" / "train.py"), "--config", str(typo), "--run", str(run)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2 and "typo.yaml: unknown key 'env.max_marker'" in done.stderr
    assert not run.exists()
