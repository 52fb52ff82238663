"""MarsExploreEnv: the Gymnasium and SB3 contracts, determinism, vector envs, bad actions."""

import json
import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import agents
import mars_gym
import mars_gym.observation
import mars_gym.selection
import mars_gym.state
from mars_gym import Explorer
from mars_gym.envs import MarsExploreEnv
from mars_gym.selection import select

from .conftest import rooms_map

# Warnings we accept from the checkers, each for a stated reason; anything else fails.
ALLOWED_WARNINGS = (
    # SB3's checker suggests normalising Box spaces that are not [-1, 1]; the mask is [0, 1] on purpose.
    "We recommend you to use a symmetric and normalized Box action space",
)


def make_env(**kwargs):
    kwargs.setdefault("map", rooms_map())
    kwargs.setdefault("preset", "map3")
    return MarsExploreEnv(**kwargs)


def _check_no_unexpected_warnings(record):
    bad = [str(w.message) for w in record if not any(a in str(w.message) for a in ALLOWED_WARNINGS)]
    assert not bad, bad


def test_gymnasium_check_env_passes(tmp_path, monkeypatch):
    from gymnasium.utils.env_checker import check_env

    pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # the render check opens the "human" mode too

    from mars_gym.render import write_png

    path = write_png(tmp_path / "rooms.png", rooms_map())
    env = gym.make("MarsExplore-v0", map=str(path), preset="map3", render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=False)
    _check_no_unexpected_warnings(record)
    assert gym.spec("MarsExplore-v0").to_json()


def test_sb3_check_env_passes():
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        check_env(make_env(), warn=True)
    _check_no_unexpected_warnings(record)


def test_registered_and_makeable_by_id():
    assert mars_gym.ENV_ID in gym.registry
    mars_gym._register()  # idempotent: no re-registration warning
    env = gym.make("MarsExplore-v0", map=rooms_map(), preset="map3")
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)


def test_module_prefixed_id_works_in_a_fresh_process():
    code = (
        "import gymnasium, json; env = gymnasium.make('mars_gym:MarsExplore-v0', map='map3', preset='map3');"
        "obs, info = env.reset(seed=1); print(json.dumps({'k': sorted(obs), 'poses': info['poses']}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["k"] == ["markers", "mask", "robot"] and result["poses"] > 0


def rollout(env, seed, policy=lambda obs: 0, max_steps=100_000):
    obs, info = env.reset(seed=seed)
    env.reset_poses = info["poses"]
    trace = [obs["markers"].copy()]
    total = 0.0
    for _ in range(max_steps):
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total += reward
        trace.append(obs["markers"].copy())
        if terminated or truncated:
            break
    return np.array(trace), total, info


def test_whole_episodes_are_deterministic_per_seed():
    a = rollout(make_env(), 3)
    b = rollout(make_env(), 3)
    c = rollout(make_env(), 4)
    assert np.array_equal(a[0], b[0]) and a[1] == b[1] and a[2] == b[2]
    assert not (a[0].shape == c[0].shape and np.array_equal(a[0], c[0]))


def test_episode_terminates_on_an_empty_marker_list_and_return_tracks_poses():
    env = make_env(coverage_penalty=False)
    _, total, info = rollout(env, 0)
    assert info["markers_alive"] == 0 and info["completeness"] >= 99.0
    # the initial rotation runs in reset(); every later pose costs 1 / reward_scale
    assert total == pytest.approx(-(info["poses"] - env.reset_poses) / env.reward_scale)
    env2 = make_env()
    _, total2, info2 = rollout(env2, 0)
    assert total2 <= -(info2["poses"] - env2.reset_poses) / env2.reward_scale + 1e-9  # summed step rewards


def test_a_reward_in_range_time_is_the_same_episode_s_poses_over_t():
    poses = rollout(make_env(), 0)
    env = make_env(reward_unit="range_time", reward_scale=2.0)
    timed = rollout(env, 0)
    t = env.config.max_range / env.config.speed_px  # the poses to drive the range: 250 for map3's robot
    assert t == pytest.approx(250.0) and np.array_equal(poses[0], timed[0])  # the reward changes no pose
    assert timed[1] == pytest.approx(poses[1] * 1000.0 / (2.0 * t))
    with pytest.raises(ValueError, match="reward_unit must be one of"):
        make_env(reward_unit="seconds")


def test_msp_through_the_env_equals_msp_through_the_core():
    env = make_env(action_type="marker")
    env.reset(seed=11)
    rng = np.random.default_rng(99)
    while True:
        _, _, terminated, truncated, info = env.step(select("proximity", env.marker_view(), rng))
        if terminated or truncated:
            break
    ex = Explorer(rooms_map(), "map3")
    ex.reset(np.random.default_rng(11))
    rng = np.random.default_rng(99)
    metrics = ex.run(lambda e: select("proximity", e.markers(), rng))
    assert metrics["poses"] == info["poses"]
    assert np.array_equal(ex.trajectory, env.unwrapped.explorer.trajectory)


def test_empty_slot_falls_back_to_slot_0_and_flags_it():
    env = make_env(max_markers=64)
    obs, _ = env.reset(seed=0)
    mask = env.action_masks()
    empty = int(np.flatnonzero(~mask)[0])
    view = env.unwrapped.marker_view()
    first = int(np.flatnonzero(view.ids == int(env.slot_ids()[0]))[0])
    _, _, _, _, info = env.step(empty)
    assert info["invalid_action"] is True
    # the empty slot fell back to slot 0's marker: that is where the robot was sent
    assert env.unwrapped.explorer.previous_target_xy == (view.x[first], view.y[first])
    env2 = make_env(max_markers=64)
    env2.reset(seed=0)
    _, _, _, _, info2 = env2.step(0)
    assert info2["invalid_action"] is False and info2["poses"] == info["poses"]


@pytest.mark.parametrize("action", [-1, 32, 2.5, "a", None, True])
def test_actions_outside_the_space_raise(action):
    env = make_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be an integer"):
        env.step(action)


def test_step_after_the_end_raises():
    env = make_env()
    rollout(env, 0)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)


def test_observation_layout_and_masks():
    env = make_env(max_markers=8)
    obs, info = env.reset(seed=2)
    f = len(mars_gym.observation.V2_FEATURES)
    assert obs["markers"].shape == (8 * f,) and obs["markers"].dtype == np.float32
    rows = obs["markers"].reshape(8, f)
    n = int(obs["mask"].sum())
    assert n == min(8, info["markers_alive"])
    assert np.array_equal(rows[:, 0], obs["mask"])  # presence flag
    # slots in order of time to reach: driving (8 x drive, in T) plus TURN_WEIGHT x turning poses (T)
    ttr = 8 * rows[:n, 1] + mars_gym.selection.TURN_WEIGHT * rows[:n, 2]
    assert np.all(np.diff(ttr) >= -1e-5)
    assert np.array_equal(env.action_masks(), obs["mask"] > 0)
    for key in ("poses", "completeness", "accuracy", "path_px", "markers_created", "markers_abandoned",
                "markers_alive"):
        assert key in info


def test_v1_observation_stays_selectable():
    env = make_env(max_markers=8, observation="v1")
    obs, _ = env.reset(seed=2)
    rows = obs["markers"].reshape(8, 7)
    n = int(obs["mask"].sum())
    assert np.all(np.diff(rows[:n, 3]) >= 0)  # nearest first, distances over the diagonal
    with pytest.raises(ValueError, match="unknown observation"):
        make_env(observation="v3")
    with pytest.raises(ValueError, match="unknown marker feature"):
        make_env(marker_features=("unknown_around",))  # a v1 extra, not one of v2's
    one = make_env(observation="v1", marker_features="unknown_around")  # one name, not its letters
    assert one.observation_space == make_env(observation="v1", marker_features=("unknown_around",)).observation_space


def test_pickling_keeps_the_episode():
    env = make_env()
    env.reset(seed=7)
    env.step(0)
    clone = pickle.loads(pickle.dumps(env))
    a = env.step(1)
    b = clone.step(1)
    assert np.array_equal(a[0]["markers"], b[0]["markers"]) and a[1:4] == b[1:4]


def test_sync_vector_env():
    envs = gym.vector.SyncVectorEnv([lambda: make_env() for _ in range(2)])
    obs, info = envs.reset(seed=[1, 2])
    assert obs["markers"].shape == (2, 32 * len(mars_gym.observation.V2_FEATURES))
    obs, reward, terminated, truncated, info = envs.step(np.array([0, 0]))
    assert reward.shape == (2,) and np.all(reward < 0)
    envs.close()


def _env_factory():
    return MarsExploreEnv(map="map3", preset="map3")


@pytest.mark.slow  # spawns worker processes
def test_sb3_subproc_vec_env_with_spawn():
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = SubprocVecEnv([_env_factory, _env_factory], start_method="spawn")
    try:
        venv.seed(5)
        obs = venv.reset()
        assert obs["markers"].shape == (2, 32 * len(mars_gym.observation.V2_FEATURES))
        obs, reward, done, infos = venv.step(np.array([0, 1]))
        assert reward.shape == (2,) and all("poses" in i for i in infos)
        masks = venv.env_method("action_masks")
        assert len(masks) == 2 and masks[0].dtype == bool
    finally:
        venv.close()


def test_rgb_array_render_and_final_map(tmp_path):
    env = make_env(render_mode="rgb_array")
    env.reset(seed=0)
    env.step(0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (120, 160, 3)
    path = env.save_map(tmp_path / "final.png")
    assert path.is_file() and path.stat().st_size > 0


def test_bad_env_arguments_are_named():
    with pytest.raises(ValueError, match="unknown preset"):
        make_env(preset="huge")
    with pytest.raises(ValueError, match="render_mode"):
        make_env(render_mode="human3d")
    with pytest.raises(ValueError, match="max_markers"):
        make_env(max_markers=0)
    with pytest.raises(mars_gym.MapError, match="no such file"):
        MarsExploreEnv(map="/no/such/map.png")
    with pytest.raises(ValueError, match="unknown preset parameter"):
        make_env(robot={"lidar_color": 3})


def test_a_target_pursued_past_the_pose_cap_is_abandoned_and_blocked():
    env = make_env(target_pose_cap=50, coverage_penalty=False, prune_unreachable=False, action_type="marker")
    env.reset(seed=0)
    base = env.unwrapped
    view = base.marker_view()
    far = int(np.argmax(view.distance))
    target, tx, ty = int(view.ids[far]), int(view.x[far]), int(view.y[far])
    assert view.distance[far] > 50 * base.config.speed_px + base.config.reach_px  # cannot be reached in 50
    _, _, terminated, truncated, info = env.step(target)
    assert info["step_poses"] == 50 and info["target_end"] == mars_gym.state.END_ABANDONED
    m = base.metrics()
    assert m["targets_capped"] == 1 and m["markers_abandoned"] == 1 and m["poses_abandoned"] == 50
    assert target not in base.marker_view().ids
    assert base.explorer.blocked[ty, tx] == 1  # no new marker on its spot
    with pytest.raises(ValueError, match="target_pose_cap"):
        make_env(target_pose_cap=0)


def test_every_step_runs_its_target_to_its_end():
    # Algorithm 1's commitment: a step returns only when its target ended (or the episode did)
    env = make_env(coverage_penalty=False)
    env.reset(seed=3)
    base = env.unwrapped
    ends = set()
    for _ in range(400):
        _, _, terminated, truncated, info = env.step(0)
        if terminated or truncated:
            break
        assert base.explorer.target_id == -1
        ends.add(info["target_end"])
    assert ends <= {mars_gym.state.END_REACHED, mars_gym.state.END_REMOVED, mars_gym.state.END_ABANDONED,
                    mars_gym.state.END_PRUNED}
    assert mars_gym.state.END_REMOVED in ends


def test_the_registered_variants_make_their_map_and_robot():
    for n in (1, 2, 3):
        env = gym.make(f"MarsExplore-Map{n}-v0").unwrapped
        assert env.config.name == f"map{n}" and env.explorer is None
    env = gym.make("MarsExplore-Generated-v0")
    names = {env.reset(seed=s)[1]["map"] for s in range(4)}
    assert len(names) > 1 and env.unwrapped.config.name == "map3"  # a generated map per episode
    assert env.unwrapped.explorer.world.shape == (200, 300)


def test_every_action_type_goes_through_step_and_wrappers_see_it():
    from gymnasium.wrappers import RecordEpisodeStatistics

    from mars_gym.envs.action import GOAL_DONE

    for name in ("msp", "frontier", "zigzag"):
        agent = agents.make(name, seed=0)
        env = RecordEpisodeStatistics(MarsExploreEnv(map=rooms_map(), preset="map3", **agent.env_options))
        result = agents.run_episode(agent, env, seed=0)
        assert result["terminated"]
        assert env.episode_count == 1 and int(env.length_queue[-1]) == result["decisions"] + (name != "msp")
    marker = MarsExploreEnv(map=rooms_map(), preset="map3", action_type="marker")
    marker.reset(seed=0)
    assert marker.action_space.contains(int(marker.marker_view().ids[0]))
    first = int(marker.slot_ids()[0])
    *_, info = marker.step(10**6)  # no such marker: slot 0's is taken, and the step says so
    assert info["invalid_action"] and info["decisions"] == 1 and first not in marker.marker_view().ids
    goal = MarsExploreEnv(map=rooms_map(), preset="map3", action_type="goal", end_on_empty=False)
    goal.reset(seed=0)
    assert goal.action_space.high.tolist() == [160.0, 120.0]
    *_, info = goal.step(np.array([1e4, 5.0]))  # off the map: the nearest point inside it
    assert info["invalid_action"] and info["step_poses"] > 0
    _, _, terminated, _, info = goal.step(GOAL_DONE)
    assert terminated and info["step_poses"] == 0
    with pytest.raises(ValueError, match="unknown action_type"):
        MarsExploreEnv(map=rooms_map(), action_type="teleport")
    with pytest.raises(ValueError, match="acts with 'marker' actions"):
        agents.run_episode(agents.make("msp"), MarsExploreEnv(map=rooms_map(), preset="map3"), seed=0)


def test_render_without_a_mode_warns_and_a_missing_pygame_is_named(monkeypatch):
    env = make_env()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="without specifying any render mode"):
        assert env.render() is None
    human = make_env(render_mode="human")
    monkeypatch.setitem(sys.modules, "pygame", None)  # as if not installed
    with pytest.raises(gym.error.DependencyNotInstalled, match="needs pygame"):
        human.reset(seed=0)


def test_a_region_decision_holds_until_the_chosen_cluster_is_gone():
    from mars_gym.markers import cluster_labels
    from mars_gym.observation import CLUSTER_LINK_GAMMAS

    env = make_env(decision="region", action_type="marker", observation="none")
    env.reset(seed=2)
    link = CLUSTER_LINK_GAMMAS * env.config.gamma_px
    steps, targets = 0, 0
    while True:
        view = env.marker_view()
        labels = cluster_labels(view.x, view.y, link)
        chosen = 0
        region = view.ids[labels == labels[chosen]]
        _, _, terminated, truncated, info = env.step(int(view.ids[chosen]))
        steps, targets = steps + 1, targets + info["targets"]
        assert info["targets"] >= 1
        if terminated or truncated:
            break
        assert not np.isin(env.marker_view().ids, region).any(), "a step ends only when its region is done"
    assert terminated and targets > steps and info["decisions"] == targets


@pytest.mark.parametrize("kwargs, named", [({"decision": "cluster"}, "decision must be one of"),
                                           ({"decision": "region", "action_type": "goal"}, "needs slot or marker")])
def test_a_bad_decision_setting_is_named(kwargs, named):
    with pytest.raises(ValueError, match=named):
        make_env(**kwargs)


# --- every registered id, as Gymnasium's tests/envs/test_envs.py goes over its registry -----------
REGISTERED = sorted(env_id for env_id in gym.registry if env_id.startswith("MarsExplore"))


def test_the_registry_holds_every_variant():
    assert REGISTERED == sorted(mars_gym._variants())


@pytest.mark.parametrize("env_id", REGISTERED)
def test_every_registered_id_makes_an_env_that_keeps_gymnasium_s_contract(env_id):
    # gym.make runs Gymnasium's passive checker over reset and step; a warning of it fails here
    from gymnasium.utils.env_checker import data_equivalence

    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        env = gym.make(env_id)
        obs, info = env.reset(seed=3)
        assert env.observation_space.contains(obs) and info["poses"] > 0
        env.action_space.seed(3)
        for _ in range(2):
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            assert env.observation_space.contains(obs) and reward < 0 and not truncated
        again, _ = env.reset(seed=3)
        first, _ = gym.make(env_id).reset(seed=3)
        assert data_equivalence(again, first)  # the same seed, the same start and observation
    _check_no_unexpected_warnings(record)


@pytest.mark.parametrize("observation", mars_gym.observation.OBSERVATIONS)
def test_no_observation_space_makes_gymnasium_warn(observation):
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        env = gym.make("MarsExplore-v0", map=rooms_map(), preset="map3", observation=observation)
        env.reset(seed=0)
    _check_no_unexpected_warnings(record)


@pytest.mark.parametrize("action_type", ["slot", "marker", "goal"])
def test_every_sample_of_every_action_space_acts(action_type):
    # Gymnasium's contract: a sample of the action space is a valid action (random agents, checkers)
    env = make_env(action_type=action_type, end_on_empty=action_type != "goal")
    env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(20):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
        if terminated or truncated:
            env.reset(seed=1)
