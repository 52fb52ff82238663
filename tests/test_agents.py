"""The baselines (agents/): every agent completes a small map; routes; determinism; the registry."""

import numpy as np
import pytest

import agents
from agents.routes import aco_order, nearest_neighbour_order, path_length, two_opt, zigzag_order
from mars_gym.envs import MarsExploreEnv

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
    with pytest.raises(ValueError, match="bad parameters"):
        agents.make("msp", temperature=3)
    with pytest.raises(ValueError, match="rho must be"):
        agents.make("mst", rho=0)
