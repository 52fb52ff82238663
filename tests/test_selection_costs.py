"""Selection that counts what a pose costs: commitment, ttr, the pruning rule, observation v2."""

import math

import numpy as np
import pytest

import agents
from mars_gym.envs import MarsExploreEnv
from mars_gym.explorer import Explorer
from mars_gym.knowledge import FREE, OCCUPIED, UNKNOWN, new_knowledge
from mars_gym.markers import can_host, remove_unhostable
from mars_gym.observation import CLUSTER_LINK_GAMMAS, DRIVE_RANGES, V2_FEATURES, V2_ROBOT, Slots
from mars_gym.raster import disk_offsets, paint_min
from mars_gym.selection import TURN_WEIGHT, select, select_index

from .conftest import rooms_map


class _Watched:
    """Wraps an agent and records, at every ask, whether the explorer still had a live target."""

    def __init__(self, agent):
        self.agent = agent
        self.asked_with_live_target = 0
        self.asks = 0

    def __getattr__(self, name):
        return getattr(self.agent, name)

    def act(self, env, obs, info):
        self.asks += 1
        if env.unwrapped.explorer.target_id != -1:
            self.asked_with_live_target += 1
        return self.agent.act(env, obs, info)


@pytest.mark.parametrize("name", ["msp", "ttr", "mst", "frontier"])
def test_an_agent_is_never_asked_while_its_target_lives(name):
    agent = _Watched(agents.make(name, seed=1))
    # a tiny cap makes many targets end at it: the agent must still be asked only after
    env = MarsExploreEnv(map=rooms_map(), preset="map3", target_pose_cap=40, **agent.env_options)
    r = agents.run_episode(agent, env, seed=1)
    assert r["terminated"]
    assert agent.asks > 10 and agent.asked_with_live_target == 0
    assert env.metrics()["targets_capped"] > 0  # the cap fired and the episode still finished


def test_ttr_picks_what_a_brute_force_over_the_marker_view_picks():
    env = MarsExploreEnv(map=rooms_map(), preset="map3", observation="none", action_type="marker")
    env.reset(seed=4)
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(60):
        view = env.marker_view()
        for w in (0.0, 1.0, TURN_WEIGHT, 10.0):
            free = view.free_access
            cost = view.distance / env.config.speed_px + w * np.abs(view.bearing) / env.config.turn_rate
            if free.any():
                best = min(np.flatnonzero(free), key=lambda i: (cost[i], i))
                assert select("ttr", view, rng, turn_weight=w) == view.ids[best]
                assert select_index("ttr", view.born, view.ids, view.distance, free, rng,
                                    time_to_reach=view.time_to_reach(w)) == best
                checked += 1
        _, _, terminated, truncated, _ = env.step(select("ttr", view, rng))
        if terminated or truncated:
            break
    assert checked > 40
    # the bearing is measured from the heading, in [-pi, pi]
    x, y, theta = env.explorer.pose
    view = env.marker_view()
    if len(view):
        expect = np.arctan2(view.y - y, view.x - x) - theta
        assert np.allclose(np.cos(view.bearing), np.cos(expect)) and np.all(np.abs(view.bearing) <= math.pi)


def test_ttr_weight_zero_is_proximity():
    for seed in range(3):
        env = MarsExploreEnv(map=rooms_map(), preset="map3", observation="none")
        env.reset(seed=seed)
        view = env.marker_view()
        rng = np.random.default_rng(0)
        assert select("ttr", view, rng, turn_weight=0.0) == select("proximity", view, rng)
    with pytest.raises(ValueError, match="turn_weight"):
        agents.make("ttr", turn_weight=-1)


def _streak_knowledge():
    """G of a room (x < 30) with a 2 px streak of free space between known walls to its right,
    the kind a laser fan leaves: no robot of radius 2 fits in it."""
    grid, d2 = new_knowledge((40, 80))
    grid[:, :30] = FREE
    grid[19:21, 30:70] = FREE  # the streak, rows 19-20
    off = disk_offsets(8.0)
    for x in range(30, 70):
        for y in (*range(14, 19), *range(21, 26)):  # walls 5 px thick above and below, all seen
            grid[y, x] = OCCUPIED
            paint_min(d2, x, y, *off)
    for y in range(40):
        if not 18 <= y <= 21:
            grid[y, 30] = OCCUPIED
            paint_min(d2, 30, y, *off)
    return grid, d2


def test_pruning_drops_a_marker_in_a_streak_and_keeps_one_in_the_room():
    grid, d2 = _streak_knowledge()
    reach = disk_offsets(4.0)
    order = np.argsort(reach[2], kind="stable")
    rx, ry = reach[0][order], reach[1][order]
    r2 = 2.0 * 2.0 - 0.5  # as the explorer passes it: clearance at least the radius (2)
    assert not can_host(grid, d2, 60, 19, rx, ry, r2)  # deep in the streak: every cell too close to a wall
    assert can_host(grid, d2, 10, 10, rx, ry, r2)  # in the room
    # the unknown cells at the streak's end still count: one more px of unknown, far from walls, hosts
    assert can_host(grid, d2, 69, 19, disk_offsets(12.0)[0], disk_offsets(12.0)[1], r2)
    mx = np.array([60, 10, 45], np.int32)
    my = np.array([19, 10, 20], np.int32)
    mborn = np.zeros(3, np.int64)
    mid = np.array([7, 8, 9], np.int64)
    near = np.zeros(grid.shape, np.int16)
    gx, gy, _ = disk_offsets(3.0)
    blocked = np.zeros(grid.shape, np.uint8)
    bx, by, _ = disk_offsets(2.0)
    n, target_dropped, count = remove_unhostable(grid, d2, mx, my, mborn, mid, 3, near, gx, gy, blocked, bx, by,
                                                 9, 10.0, 10.0, 1000.0, rx, ry, r2)
    assert (n, target_dropped, count) == (1, True, 2)
    assert mid[0] == 8 and blocked[19, 60] == 1 and blocked[20, 45] == 1 and blocked[10, 10] == 0


def _streak_truth():
    """A room with a fan of thin free streaks in its right wall, each 1 px wide between 1 px walls."""
    g = np.zeros((100, 180), np.uint8)
    g[4:96, 4:100] = 255
    for y in range(10, 90, 2):
        g[y, 100:170] = 255
    return g


def test_pruning_rule_on_a_streak_map_cuts_abandonment_and_can_be_turned_off():
    results = {}
    for prune in (False, True):
        msp = agents.make("msp", seed=0)
        env = MarsExploreEnv(map=_streak_truth(), preset="map3", prune_unreachable=prune, **msp.env_options)
        r = agents.run_episode(msp, env, seed=0)
        results[prune] = (r, env.metrics())
    (off, m_off), (on, m_on) = results[False], results[True]
    assert m_off["markers_pruned"] == 0  # off: the paper's behaviour
    assert m_on["markers_pruned"] > 0
    assert m_on["poses_abandoned"] + m_on["poses_pruned"] < m_off["poses_abandoned"]
    assert on["poses"] < off["poses"] and on["completeness"] >= 99.0 and off["completeness"] >= 99.0


def test_explorer_books_every_target_pose_under_its_end():
    ex = Explorer(rooms_map(), "map3", target_pose_cap=60)
    ex.reset(rng=np.random.default_rng(2))
    rotation = ex.poses
    rng = np.random.default_rng(0)
    while not ex.done:
        ex.set_target(select("proximity", ex.markers(), rng))
        ex.advance(10**9)
    m = ex.metrics()
    booked = sum(m[k] for k in ("poses_reached", "poses_removed", "poses_abandoned", "poses_pruned", "poses_switched"))
    assert booked == m["poses"] - rotation
    assert m["targets_capped"] > 0 and m["poses_switched"] == 0


def _direct_features(env, obs):
    """Observation v2 recomputed from the explorer with plain numpy, feature by feature."""
    ex = env.explorer
    cfg = env.config
    k = env.max_markers
    view = ex.markers()
    x, y, theta = ex.pose
    range_poses = cfg.max_range / cfg.speed_px
    ids = list(view.ids)
    slot_ids = env.slot_ids()
    rows = np.zeros((k, len(V2_FEATURES)))
    for s, mid in enumerate(slot_ids):
        i = ids.index(mid)
        mx, my = view.x[i], view.y[i]
        dist = math.hypot(mx - x, my - y)
        b = math.atan2(my - y, mx - x) - theta
        b = math.atan2(math.sin(b), math.cos(b))
        bs = ex.block_size
        bx, by = int(mx) // bs, int(my) // bs
        ys0, ys1 = max(0, (by - 3) * bs), min(ex.grid.shape[0], (by + 4) * bs)
        xs0, xs1 = max(0, (bx - 3) * bs), min(ex.grid.shape[1], (bx + 4) * bs)
        window = ex.grid[ys0:ys1, xs0:xs1]
        near = np.hypot(view.x - mx, view.y - my) <= cfg.max_range
        # cluster: markers chained by links under 1.5 gamma (a flood over all pairs)
        link = CLUSTER_LINK_GAMMAS * cfg.gamma_px
        member = {i}
        frontier = [i]
        while frontier:
            c = frontier.pop()
            for j in np.flatnonzero(np.hypot(view.x - view.x[c], view.y - view.y[c]) < link):
                if j not in member:
                    member.add(int(j))
                    frontier.append(int(j))
        prev = ex.previous_target_xy
        if prev is None:
            angle = -1.0
        else:
            a = math.atan2(my - y, mx - x) - math.atan2(prev[1] - y, prev[0] - x)
            angle = abs(math.atan2(math.sin(a), math.cos(a))) / math.pi
        rows[s] = [1.0, dist / cfg.max_range / 8, abs(b) / cfg.turn_rate / range_poses, math.cos(b), math.sin(b),
                   float(view.free_access[i]), np.count_nonzero(window == UNKNOWN) / window.size,
                   (near.sum() - 1) / 16, len(member) / 32, view.age[i] / range_poses / 40, angle]
    robot = [math.cos(theta), math.sin(theta), 2 * ex.metrics(exact=False)["completeness"] / 100 - 1,
             2 * min(1, len(view) / k) - 1, 2 * min(1, ex.poses / env.max_episode_poses) - 1,
             min(1, math.pi / cfg.turn_rate / range_poses)]
    return np.clip(rows, -1, 1), np.clip(robot, -1, 1)


def test_every_observation_feature_matches_a_direct_computation():
    env = MarsExploreEnv(map=rooms_map(), preset="map3", max_markers=12)
    obs, _ = env.reset(seed=5)
    rng = np.random.default_rng(0)
    compared = 0
    for step in range(30):
        rows, robot = _direct_features(env, obs)
        got = obs["markers"].reshape(12, len(V2_FEATURES))
        for f, name in enumerate(V2_FEATURES):
            assert np.allclose(got[:, f], rows[:, f], atol=1e-5), (step, name, got[:, f], rows[:, f])
        for f, name in enumerate(V2_ROBOT):
            assert obs["robot"][f] == pytest.approx(robot[f], abs=1e-5), (step, name)
        compared += int(obs["mask"].sum())
        obs, _, terminated, truncated, _ = env.step(int(rng.integers(max(1, int(obs["mask"].sum())))))
        if terminated or truncated:
            break
    assert compared > 50


def test_path_distance_extra_is_the_bounded_field_at_the_marker():
    from mars_gym.planning import geodesic_distance, passable_mask

    env = MarsExploreEnv(map=rooms_map(), preset="map3", marker_features=("path_distance",))
    obs, _ = env.reset(seed=1)
    ex = env.explorer
    cfg = env.config
    rows = obs["markers"].reshape(32, len(V2_FEATURES) + 1)
    x, y = ex.position
    field = geodesic_distance(passable_mask(ex.grid, ex.d2, x, y, cfg.radius), int(x), int(y))
    view = ex.markers()
    reach = int(math.ceil(cfg.reach_px))
    for s, mid in enumerate(env.slot_ids()):
        i = list(view.ids).index(mid)
        mx, my = int(view.x[i]), int(view.y[i])
        best = field[max(0, my - reach): my + reach + 1, max(0, mx - reach): mx + reach + 1].min()
        expect = min(8 * cfg.max_range, best + reach) / cfg.max_range / 8
        assert rows[s, -1] == pytest.approx(min(1.0, expect), abs=1e-5)


def test_scripted_agents_ask_for_no_observation():
    for name in ("msp", "ttr", "frontier", "zigzag"):
        assert agents.make(name).env_options["observation"] == "none"
    env = MarsExploreEnv(map=rooms_map(), preset="map3", observation="none")
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    obs, *_ = env.step(0)  # slot actions still work: slot 0 is the soonest reached
    assert env.observation_space.contains(obs)



def test_could_reach_is_false_only_where_known_walls_close_every_way():
    from mars_gym.planning import could_reach

    grid, d2 = new_knowledge((60, 60))
    grid[:, :20] = FREE  # the robot's side, known free
    off = disk_offsets(6.0)

    def wall(cells):
        for x, y in cells:
            grid[y, x] = OCCUPIED
            paint_min(d2, x, y, *off)

    # a box of known walls on the unknown side, 16 x 16 inside: what lies in it is walled in
    box = [(x, y) for x in range(35, 53) for y in (35, 52)] + [(x, y) for y in range(35, 53) for x in (35, 52)]
    wall(box)
    assert not could_reach(grid, d2, 10.5, 10.5, 44.0, 44.0, 4.0, 2.0)
    # through unknown space (no known wall in the way) a marker outside the box may be reachable
    assert could_reach(grid, d2, 10.5, 10.5, 30.0, 50.0, 4.0, 2.0)


def test_could_reach_passes_a_gap_the_robot_fits_and_no_narrower_one():
    from mars_gym.planning import could_reach

    grid, d2 = new_knowledge((60, 60))
    grid[:30, :] = FREE  # the robot's side
    off = disk_offsets(6.0)
    for x in range(60):  # a known wall across the map with a 3 px gap at x = 40..42
        if not 40 <= x <= 42:
            grid[30, x] = OCCUPIED
            paint_min(d2, x, 30, *off)
    # the gap's middle cell has clearance 2: open to a robot of radius 2, closed to radius 3
    assert could_reach(grid, d2, 10.5, 10.5, 10.0, 45.0, 4.0, 2.0)
    assert not could_reach(grid, d2, 10.5, 10.5, 10.0, 45.0, 4.0, 3.0)


class _WholeFieldPathDistance:
    """The path distance as the observation made it before ``PathSearch``: the bounded field over
    the whole map, kept while the robot moves less than PATH_REUSE_PX, its window minimum."""

    def __init__(self):
        self.kept = None

    def __call__(self, ex, xs, ys):
        from mars_gym.observation import DRIVE_RANGES, PATH_REUSE_PX, _window_min
        from mars_gym.planning import geodesic_distance, passable_mask

        cfg = ex.config
        x, y = ex.position
        bound = DRIVE_RANGES * cfg.max_range
        if self.kept is None or math.hypot(self.kept[0] - x, self.kept[1] - y) >= PATH_REUSE_PX:
            passable = passable_mask(ex.grid, ex.d2, x, y, cfg.radius)
            self.kept = (x, y, geodesic_distance(passable, int(x), int(y), bound))
        return _window_min(self.kept[2], xs, ys, int(math.ceil(cfg.reach_px)), bound)


@pytest.mark.parametrize("map_name, seed", [("map3", 2), ("map2", 0)])
def test_path_search_gives_the_whole_maps_field_kept_and_resumed(map_name, seed):
    """PathSearch stops once the markers asked for are settled and goes on for later ones, over a
    snapshot of G round the robot: at every step, fresh or kept, the same distances to the bit as
    the whole map's field kept as before, for the slots' markers and for every marker."""
    env = MarsExploreEnv(map=map_name, marker_features=("path_distance",))
    obs, _ = env.reset(seed=seed)
    observer, ex = env.observer, env.explorer
    reference = _WholeFieldPathDistance()
    rng = np.random.default_rng(0)
    bound = DRIVE_RANGES * env.config.max_range
    compared = kept = 0
    for _ in range(60):
        view = ex.markers()
        slots = Slots(ex, observer)
        before = observer._field
        for xs, ys in ((view.x[slots.order], view.y[slots.order]), (view.x, view.y)):
            assert np.array_equal(observer._path_distance(ex, xs, ys), reference(ex, xs, ys))
        kept += before is not None and observer._field is before
        compared += int(np.sum(reference(ex, view.x, view.y) < bound))
        obs, _, terminated, truncated, _ = env.step(int(rng.integers(max(1, int(obs["mask"].sum())))))
        if terminated or truncated:
            break
    assert compared > 40 and kept > 5  # markers within the bound, and searches gone on with
