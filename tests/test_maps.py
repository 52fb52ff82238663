"""Maps (the maps issue): the generator, the built-in maps and full MSP runs on real maps."""

import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from mars_gym import Explorer, World, preset
from mars_gym.mapgen import ALL_FAMILIES, FAMILIES, PLAN_FAMILIES, MapSampler, generate, validate
from mars_gym.selection import select


def _external_maps() -> Path | None:
    """The external test maps, which the repository does not hold: the folder that
    $MARS_GYM_EXTERNAL_MAPS names (maps/README.md), else none and their tests skip."""
    folder = os.environ.get("MARS_GYM_EXTERNAL_MAPS")
    return Path(folder) if folder and Path(folder).is_dir() else None


EXTERNAL = _external_maps()
ROBOT_RADIUS = {"map1": 6, "map2": 4, "map3": 2}


@pytest.mark.parametrize("family", ALL_FAMILIES)
def test_generator_is_deterministic_per_seed(family):
    a = generate(family, 300, 400, seed=4)
    b = generate(family, 300, 400, seed=4)
    c = generate(family, 300, 400, seed=5)
    assert a.dtype == np.uint8 and set(np.unique(a)) <= {0, 255}
    assert np.array_equal(a, b) and not np.array_equal(a, c)


@pytest.mark.parametrize("family", ALL_FAMILIES)
@pytest.mark.parametrize("style", ["map2", "map3"])
def test_generated_maps_are_one_region_the_robot_can_drive(family, style):
    # a floor plan's outside is solid: less of its map is free, never all of it
    low, high = (0.3, 0.97) if family in FAMILIES else (0.15, 0.9)
    for seed in range(8):
        size = (300, 400) if style == "map3" else (600, 800)
        grid = generate(family, *size, seed=seed, style=style)
        v = validate(grid, ROBOT_RADIUS[style])
        assert v["components"] == 1 and v["largest_share"] == 1.0, (family, seed, v)
        assert v["drivable_share"] >= 0.97, (family, seed, v)
        assert low <= v["free_share"] <= high, (family, seed, v)


def test_the_default_families_are_the_maps_they_were_before_the_floor_plans():
    # PLAN_FAMILIES came after every trained model and test set: they draw other numbers, and
    # the four families make the same maps, so that a config naming no family is as before
    import hashlib

    before = {"bsp": "07448de2bd968e9a", "office": "0305a29994bbf773", "warehouse": "45bb1e87bb62b1ad",
              "cave": "3ac2434267e70837"}
    assert {f: hashlib.sha1(generate(f, 200, 300, seed=7).tobytes()).hexdigest()[:16] for f in FAMILIES} == before
    assert MapSampler().families == FAMILIES and set(PLAN_FAMILIES).isdisjoint(FAMILIES)


def test_a_dungeon_is_rooms_in_rock_and_a_house_has_no_free_border():
    for seed in range(4):
        b = 6  # the map2 style's wall
        dungeon = generate("dungeon", 400, 600, seed=seed, style="map2") >= 128
        # rock holds most of the map, round every room and corridor
        assert dungeon.mean() < 0.6 and not (dungeon[:b].any() or dungeon[-b:].any() or dungeon[:, :b].any()
                                             or dungeon[:, -b:].any())
        house = generate("house", 400, 600, seed=seed, style="map2") >= 128
        assert not house[:b].any() and not house[-b:].any() and not house[:, :b].any() and not house[:, -b:].any()


def test_generator_rejects_bad_arguments():
    with pytest.raises(ValueError, match="unknown map family"):
        generate("maze", 100, 100)
    with pytest.raises(ValueError, match="too small"):
        generate("office", 20, 20)


def test_builtin_maps_match_their_script():
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "maps" / "make_maps.py"
    spec = importlib.util.spec_from_file_location("make_maps", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    for name, (family, style, seed) in module.BUILT_IN.items():
        world = World.from_file(name)
        assert world.shape == (900, 1600)
        assert np.array_equal(world.free, generate(family, 900, 1600, seed=seed, style=style) >= 128), name
        v = validate(world.free.astype(np.uint8) * 255, ROBOT_RADIUS[name])
        assert v["components"] == 1 and v["drivable_share"] >= 0.97


def _msp(path_or_grid, preset, seed=0, max_poses=3_000_000):
    ex = Explorer(path_or_grid, preset)
    ex.reset(np.random.default_rng(seed))
    rng = np.random.default_rng(seed + 1)
    return ex.run(lambda e: select("proximity", e.markers(), rng), max_poses=max_poses)


def _check_complete(m):
    assert m["done"] and m["markers_alive"] == 0, m
    assert m["completeness"] >= 99.0, m
    print(f"poses {m['poses']}, completeness {m['completeness']:.2f} %, abandoned {m['markers_abandoned']}")


@pytest.mark.slow
def test_msp_completes_map1():
    _check_complete(_msp("map1", "map1"))


@pytest.mark.slow
def test_msp_completes_a_downscaled_map3():
    # half the resolution: the robot, its range and mOd halve too (the speed in px does not)
    world = World.from_file("map3")
    small = cv2.resize(world.free.astype(np.uint8) * 255, (800, 450), interpolation=cv2.INTER_AREA)
    grid = np.where(small >= 128, 255, 0).astype(np.uint8)
    _check_complete(_msp(grid, preset("map3", radius=1.0, obstacle_dist=3.0, max_range=12.5)))


@pytest.mark.slow
@pytest.mark.skipif(EXTERNAL is None, reason="no external maps: set $MARS_GYM_EXTERNAL_MAPS")
@pytest.mark.parametrize("name, preset", [
    ("slam_robotis_office.png", "map2"),  # real SLAM, 2.5 cm/px
    ("slam_ucsd_atkinson_6f.png", "map2"),  # real SLAM, 10 cm/px
    ("houseexpo_1605d751.png", "map2"),  # HouseExpo plan, 2.5 cm/px
    ("dungeon_101.png", "map2"),  # DungeonMap
])
def test_msp_completes_external_maps(name, preset):
    _check_complete(_msp(EXTERNAL / name, preset))


@pytest.mark.skipif(EXTERNAL is None, reason="no external maps: set $MARS_GYM_EXTERNAL_MAPS")
def test_every_external_map_loads_and_runs():
    files = sorted(EXTERNAL.glob("*.png"))
    assert len(files) >= 40
    for path in files:
        ex = Explorer(path, "map2")
        ex.reset(np.random.default_rng(0))
        # every plan is larger than the robot's range: the rotation leaves markers to follow
        assert ex.n_markers > 0 and ex.observable.sum() > 0, path.name
        rotation, known = ex.poses, ex.metrics()["completeness"]
        ex.run(lambda e: int(e.markers().ids[0]), max_poses=rotation + 500)
        assert ex.poses > rotation and ex.metrics()["completeness"] > known, path.name


@pytest.mark.slow
@pytest.mark.skipif(EXTERNAL is None, reason="no external maps: set $MARS_GYM_EXTERNAL_MAPS")
@pytest.mark.parametrize("name, agent_name, seed", [
    ("slam_intel_research_lab.png", "ttr", 1),  # wedged where A* plans nothing: ended at 53.3 %
    ("slam_mit_stata_basement.png", "msa", 0),  # spun in place by the cone evasion: ended at 90.0 %
])
def test_mars_with_the_completion_check_finishes_real_slam_maps(name, agent_name, seed):
    import agents
    from mars_gym.envs import MarsExploreEnv

    agent = agents.make(agent_name, seed=seed)
    env = MarsExploreEnv(map=str(EXTERNAL / name), preset="map2", completion_check=True, **agent.env_options)
    m = agents.run_episode(agent, env, seed=seed)
    assert m["terminated"] and not m["truncated"] and m["completeness"] >= 99.0, m
