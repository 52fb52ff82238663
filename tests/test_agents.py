"""The baselines (agents/): every agent completes a small map; routes; determinism; the registry."""

import cv2
import numpy as np
import pytest

import agents
from agents.frontier import frontier_clusters
from agents.routes import aco_order, nearest_neighbour_order, path_length, two_opt, zigzag_order
from mars_gym.envs import MarsExploreEnv
from mars_gym.envs.action import GOAL_DONE
from mars_gym.raster import paint_disk_at

from .conftest import rooms_map

NON_LEARNED = [n for n in agents.names() if n != "ppo"]


def run(name, seed=0, grid=None, **params):
    agent = agents.make(name, seed=seed, **params)
    env = MarsExploreEnv(map=rooms_map() if grid is None else grid, preset="map3", **agent.env_options)
    return agents.run_episode(agent, env, seed=seed)


@pytest.mark.parametrize("name", NON_LEARNED)
def test_every_agent_completes_a_small_map(name):
    r = run(name)
    assert r["terminated"] and not r["truncated"]
    floor = 99.0 if name != "random" else 98.0
    assert r["completeness"] >= floor, r
    assert r["tt_s"] == pytest.approx(r["pt_s"] + r["nt_s"])
    assert (r["pt_s"] > 0) == (name in ("zigzag", "aco"))


@pytest.mark.parametrize("name", ["mst", "random", "frontier-cost", "aco"])
def test_agents_are_deterministic_per_seed(name):
    a, b = run(name, seed=3), run(name, seed=3)
    keys = ("poses", "completeness", "path_px", "markers_created", "decisions")
    assert [a[k] for k in keys] == [b[k] for k in keys]


def test_zigzag_visits_rows_alternately():
    pts = np.array([[5, 5], [25, 5], [15, 5], [5, 25], [25, 25], [15, 25], [15, 45]], float)
    order = zigzag_order(pts, spacing=20.0)
    assert pts[order].tolist() == [[5, 5], [15, 5], [25, 5], [25, 25], [15, 25], [5, 25], [15, 45]]


def test_aco_beats_zigzag_and_is_no_longer_than_nearest_neighbour_two_opt():
    rng = np.random.default_rng(0)
    nodes = rng.random((61, 2)) * 100  # node 0 is the start
    dist = np.hypot(nodes[:, None, 0] - nodes[None, :, 0], nodes[:, None, 1] - nodes[None, :, 1])
    pts = nodes[1:]
    zig = path_length(zigzag_order(pts, spacing=10.0), dist)
    nn2 = path_length(two_opt(nearest_neighbour_order(dist), dist), dist)
    aco = path_length(aco_order(dist, np.random.default_rng(1), iterations=30), dist)
    assert aco < zig
    assert aco <= nn2 + 1e-9


def test_frontier_ends_cleanly_with_an_unreachable_pocket():
    g = rooms_map()
    g[70:100, 110:140] = 0
    g[75:95, 115:135] = 255  # a closed free pocket: never reachable
    r = run("frontier", grid=g)
    assert r["terminated"] and not r["truncated"] and r["completeness"] >= 99.0


def _boxed_in_env(sensor_ideal: bool, pose_exact: bool = True, movers_static: bool = True, cut_x: int = 40):
    """A fake env (the views the frontier agent reads): a known room cut in two by a line of
    (ghost) occupied cells, the robot in the small part, unknown space beyond the large one."""
    from types import SimpleNamespace

    from mars_gym.config import preset
    from mars_gym.knowledge import FREE, OCCUPIED, UNKNOWN

    grid = np.full((40, 120), FREE, np.uint8)
    grid[[0, -1], :] = OCCUPIED
    grid[:, 0] = OCCUPIED
    grid[:, cut_x] = OCCUPIED  # the ghosts that closed the way back
    grid[:, 100:] = UNKNOWN  # the frontier, at x = 99, out of reach
    occupied = (grid == OCCUPIED).astype(np.uint8)
    d = cv2.distanceTransform(1 - occupied, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    d2 = np.rint(d * d).astype(np.int32)
    base = SimpleNamespace(knowledge_view=lambda: grid, obstacle_distance_view=lambda: d2,
                           robot_pose=lambda: (8.5, 20.5, 0.0), config=preset("map3"),
                           sensor=SimpleNamespace(ideal=sensor_ideal), pose=SimpleNamespace(exact=pose_exact),
                           movers=SimpleNamespace(static=movers_static))
    return SimpleNamespace(unwrapped=base)


def test_frontier_recovers_when_ghost_cells_close_the_map_round_it_and_only_then():
    # the Intel lab under the UTM-30LX: the frontier agent ended at 8.7 % when noise closed its room
    agent = agents.make("frontier", seed=0)
    env = _boxed_in_env(sensor_ideal=False)
    agent.reset(env, None, {})
    n = agent.recoveries
    goals = [agent.act(env, None, {}) for _ in range(n + 1)]
    for goal in goals[:n]:
        assert not np.array_equal(goal, GOAL_DONE)
        assert goal[0] < 40  # inside the robot's part, towards the line that cut it off
        assert np.hypot(goal[0] - 8.5, goal[1] - 20.5) > 12.0  # beyond the reach radius: not reached at once
    assert goals[0][0] == pytest.approx(36.5)  # the nearest such cell to the cut (clearance 3 > 2 + 1)
    assert len({tuple(g) for g in goals[:n]}) == n  # each from another spot
    assert np.array_equal(goals[n], GOAL_DONE) and agent.recovered == n == 5  # a bounded number in a row
    # the paper's world (exact sensing, no mover) keeps the agent as it was; so does recoveries=0
    for env, params in ((_boxed_in_env(sensor_ideal=True), {}), (_boxed_in_env(sensor_ideal=False), {"recoveries": 0})):
        agent = agents.make("frontier", seed=0, **params)
        agent.reset(env, None, {})
        assert np.array_equal(agent.act(env, None, {}), GOAL_DONE)
    # a drifting pose is a map that may be wrong too; people walking with an exact sensor are not
    for env, recovers in ((_boxed_in_env(sensor_ideal=True, pose_exact=False), True),
                          (_boxed_in_env(sensor_ideal=True, movers_static=False), False)):
        agent = agents.make("frontier", seed=0)
        agent.reset(env, None, {})
        assert np.array_equal(agent.act(env, None, {}), GOAL_DONE) != recovers
    with pytest.raises(ValueError, match="recoveries must be an integer >= 0, got -1"):
        agents.make("frontier", recoveries=-1)


def test_frontier_does_not_recover_where_the_robot_reaches_most_of_the_map():
    # frontiers beyond reach in a map that is whole round the robot: a finished map, not a trap
    env = _boxed_in_env(sensor_ideal=False, cut_x=80)  # the robot's part is the larger one
    agent = agents.make("frontier", seed=0)
    agent.reset(env, None, {})
    assert np.array_equal(agent.act(env, None, {}), GOAL_DONE)


def test_registry_builds_every_name_and_rejects_unknown_ones():
    for name in NON_LEARNED:
        assert agents.make(name, seed=0).name == name
    with pytest.raises(ValueError, match=r"unknown agent 'astar-magic'.*msp"):
        agents.make("astar-magic")
    with pytest.raises(ValueError, match=r"never reads \[.temperature.\]"):
        agents.make("msp", temperature=3)
    with pytest.raises(ValueError, match="rho must be"):
        agents.make("mst", rho=0)


def _clusters_by_cv2(grid, min_size):
    """The reference: frontier mask by dilation, 8-connected labels by OpenCV, as sets of cells."""
    import cv2

    from mars_gym.knowledge import FREE, UNKNOWN

    cross = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8)
    frontier = ((grid == FREE) & (cv2.dilate((grid == UNKNOWN).astype(np.uint8), cross) > 0)).astype(np.uint8)
    n, labels = cv2.connectedComponents(frontier, connectivity=8)
    out = set()
    for label in range(1, n):
        cells = np.argwhere(labels == label)
        if len(cells) >= min_size:
            out.add(frozenset(map(tuple, cells.tolist())))
    return out


def test_frontier_clusters_match_opencv_labels_in_raster_order():
    rng = np.random.default_rng(0)
    for _ in range(40):
        h, w = rng.integers(5, 60, 2)
        grid = rng.choice(np.array([0, 150, 255], np.uint8), size=(h, w), p=rng.dirichlet([1, 1, 1]))
        min_size = int(rng.integers(1, 5))
        clusters = frontier_clusters(grid, min_size)
        assert {frozenset(map(tuple, c.tolist())) for c in clusters} == _clusters_by_cv2(grid, min_size)
        firsts = [tuple(c[0]) for c in clusters]  # each cluster's first cell, (y, x)
        assert firsts == sorted(firsts)
        assert all((np.diff(c[:, 0] * w + c[:, 1]) > 0).all() for c in clusters)


def test_frontier_blacklist_raster_marks_the_cells_near_a_tried_goal():
    mask = np.zeros((30, 40), np.uint8)
    paint_disk_at(mask, 12.3, 17.8, 6.5**2, 1)
    ys, xs = np.mgrid[:30, :40]
    expected = (xs + 0.5 - 12.3) ** 2 + (ys + 0.5 - 17.8) ** 2 < 6.5**2
    assert np.array_equal(mask.astype(bool), expected)
