"""A wheel built from the repository works on its own: maps, model and defaults come with it."""

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

CHECK = """
import mars_gym, agents, gymnasium as gym
from mars_gym.training.config import DEFAULT_CONFIG
assert mars_gym.__file__.startswith({where!r}), mars_gym.__file__
env = gym.make("MarsExplore-v0")
obs, info = env.reset(seed=0)
assert env.unwrapped.config.name == "map1" and info["map"] == "map1"
assert mars_gym.builtin_map_names() == ["map1", "map2", "map3"]
ppo = agents.make("ppo")
assert str(ppo.model_path).startswith({where!r}) and ppo.env_options["max_markers"] == 32
ppo_env = ppo.make_env(map="map2")
obs, info = ppo_env.reset(seed=0)
ppo.reset(ppo_env, obs, info, seed=0)
assert ppo_env.action_masks()[ppo.act(ppo_env, obs, info)]
assert DEFAULT_CONFIG.is_file() and str(DEFAULT_CONFIG).startswith({where!r})
print("ok")
"""


@pytest.mark.slow  # builds a wheel
def test_a_wheel_ships_the_maps_the_model_and_the_training_defaults(tmp_path):
    # built from a copy, so that setuptools' build folder does not land in the repository
    source = tmp_path / "source"
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(".venv", ".git", "results", "runs", "build",
                                                                   "*.egg-info", "__pycache__", ".pytest_cache"))
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", str(source), "--no-deps", "--no-build-isolation",
                            "-q", "-w", str(tmp_path / "dist")], capture_output=True, text=True, timeout=300)
    assert built.returncode == 0, built.stderr[-2000:]
    wheel = next((tmp_path / "dist").glob("mars_gym-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    for data in ("mars_gym/maps/map1.png", "mars_gym/maps/map3.png", "agents/models/ppo_selector.zip",
                 "agents/models/ppo_selector.json", "mars_gym/training/ppo.yaml", "mars_gym/py.typed"):
        assert data in names
    entry_points = zipfile.ZipFile(wheel).read(next(n for n in names if n.endswith("entry_points.txt"))).decode()
    for script in ("mars-gym =", "mars-gym-eval =", "mars-gym-train ="):
        assert script in entry_points
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    # from a folder outside the repository, with the wheel's packages first on the path
    run = subprocess.run([sys.executable, "-c", CHECK.format(where=str(site))], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300, env={"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"})
    assert run.returncode == 0 and run.stdout.strip().endswith("ok"), run.stderr[-3000:]
