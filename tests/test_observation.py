"""The observation builders (mars_gym.observation): shapes, ranges, slot order, the empty cases."""

import numpy as np
import pytest

from mars_gym import Explorer
from mars_gym.observation import V2_FEATURES, V2_ROBOT, Slots, make_observation
from mars_gym.selection import TURN_WEIGHT

from .conftest import rooms_map


@pytest.fixture(scope="module")
def explorer():
    ex = Explorer(rooms_map(), "map3")
    ex.reset(np.random.default_rng(3))
    return ex


def test_v2_rows_are_the_k_soonest_reached_markers_in_order(explorer):
    k = 6
    builder = make_observation("v2", k)
    slots = Slots(explorer, builder)
    obs = builder.observe(explorer, 100_000, slots)
    assert builder.space().contains(obs)
    rows = obs["markers"].reshape(k, len(V2_FEATURES))
    view = explorer.markers()
    n = min(k, len(view))
    assert obs["mask"].tolist() == [1.0] * n + [0.0] * (k - n) and np.all(rows[n:] == 0)
    cost = view.time_to_reach(TURN_WEIGHT)
    expected = np.lexsort((view.ids, cost))[:n]  # lowest time to reach, ties by id
    assert slots.ids.tolist() == view.ids[expected].tolist()
    assert np.all(rows[:n, V2_FEATURES.index("presence")] == 1)
    drive = rows[:n, V2_FEATURES.index("drive")]
    assert drive == pytest.approx(np.minimum(1.0, view.distance[expected] / explorer.config.max_range / 8), abs=1e-6)
    cos_b, sin_b = rows[:n, V2_FEATURES.index("cos_bearing")], rows[:n, V2_FEATURES.index("sin_bearing")]
    assert cos_b ** 2 + sin_b ** 2 == pytest.approx(np.ones(n), abs=1e-5)
    assert obs["robot"].shape == (len(V2_ROBOT),) and np.all(np.abs(obs["robot"]) <= 1)


def test_v1_keeps_the_first_build_s_layout(explorer):
    builder = make_observation("v1", 8, ("unknown_around",))
    obs = builder.observe(explorer, 100_000)
    assert builder.space().contains(obs) and obs["markers"].shape == (8 * 8,)


def test_none_holds_one_zero(explorer):
    builder = make_observation("none", 8)
    obs = builder.observe(explorer, 100_000)
    assert builder.space().contains(obs) and list(obs) == ["none"] and obs["none"].tolist() == [0.0]


def test_unknown_names_are_refused():
    with pytest.raises(ValueError, match="unknown observation 'v9'"):
        make_observation("v9", 8)
    with pytest.raises(ValueError, match="unknown marker feature"):
        make_observation("v2", 8, ("colour",))
