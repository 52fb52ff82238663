"""Map loading (design §1): PNG variants, ROS map_server YAML, reachable and observable space."""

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
    g[18:21, 40:75] = 255  # a slit 3 px wide out of it, bent so that no beam runs along it
    g[18:30, 72:75] = 255
    w = World.from_image(g)
    obs = observable_mask(w, radius=2.0, max_range=30.0, x=20.5, y=20.5)
    reach = w.reachable_from(20.5, 20.5)
    assert obs[10, 10] and obs[19, 45]  # in the room; the slit's mouth is seen from the room
    assert reach[28, 73] and not obs[28, 73]  # the bent end of the slit: reachable, never seen
    assert obs.sum() < reach.sum()
    # cached per map and preset
    assert observable_mask(w, 2.0, 30.0, 20.5, 20.5) is obs


def fan_map() -> np.ndarray:
    """A room beside a block of obstacle cut by a fan of 1 px free streaks, as a mapping robot's
    laser leaves them on SLAM maps, and by one slit 3 px wide."""
    g = np.zeros((120, 200), np.uint8)
    g[10:110, 10:120] = 255
    for deg in range(-30, 31, 6):
        t = np.radians(deg)
        cv2.line(g, (119, 60), (int(119 + 70 * np.cos(t)), int(60 + 70 * np.sin(t))), 255, 1, lineType=4)
    g[20:23, 119:160] = 255
    return g


def test_a_laser_fan_is_not_observable_space_for_any_agent():
    import agents
    from mars_gym.envs import MarsExploreEnv

    w = World.from_image(fan_map(), name="fan")
    fan = w.thin_free
    assert fan[60, 135:185].all() and fan.sum() > 500  # the streaks, and nothing else:
    assert not fan[10:110, 10:119].any() and not fan[20:23, 121:160].any()  # not the room, not the slit
    assert World.from_file("map1").thin_free.sum() == 0  # drawn maps have none
    reach = w.reachable_from(60.5, 60.5)
    obs = observable_mask(w, radius=4.0, max_range=70.0, x=60.5, y=60.5)
    assert reach[fan].all() and not obs[fan].any()  # reachable by a flood, but not counted
    assert obs[21, 121:160].all()  # the slit is: a robot lined up with it sees it
    # the streaks are seen only from the few poses lined up with them: counted, they would hold
    # every agent below 100 % with nothing left to explore; left out, msp completes the map
    agent = agents.make("msp", seed=0)
    env = MarsExploreEnv(map=w, preset="map2", **agent.env_options)
    m = agents.run_episode(agent, env, seed=0)
    known = env.unwrapped.knowledge_view() == 255
    assert m["terminated"] and m["completeness"] == 100.0
    with_fan = obs | fan
    assert 100.0 * (known & with_fan).sum() / with_fan.sum() < 99.0
