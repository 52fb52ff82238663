"""The replay's back end (mars_gym.pose_graph, docs/replay.md): SE(2) algebra, the graph's
optimisation with a false closure in it, and the submap search."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mars_gym import mapgen
from mars_gym.config import preset
from mars_gym.explorer import Explorer
from mars_gym.fusion import FusedMap
from mars_gym.odometry import pose_preset
from mars_gym.pose_graph import (
    LoopClosureConfig,
    _bnb_search,
    _optimise,
    _points,
    _score,
    _Submap,
    compose,
    keyframes,
    matcher_fit,
    relative,
)
from mars_gym.world import World


def test_compose_and_relative_undo_each_other():
    rng = np.random.default_rng(0)
    a = rng.uniform([-50, -50, -3], [50, 50, 3], (20, 3))
    b = rng.uniform([-50, -50, -3], [50, 50, 3], (20, 3))
    back = compose(a, relative(a, b))
    np.testing.assert_allclose(back[:, :2], b[:, :2], atol=1e-9)
    np.testing.assert_allclose(np.cos(back[:, 2] - b[:, 2]), 1.0, atol=1e-12)


@pytest.mark.parametrize("settings, message", [
    ({"window_px": -1.0}, r"window_px must be a number > 0, got -1\.0"),
    ({"submap_nodes": 2.5}, r"submap_nodes must be an integer >= 1"),
    ({"ambiguity": 1.5}, r"ambiguity is a share of the best score, at most 1"),
])
def test_bad_loop_closure_settings_are_named(settings, message):
    with pytest.raises(ValueError, match=message):
        LoopClosureConfig(**settings)


def test_keyframes_follow_distance_and_turn():
    poses = np.zeros((30, 3))
    poses[:10, 0] = np.arange(10) * 3.0  # 3 px a scan: a keyframe every 4th scan (12 px >= 10)
    poses[10:, 0] = 27.0
    poses[10:, 2] = np.arange(1, 21) * math.radians(8)  # then turning on the spot: every third scan (24 deg)
    keys = keyframes(poses, 10.0, math.radians(20))
    assert list(keys[:3]) == [0, 4, 8]
    assert all(np.diff(keys[3:]) == 3)


def _ring(n=120, radius=80.0):
    t = np.linspace(0, 2 * math.pi, n, endpoint=False)
    return np.stack([radius * np.cos(t), radius * np.sin(t), t + math.pi / 2], -1)


def _drifted(truth, bias_rad):
    """The ring integrated from its relative poses with a heading bias on each: a drift."""
    z = relative(truth[:-1], truth[1:])
    z[:, 2] += bias_rad
    out = [truth[0]]
    for d in z:
        out.append(compose(out[-1], d))
    return np.array(out), z


def _graph(truth, front, z, closures):
    n = truth.shape[0]
    ei, ej, zz = list(range(n - 1)), list(range(1, n)), list(z)
    info = [np.diag([100.0, 100.0, 1e5])] * (n - 1)
    for a, b, meas in closures:
        ei.append(a)
        ej.append(b)
        zz.append(meas)
        info.append(np.diag([400.0, 400.0, 1e6]))
    robust = np.arange(len(ei)) >= n - 1
    return _optimise(front, np.array(ei), np.array(ej), np.array(zz), np.array(info), robust, LoopClosureConfig())


def test_closures_pull_a_drifted_ring_back_and_a_false_one_weighs_little():
    truth = _ring()
    front, z = _drifted(truth, math.radians(0.05))
    before = np.hypot(*(front[:, :2] - truth[:, :2]).T)
    assert before[-10:].min() > 4.0  # the ring's end drifted several pixels
    closures = [(i, 110 + i, relative(truth[i], truth[110 + i])) for i in range(10)]
    fixed = _graph(truth, front, z, closures)
    after = np.hypot(*(fixed[:, :2] - truth[:, :2]).T)
    assert after.max() < 0.25 * before.max()
    assert after[-10:].max() < 0.5
    # one closure 30 px off among them: the Cauchy loss lets it pull little
    wrong = relative(truth[5], truth[115]) + np.array([30.0, 0.0, 0.0])
    with_false = _graph(truth, front, z, closures + [(5, 115, wrong)])
    assert np.hypot(*(with_false[:, :2] - fixed[:, :2]).T).max() < 0.5


def test_a_submap_finds_a_scan_moved_off_its_pose():
    # a cave: in an office's corridors a search this wide is ambiguous (it scores as well a few
    # pixels along the corridor), and the submap declines
    world = World.from_image(mapgen.generate("cave", 200, 300, seed=3, style="map3"), name="cave3")
    ex = Explorer(world, dataclasses.replace(preset("map3"), max_range=60.0))
    ex.reset(np.random.default_rng(0))
    poses, readings, returned = [], [], []
    for _ in range(200):  # the first 1,000 poses of a run: its spin on the spot and some driving
        ex.advance(5)
        poses.append(ex.pose)
        readings.append(ex.readings.copy())
        returned.append(ex.readings < ex.config.max_range)
    poses, readings, returned = np.array(poses), np.array(readings), np.array(returned)
    rel = ex.rel_angles
    max_range = ex.config.max_range
    sub = _Submap(poses, readings, returned, rel, np.zeros((len(poses), 2)), 40.0,
                  lambda shape: FusedMap(shape, rel.shape[0], False, max_range, True, False, 0.05, 0.0))
    i = 100
    px, py = _points(readings[i], returned[i], rel, max_range)
    guess = poses[i] + np.array([9.0, -6.0, math.radians(2.5)])
    cfg = LoopClosureConfig()
    score, found, cov = sub.match(px, py, readings[i], returned[i], rel, guess, cfg,
                                  matcher_fit(rel, pose_preset("matched"), 0.05, 0.0))
    assert score > 0.9
    # the search lands within its lattice's reach, the scan matcher's fit on the submap's G on the pose
    assert math.hypot(found[0] - poses[i, 0], found[1] - poses[i, 1]) < 0.05
    assert abs(found[2] - poses[i, 2]) < math.radians(0.02)
    assert 0 < cov[0, 0] < 0.01  # the fit's covariance: a scan of a hundred returns pins it


def test_branch_and_bound_finds_what_an_exhaustive_search_finds():
    # a field whose walls reach the submap's edge, so that some blocks' corners lie outside it
    world = World.from_image(mapgen.generate("office", 120, 130, seed=5, style="map3"), name="office5")
    ex = Explorer(world, dataclasses.replace(preset("map3"), max_range=60.0))
    ex.reset(np.random.default_rng(1))
    ex.advance(40)
    rel, max_range = ex.rel_angles, ex.config.max_range
    returned = ex.readings < max_range
    sub = _Submap(np.array(ex.pose)[None], ex.readings[None], returned[None], rel, np.zeros((1, 2)), 4.0,
                  lambda shape: FusedMap(shape, rel.shape[0], False, max_range, True, False, 0.05, 0.0))
    px, py = _points(ex.readings, returned, rel, max_range)
    cfg = LoopClosureConfig()
    half, step = 20.0, math.radians(0.5)
    nth = int(round(cfg.window_rad / step))
    rng = np.random.default_rng(2)
    for _ in range(5):
        x0, y0, th0 = np.array(ex.pose) + rng.uniform([-12, -12, -0.05], [12, 12, 0.05])
        lattice = [(_score(sub.field, sub.ox, sub.oy, px, py, x0 - half + i, y0 - half + j, math.cos(th), math.sin(th)),
                    x0 - half + i, y0 - half + j)
                   for th in th0 + np.arange(-nth, nth + 1) * step for j in range(41) for i in range(41)]
        best, bx, by, _ = _bnb_search(sub.field, sub.bounds, sub.ox, sub.oy, px, py, x0, y0, th0, half, cfg.window_rad,
                                      step, -1.0, False, 0.0, 0.0, 0.0)
        assert best == pytest.approx(max(v for v, _, _ in lattice), abs=1e-12)
        # the best pose 3 px or more from the first, and whether one above a floor exists at all
        second = max(v for v, x, y in lattice if math.hypot(x - bx, y - by) >= 3.0)
        other = _bnb_search(sub.field, sub.bounds, sub.ox, sub.oy, px, py, x0, y0, th0, half, cfg.window_rad, step,
                            -1.0, False, bx, by, 3.0)[0]
        assert other == pytest.approx(second, abs=1e-12)
        assert _bnb_search(sub.field, sub.bounds, sub.ox, sub.oy, px, py, x0, y0, th0, half, cfg.window_rad, step,
                           second - 1e-9, True, bx, by, 3.0)[0] > second - 1e-9
        assert _bnb_search(sub.field, sub.bounds, sub.ox, sub.oy, px, py, x0, y0, th0, half, cfg.window_rad, step,
                           second, True, bx, by, 3.0)[0] == second
