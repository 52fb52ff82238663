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


def test_every_v2_feature_is_its_definition_to_the_bit():
    """The fused kernel (``_slot_rows``) against each feature's definition, in numpy, over the
    states of an episode: the same float32 values, not merely close ones."""
    import math

    from mars_gym import observation as v2
    from mars_gym.envs import MarsExploreEnv
    from mars_gym.markers import cluster_labels

    env = MarsExploreEnv(map=rooms_map(), preset="map3", observation="v2", max_markers=8, action_type="slot")
    obs, _ = env.reset(seed=4)
    rng = np.random.default_rng(0)
    col = {name: i for i, name in enumerate(V2_FEATURES)}
    checked = with_previous = 0
    for _ in range(60):
        ex = env.unwrapped.explorer
        view, ids = ex.markers(), env.unwrapped.slot_ids()
        order = np.array([int(np.flatnonzero(view.ids == i)[0]) for i in ids], dtype=np.int64)
        n, cfg = order.size, ex.config
        want = np.zeros((8, len(V2_FEATURES)))
        if n:
            xs, ys, b = view.x[order], view.y[order], view.bearing[order]
            range_poses = cfg.max_range / cfg.speed_px
            want[:n, col["presence"]] = 1.0
            want[:n, col["drive"]] = view.distance[order] / cfg.max_range / v2.DRIVE_RANGES
            want[:n, col["turn"]] = view.turn_poses[order] / range_poses
            want[:n, col["cos_bearing"]], want[:n, col["sin_bearing"]] = np.cos(b), np.sin(b)
            want[:n, col["free_access"]] = view.free_access_of(order)
            h, w = ex.grid.shape
            want[:n, col["unknown_near"]] = v2._unknown_near(ex.unknown_blocks, ex.block_size, h, w, xs, ys,
                                                          v2.UNKNOWN_BLOCKS)
            want[:n, col["markers_near"]] = v2._near_counts(xs, ys, view.x, view.y, cfg.max_range) / v2.NEAR_SCALE
            labels = cluster_labels(view.x, view.y, v2.CLUSTER_LINK_GAMMAS * cfg.gamma_px)
            want[:n, col["cluster_size"]] = np.bincount(labels, minlength=len(view))[labels[order]] / v2.CLUSTER_SCALE
            want[:n, col["age"]] = view.age[order] / range_poses / v2.AGE_RANGES
            previous = ex.previous_target_xy
            if previous is None:
                want[:n, col["angle_to_previous"]] = -1.0
            else:
                x, y = ex.position
                diff = np.arctan2(ys - y, xs - x) - math.atan2(previous[1] - y, previous[0] - x)
                want[:n, col["angle_to_previous"]] = np.abs(np.arctan2(np.sin(diff), np.cos(diff))) / math.pi
                with_previous += 1
            checked += n
        np.testing.assert_array_equal(obs["markers"], np.clip(want.ravel(), -1.0, 1.0).astype(np.float32))
        obs, _, term, trunc, _ = env.step(int(rng.choice(np.flatnonzero(env.action_masks()))))
        if term or trunc:
            break
    assert checked > 100 and with_previous > 10
