"""python -m mars_gym run: headless run, video, trajectory log, ROS export, --show without display."""

import os
import subprocess
import sys

import numpy as np
import pytest

from mars_gym import World
from mars_gym.__main__ import main
from mars_gym.render import write_png
from mars_gym.ros import read_ros_map, write_ros_map
from mars_gym.trajectory import load_log

from .conftest import rooms_map


@pytest.fixture
def map_file(tmp_path):
    return write_png(tmp_path / "rooms.png", rooms_map())


@pytest.mark.slow  # records a video and a log of a whole episode
def test_cli_writes_every_file_and_the_log_round_trips(tmp_path, map_file, capsys):
    out = tmp_path / "out"
    args = ["run", "--map", str(map_file), "--preset", "map3", "--agent", "msp", "--seed", "1", "--out", str(out),
            "--video", str(tmp_path / "run.gif"), "--every", "500", "--log", str(tmp_path / "log.parquet"),
            "--ros-map", str(tmp_path / "ros" / "built")]
    assert main(args) == 0
    text = capsys.readouterr().out
    poses = int(next(line.split()[-1] for line in text.splitlines() if line.strip().startswith("poses")))
    assert (out / "rooms_msp_seed1.png").is_file()
    assert (tmp_path / "run.gif").stat().st_size > 0
    log = load_log(tmp_path / "log.parquet")
    assert len(log) == poses and log["pose"].tolist() == list(range(1, poses + 1))
    assert {"time_s", "x", "y", "theta", "target", "markers_alive", "coverage", "beam_000", "beam_180"} <= set(log)
    assert log["coverage"].is_monotonic_increasing and log["coverage"].iloc[-1] >= 99.0
    # CSV round trip of the same record
    assert main(args[:-6] + ["--log", str(tmp_path / "log.csv")]) == 0
    csv = load_log(tmp_path / "log.csv")
    np.testing.assert_allclose(csv[["x", "y", "theta"]].to_numpy(), log[["x", "y", "theta"]].to_numpy(), rtol=1e-9)
    assert World.from_file(tmp_path / "ros" / "built.yaml").shape == (120, 160)


def test_ros_export_loads_back_equal_to_g(tmp_path):
    rng = np.random.default_rng(0)
    grid = rng.choice(np.array([0, 150, 255], np.uint8), size=(30, 40))
    pgm, yml = write_ros_map(grid, tmp_path / "g", resolution=0.05)
    assert np.array_equal(read_ros_map(yml), grid)
    world = World.from_file(yml)  # our loader: free where G is free, the rest obstacle
    assert np.array_equal(world.free, grid == 255) and world.resolution == 0.05


def test_show_without_a_display_fails_with_a_clear_message(map_file):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER")}
    out = subprocess.run([sys.executable, "-m", "mars_gym", "run", "--map", str(map_file), "--preset", "map3",
                          "--show"], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 2
    assert "display" in out.stderr and "Traceback" not in out.stderr


def test_bad_cli_input_is_reported(map_file, capsys):
    assert main(["run", "--map", "/no/map.png"]) == 2
    assert main(["run", "--map", str(map_file), "--agent", "nope"]) == 2
    assert main(["run", "--map", str(map_file), "--video", "x.avi"]) == 2
    err = capsys.readouterr().err
    assert "no such file" in err and "unknown agent" in err and ".mp4 or .gif" in err
