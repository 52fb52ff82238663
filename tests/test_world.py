"""Map loading (SPEC §1): PNG variants, ROS map_server YAML, reachable and observable space."""

import cv2
import numpy as np
import pytest

from mars_gym import MapError, World
from mars_gym.world import observable_mask


def _grid():
    g = np.zeros((30, 40), np.uint8)
    g[2:28, 2:38] = 255
    g[10:12, 10:20] = 0
    return g


def test_png_variants_load_to_the_same_grid(tmp_path):
    g = _grid()
    cv2.imwrite(str(tmp_path / "grey.png"), g)
    cv2.imwrite(str(tmp_path / "colour.png"), np.dstack([g, g, g]))
    cv2.imwrite(str(tmp_path / "alpha.png"), np.dstack([g, g, g, np.full_like(g, 255)]))
    cv2.imwrite(str(tmp_path / "deep.png"), g.astype(np.uint16) * 257)
    ref = World.from_file(tmp_path / "grey.png").free
    assert ref.sum() == (g >= 128).sum()
    for name in ("colour", "alpha", "deep"):
        assert np.array_equal(World.from_file(tmp_path / f"{name}.png").free, ref), name


def test_threshold_is_128():
    g = np.array([[0, 127, 128, 255]] * 3, np.uint8)
    assert World.from_image(g).free[0].tolist() == [False, False, True, True]


def _write_yaml(tmp_path, pgm_values, **fields):
    cv2.imwrite(str(tmp_path / "m.pgm"), pgm_values)
    lines = ["image: m.pgm", "resolution: 0.05", "origin: [-1.0, -2.0, 0.0]"]
    lines += [f"{k}: {v}" for k, v in fields.items()]
    (tmp_path / "m.yaml").write_text("\n".join(lines) + "\n")
    return tmp_path / "m.yaml"


def test_ros_yaml_thresholds_and_negate(tmp_path):
    # map_server: p = (255 - v) / 255; free when p < free_thresh; unknown (205) counts as obstacle
    row = np.array([[254, 205, 0, 230]] * 4, np.uint8)
    w = World.from_file(_write_yaml(tmp_path, row, negate=0, occupied_thresh=0.65, free_thresh=0.196))
    assert w.free[0].tolist() == [True, False, False, True]
    assert w.resolution == 0.05 and w.meta["origin"] == [-1.0, -2.0, 0.0]
    w = World.from_file(_write_yaml(tmp_path, row, negate=1, occupied_thresh=0.65, free_thresh=0.196))
    assert w.free[0].tolist() == [False, False, True, False]  # p = v / 255
    with pytest.raises(MapError, match="thresholds"):
        World.from_file(_write_yaml(tmp_path, row, free_thresh=0.9, occupied_thresh=0.5))


def test_ros_yaml_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("resolution: 0.05\n")
    with pytest.raises(MapError, match="'image' entry"):
        World.from_file(bad)
    bad.write_text("image: nowhere.pgm\n")
    with pytest.raises(MapError, match="does not exist"):
        World.from_file(bad)


def test_builtin_names_resolve():
    w = World.from_file("map1")
    assert w.shape == (900, 1600) and w.name == "map1"


def test_observable_space_leaves_out_what_no_robot_can_see():
    g = np.zeros((40, 80), np.uint8)
    g[5:35, 5:40] = 255  # a room
    g[19, 40:75] = 255  # a one-pixel streak out of it, bent so that no beam runs along it
    g[19:30, 74] = 255
    w = World.from_image(g)
    obs = observable_mask(w, radius=2.0, max_range=30.0, x=20.5, y=20.5)
    reach = w.reachable_from(20.5, 20.5)
    assert obs[10, 10] and obs[19, 45]  # in the room; the streak's mouth is seen from the room
    assert reach[28, 74] and not obs[28, 74]  # the bent end of the streak: reachable, never seen
    assert obs.sum() < reach.sum()
    # cached per map and preset
    assert observable_mask(w, 2.0, 30.0, 20.5, 20.5) is obs
