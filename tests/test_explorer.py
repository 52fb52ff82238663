"""The explorer loop (Algorithm 1): full episodes, collisions, determinism, bad input."""

import numpy as np
import pytest

from mars_gym import Explorer, MapError, World, preset
from mars_gym.knowledge import FREE, OCCUPIED, UNKNOWN
from mars_gym.mapgen import generate
from mars_gym.robot import collides
from mars_gym.selection import select, select_index

from .conftest import rooms_map


def completeness(grid: np.ndarray, mask: np.ndarray) -> float:
    """The oracle: a full pass over the map (the explorer keeps counters instead)."""
    return 100.0 * int(np.count_nonzero(grid[mask] == FREE)) / max(1, int(mask.sum()))

def msp(seed=0):
    rng = np.random.default_rng(seed)
    return lambda e: select("proximity", e.markers(), rng)


def test_full_msp_episode_ends_with_no_marker_and_full_coverage(small_map):
    ex = Explorer(small_map, "map3")
    ex.reset(np.random.default_rng(0))
    m = ex.run(msp(), max_poses=2_000_000)
    assert m["done"] and m["markers_alive"] == 0 and ex.n_markers == 0
    assert m["completeness"] >= 99.0
    assert m["accuracy"] == 100.0  # exact traversal: G never disagrees with the ground truth
    assert m["markers_abandoned"] <= 2
    assert m["poses"] == ex.poses and m["path_px"] > 0
    # the kernel's coverage counters agree with a full count over the map
    assert m["completeness"] == pytest.approx(completeness(ex.grid, ex.observable))
    assert m["completeness_reachable"] == pytest.approx(completeness(ex.grid, ex.reachable))


def test_initial_rotation_is_a_full_turn_in_place():
    ex = Explorer(rooms_map(), "map3")
    ex.reset(np.random.default_rng(3))
    cfg = ex.config
    traj = ex.trajectory
    assert ex.poses == int(np.ceil(2 * np.pi / cfg.turn_rate - 1e-9))
    assert np.allclose(traj[:, :2], traj[0, :2])  # no translation
    assert ex.n_markers > 0 and ex.metrics()["markers_created"] == ex.n_markers


def test_robot_never_overlaps_an_obstacle_on_generated_maps():
    for family in ("office", "cave", "warehouse", "bsp"):
        for seed in range(3):
            world = World.from_image(generate(family, 100, 140, seed, "map3"))
            ex = Explorer(world, "map3", planner="astar" if seed == 2 else "a5")
            ex.reset(np.random.default_rng(seed))
            ex.run(msp(seed), max_poses=60_000)
            traj = ex.trajectory
            edt = world.edt
            for x, y, _ in traj[:: 7]:
                assert not collides(world.truth_u8, edt, x, y, ex.config.radius)
            # the exact test: no obstacle cell centre within the radius of any pose
            obstacles = np.argwhere(~world.free) + 0.5
            sample = traj[:: 50, :2]
            d2 = ((sample[:, None, 1] - obstacles[None, :, 0]) ** 2
                  + (sample[:, None, 0] - obstacles[None, :, 1]) ** 2)
            assert d2.min() > ex.config.radius ** 2


def test_same_seed_same_episode_and_different_seed_differs(small_map):
    runs = []
    for seed in (5, 5, 6):
        ex = Explorer(small_map, "map3")
        ex.reset(np.random.default_rng(seed))
        m = ex.run(msp(seed), max_poses=2_000_000)
        runs.append((m, ex.trajectory, ex.grid.copy()))
    assert runs[0][0] == runs[1][0]
    assert np.array_equal(runs[0][1], runs[1][1]) and np.array_equal(runs[0][2], runs[1][2])
    assert not np.array_equal(runs[0][1][:5], runs[2][1][:5])


def test_marker_view_is_read_only_and_matches_the_full_list(small_map):
    ex = Explorer(small_map, "map3")
    ex.reset(np.random.default_rng(0))
    view = ex.markers()
    assert len(view) == ex.n_markers > 0
    with pytest.raises(ValueError):
        view.ids[0] = 99
    # the lazy rule and the array rule pick the same marker
    for rule in ("proximity", "age", "balanced"):
        i = select_index(rule, view.born, view.ids, view.distance, view.free_access, np.random.default_rng(0))
        assert select(rule, view, np.random.default_rng(0)) == view.ids[i]
    ex.set_target(int(view.ids[0]))
    ex.advance(5)
    with pytest.raises(RuntimeError, match="stale"):
        view.free_access_of([0])


def test_set_target_rejects_unknown_ids(small_map):
    ex = Explorer(small_map, "map3")
    ex.reset(np.random.default_rng(0))
    with pytest.raises(ValueError, match="no marker with id 12345"):
        ex.set_target(12345)


def _room_grid(n=4, size=40, door=14, wall=3):
    """n x n rooms of ``size`` px joined by doors: with a range of 120 px few beams ever reach the
    limit, so the marker list empties early (design §5's known limit)."""
    side = n * (size + wall) + wall
    g = np.zeros((side, side), np.uint8)
    for i in range(n):
        for j in range(n):
            y, x = wall + i * (size + wall), wall + j * (size + wall)
            g[y : y + size, x : x + size] = 255
            c = size // 2 - door // 2
            if j < n - 1:
                g[y + c : y + c + door, x + size : x + size + wall] = 255
            if i < n - 1:
                g[y + size : y + size + wall, x + c : x + c + door] = 255
    return g


def test_completion_check_finds_what_the_marker_list_missed():
    # rooms smaller than mS: markers alone stop early; with the check the explorer must reach
    # (nearly) every observable cell, through markers it placed on the frontier itself
    g = _room_grid()
    robot = preset("map3", max_range=120)
    base = Explorer(g, robot)
    base.reset(start=(20.5, 20.5, 0.0))
    plain = base.run(msp(), max_poses=1_000_000)
    checked_ex = Explorer(g, robot, completion_check=True)
    checked_ex.reset(start=(20.5, 20.5, 0.0))
    checked = checked_ex.run(msp(), max_poses=1_000_000)
    assert plain["done"] and plain["completeness"] < 99.0  # the list emptied early
    assert checked["done"] and checked["completeness"] >= 99.0
    assert checked["completion_markers"] > 0


def test_knowledge_values_are_the_papers():
    assert (int(UNKNOWN), int(FREE), int(OCCUPIED)) == (150, 255, 0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(max_range=-1.0), "max_range must be a positive number"),
        (dict(n_beams=0), "n_beams must be an integer >= 1"),
        (dict(radius=20.0), "radius .* must be below obstacle_dist"),
        (dict(warp=3), "unknown preset parameter"),
    ],
)
def test_bad_robot_parameters_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        preset("map3", **kwargs)


def test_unknown_preset_lists_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown preset 'map9'.*map1"):
        preset("map9")


def test_bad_maps_raise_errors_that_name_the_problem(tmp_path):
    with pytest.raises(MapError, match="no such file"):
        World.from_file(tmp_path / "missing.png")
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"this is not an image")
    with pytest.raises(MapError, match="not a readable image"):
        World.from_file(junk)
    with pytest.raises(MapError, match="no free space"):
        World.from_image(np.zeros((20, 20), np.uint8))
    with pytest.raises(MapError, match="no free cell has clearance"):
        Explorer(np.pad(np.full((6, 6), 255, np.uint8), 2), "map3").reset(np.random.default_rng(0))


def test_start_inside_an_obstacle_is_rejected(small_map):
    ex = Explorer(small_map, "map3")
    with pytest.raises(MapError, match="inside or within radius"):
        ex.reset(start=(25.0, 25.0, 0.0))  # inside the box
    with pytest.raises(MapError, match="outside map"):
        ex.reset(start=(-5.0, 10.0, 0.0))
    with pytest.raises(ValueError, match="needs an rng"):
        ex.reset()


def _far_target_without_free_access(ex):
    view = ex.markers()
    order = np.argsort(-view.distance)
    free = view.free_access_of(order)
    return int(view.ids[order[np.flatnonzero(~free)[0]]])


@pytest.mark.parametrize("routes_so_far, abandoned", [(0, False), (9, True)])
def test_a_target_is_abandoned_after_three_times_max_plans_paths(routes_so_far, abandoned):
    # design §7: a target not reached after a few plans is abandoned. Successful plans reset the
    # stall count, so they are capped too (3 x max_plans): a target whose path is driven, lost
    # and planned again without end once ran A3 on map3 into its 5 M pose budget
    from mars_gym import state

    ex = Explorer(rooms_map(), "map3")
    ex.reset(np.random.default_rng(0))
    assert ex.config.max_plans == 3
    target = _far_target_without_free_access(ex)
    ex.set_target(target)
    ex.loop_state.routes = routes_so_far
    before = int(ex.loop_state.abandoned)
    ex.advance(1)  # the first pose plans a path to the target
    assert (ex.target_end == state.END_ABANDONED) == abandoned
    assert int(ex.loop_state.abandoned) - before == int(abandoned)
    assert (target in ex.markers().ids) != abandoned


def _pocket_map() -> np.ndarray:
    """A room and, through a slit 2 px wide that no robot of radius 2 plans through, a pocket."""
    g = np.zeros((40, 60), np.uint8)
    g[2:38, 2:36] = 255
    g[2:38, 36:38] = 0
    g[18:20, 36:38] = 255  # the slit
    g[10:30, 38:56] = 255  # the pocket
    return g


def test_an_abandoned_target_blocks_what_g_shows_unreachable_a_reached_one_its_disk():
    from mars_gym.explorer import block_spot
    from mars_gym.knowledge import FREE, OCCUPIED
    from mars_gym.raster import clearance, disk_offsets
    from mars_gym.state import END_ABANDONED, END_REACHED

    free = _pocket_map() == 255
    grid = np.where(free, FREE, OCCUPIED).astype(np.uint8)
    d2 = np.rint(clearance(free).astype(np.float64) ** 2).astype(np.int32)
    ox, oy, _ = disk_offsets(8.0)
    disk = np.zeros(free.shape, np.uint8)
    block_spot(disk, 40, 19, ox, oy, END_REACHED, True, grid, d2, 10.5, 19.5, 2.0)
    assert disk.sum() == len(ox)  # reached: the whole disk, as before
    local = np.zeros(free.shape, np.uint8)
    block_spot(local, 40, 19, ox, oy, END_ABANDONED, True, grid, d2, 10.5, 19.5, 2.0)
    assert local[19, 40] and local[19, 37] and not local[19, 33]  # the pocket and slit; not the room
    assert 0 < local.sum() < disk.sum()
    old = np.zeros(free.shape, np.uint8)
    block_spot(old, 40, 19, ox, oy, END_ABANDONED, False, grid, d2, 10.5, 19.5, 2.0)
    assert np.array_equal(old, disk)  # blocks="disk": the rule before
    # a target in the room that the robot could plan to, yet abandoned: driving failed, the disk
    here = np.zeros(free.shape, np.uint8)
    block_spot(here, 20, 19, ox, oy, END_ABANDONED, True, grid, d2, 10.5, 19.5, 2.0)
    assert here.sum() == len(ox)


def test_a_view_target_is_driven_to_its_cell_and_looks_around():
    from mars_gym.explorer import VIEW_REACH

    cfg = preset("map3").replace(max_range=12.0, radius=2.0, obstacle_dist=3.0)
    ex = Explorer(World.from_image(_pocket_map()), cfg, completion_check=True)
    ex.reset(start=(10.5, 19.5, 0.0))
    ex._st.n_markers = 0
    ex.near_count[:] = 0
    assert ex._add_frontier_markers() > 0
    marker_id, (vx, vy, ux, uy) = next(iter(ex._views.items()))
    assert ex.grid[uy, ux] == UNKNOWN
    # put the robot on the view cell, its back to the unknown cell: only the look can see it
    k = ex.poses
    ex.px[k], ex.py[k] = vx + 0.5, vy + 0.5
    ex.pth[k] = np.arctan2(vy - uy, vx - ux)
    ex.set_target(marker_id)
    st = ex.loop_state
    assert (st.tx, st.ty) == (vx + 0.5, vy + 0.5) and st.target_reach == VIEW_REACH and st.look == 1
    ex.advance(20_000)
    assert st.target_id == -1 and st.look == 2 and st.rot_accum >= 2 * np.pi - 1e-6  # a full turn there
    assert ex.position == pytest.approx((vx + 0.5, vy + 0.5))
    assert ex.grid[uy, ux] != UNKNOWN  # seen in the look
    ex._retire_views()  # seen: not given up
    assert ex.unobservable[uy, ux] == 0


def test_a_robot_wedged_where_a_star_plans_nothing_retraces_its_poses():
    ex = Explorer(World.from_image(_pocket_map()), preset("map3").replace(max_range=12.0, radius=2.0,
                                                                          obstacle_dist=3.0))
    ex.reset(start=(10.5, 19.5, 0.0))
    k = ex.poses
    # drive the log by hand: from the room into the slit (clearance 1 there: under radius + 1)
    xs = np.linspace(20.5, 36.9, 60)
    for i, x in enumerate(xs, start=k + 1):
        ex.px[i], ex.py[i], ex.pth[i] = x, 19.0, 0.0
    ex._st.poses = k + len(xs)
    ex.d2[:] = np.rint(ex.world.edt.astype(np.float64) ** 2).astype(np.int32)
    assert ex._wedged()
    path = ex._retrace()
    assert 35.5 < path.x[0] < 36.9 and path.x[-1] < 36.9 - 3  # from about 1 px behind it
    assert ex.d2[int(path.y[-1]), int(path.x[-1])] > 9  # ends where A* plans (clearance > radius + 1)
    assert (np.diff(path.x) < 0).all()  # back along the way in
    ex._st.target_end = 3  # END_ABANDONED
    ex.set_target(int(ex.marker_list.id[0]))
    assert ex.loop_state.retracing == 1 and ex.path.x.shape[0] == path.x.shape[0]
    ex.retrace = False  # retrace=False: the build before
    ex._st.target_id, ex._st.target_end = -1, 3
    ex.set_target(int(ex.marker_list.id[0]))
    assert ex.loop_state.retracing == 0 and ex.path.x.shape[0] == 0


def test_the_way_back_of_a_wedged_robot_has_its_loops_cut_out():
    from mars_gym.explorer import _loop_erased

    # out along x, a loop from cell (2, 0) back to it, then on: the loop is dropped
    xs = np.array([0.5, 1.5, 2.5, 3.5, 3.5, 2.5, 2.5, 3.2, 4.5, 5.5])
    ys = np.array([0.5, 0.5, 0.5, 0.5, 1.5, 1.5, 0.5, 0.6, 0.5, 0.5])
    ex, ey = _loop_erased(xs, ys)
    assert list(zip(ex, ey)) == [(0.5, 0.5), (1.5, 0.5), (2.5, 0.5), (3.2, 0.6), (4.5, 0.5), (5.5, 0.5)]
    cells = set(zip(ex.astype(int), ey.astype(int)))
    assert len(cells) == len(ex)  # no cell twice


def test_a_view_target_is_planned_with_a_star_not_a5():
    from mars_gym.controller import _new_path

    from .test_controller import _known_rooms, _loop

    st, cfg = _loop(planner=0)  # a5
    grid, d2 = _known_rooms()
    px = np.array([40.5, 41.5, 42.5] + [0.0] * 10)
    py = np.array([60.5, 60.5, 60.5] + [0.0] * 10)
    st["poses"], st["target_id"], st["target_born"] = 2, 5, 0
    st["tx"], st["ty"], st["target_reach"] = 60.5, 60.5, 1.0
    st["look"] = 1
    _new_path(st, cfg, grid, d2, 42.5, 60.5, px, py)
    assert (st["a5_plans"], st["astar_plans"]) == (0, 1) and st["path_ends_at_target"] == 1
