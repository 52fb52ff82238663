"""The baselines (agents/): every agent completes a small map; routes; determinism; the registry."""

import numpy as np
import pytest

import agents
from agents.frontier import frontier_clusters
from agents.routes import aco_order, nearest_neighbour_order, path_length, two_opt, zigzag_order
from mars_gym.envs import MarsExploreEnv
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
