"""The learned selector's parts: the set policy, the shaped reward, the model's env settings."""

import json

import numpy as np
import pytest
import torch as th
from sb3_contrib import MaskablePPO

import agents
from agents.ppo import PPOAgent
from mars_gym.envs import MarsExploreEnv
from mars_gym.training.policy import MarkerSetPolicy
from tests.conftest import rooms_map


def _logits(policy, obs):
    tensors = {k: th.as_tensor(v).unsqueeze(0) for k, v in obs.items()}
    with th.no_grad():
        features = policy.extract_features(tensors, policy.pi_features_extractor)
        return policy.action_net(policy.mlp_extractor.forward_actor(features))[0].numpy()


def _obs_with_markers(env, steps=6):
    obs, _ = env.reset(seed=3)
    for _ in range(steps):
        obs, _, terminated, truncated, _ = env.step(0)
        assert not (terminated or truncated)
    return obs


@pytest.fixture(scope="module")
def set_model():
    env = MarsExploreEnv(map=rooms_map(), preset="map3", max_markers=16)
    return env, MaskablePPO(MarkerSetPolicy, env, seed=0, device="cpu", n_steps=32, batch_size=32)


def test_permuting_the_slots_permutes_the_logits_and_the_value_stays(set_model):
    env, model = set_model
    obs = _obs_with_markers(env)
    n = int(obs["mask"].sum())
    assert n >= 4, "the test needs several occupied slots"
    k = env.max_markers
    perm = np.r_[np.random.default_rng(0).permutation(n), np.arange(n, k)]
    rows = obs["markers"].reshape(k, -1)
    permuted = {"markers": rows[perm].ravel(), "mask": obs["mask"][perm], "robot": obs["robot"]}
    before, after = _logits(model.policy, obs), _logits(model.policy, permuted)
    np.testing.assert_allclose(after[:n], before[perm[:n]], atol=1e-5)
    assert np.ptp(before[:n]) > 1e-4, "distinct markers get distinct logits"
    values = [model.policy.predict_values({k: th.as_tensor(v)[None] for k, v in o.items()}).item()
              for o in (obs, permuted)]
    assert values[0] == pytest.approx(values[1], abs=1e-5)


def test_empty_slots_change_no_logit_of_an_occupied_one(set_model):
    env, model = set_model
    obs = _obs_with_markers(env)
    n = int(obs["mask"].sum())
    noisy = dict(obs)
    rows = obs["markers"].reshape(env.max_markers, -1).copy()
    rows[n:] = np.random.default_rng(1).uniform(-1, 1, rows[n:].shape)  # garbage in masked rows
    noisy["markers"] = rows.ravel().astype(np.float32)
    np.testing.assert_allclose(_logits(model.policy, noisy)[:n], _logits(model.policy, obs)[:n], atol=1e-5)


def test_a_finished_episode_s_observation_gives_finite_outputs(set_model):
    env, model = set_model
    space = env.observation_space
    empty = {k: np.zeros(space[k].shape, np.float32) for k in space}
    assert np.isfinite(_logits(model.policy, empty)).all()


def test_the_set_policy_trains_saves_and_loads(set_model, tmp_path):
    env, model = set_model
    model.learn(64)
    model.save(tmp_path / "m.zip")
    again = MaskablePPO.load(tmp_path / "m.zip", device="cpu")
    obs = _obs_with_markers(env)
    assert isinstance(again.policy, MarkerSetPolicy)
    np.testing.assert_allclose(_logits(again.policy, obs), _logits(model.policy, obs), atol=1e-6)


def test_shaped_and_unshaped_returns_differ_by_the_potential_terms_alone():
    gamma = 0.99
    plain = MarsExploreEnv(map=rooms_map(), preset="map3")
    shaped = MarsExploreEnv(map=rooms_map(), preset="map3", shaping_gamma=gamma)
    _, info_p = plain.reset(seed=5)
    _, info_s = shaped.reset(seed=5)
    phi = info_s["potential"]
    assert phi < 0 and phi == pytest.approx(info_p["potential"])
    discounted_gap, t, steps = 0.0, 0, 0
    while True:
        _, r_p, term_p, trunc_p, info_p = plain.step(0)
        _, r_s, term_s, trunc_s, info_s = shaped.step(0)
        assert (term_p, trunc_p, info_p["poses"]) == (term_s, trunc_s, info_s["poses"])
        phi_next = info_s["potential"]
        assert r_s - r_p == pytest.approx(gamma * phi_next - phi, abs=1e-9)
        discounted_gap += gamma**t * (r_s - r_p)
        phi, t, steps = phi_next, t + 1, steps + 1
        if term_s or trunc_s:
            break
    assert term_s and phi == 0.0 and steps > 5
    # telescoping: the discounted shaped return is the unshaped one minus phi(s0)
    assert discounted_gap == pytest.approx(-shaped.reset(seed=5)[1]["potential"], rel=1e-9)


@pytest.mark.parametrize("value", [0.0, 1.5, True, "0.9"])
def test_a_bad_shaping_gamma_is_named(value):
    with pytest.raises(ValueError, match="shaping_gamma"):
        MarsExploreEnv(map=rooms_map(), preset="map3", shaping_gamma=value)


@pytest.fixture(scope="module")
def saved_selector(tmp_path_factory, set_model):
    _, model = set_model
    path = tmp_path_factory.mktemp("selector") / "sel.zip"
    model.save(path)
    path.with_suffix(".json").write_text(json.dumps({"max_markers": 16, "observation": "v2", "marker_features": []}))
    return path


def test_the_agent_builds_the_env_its_model_reads(saved_selector):
    agent = PPOAgent(saved_selector)
    env = agent.make_env(map=rooms_map(), preset="map3")
    assert env.max_markers == 16 and env.observer.name == "v2"
    obs, info = env.reset(seed=0)
    agent.reset(env, obs, info, seed=0)
    assert env.action_masks()[agent.act(env, obs, info)]
    with pytest.raises(ValueError, match="max_markers=16"):
        agent.make_env(map=rooms_map(), max_markers=32)


@pytest.mark.parametrize("options, named", [({"max_markers": 32}, "max_markers"),
                                            ({"observation": "v1", "max_markers": 16}, "observation"),
                                            ({"max_markers": 16, "marker_features": ("path_distance",)},
                                             "marker_features")])
def test_an_env_made_otherwise_is_refused_naming_the_setting(saved_selector, options, named):
    agent = PPOAgent(saved_selector)
    env = MarsExploreEnv(map=rooms_map(), preset="map3", **options)
    obs, info = env.reset(seed=0)
    with pytest.raises(ValueError, match=f"trained with {named}="):
        agent.reset(env, obs, info, seed=0)
    with pytest.raises(ValueError, match=f"trained with {named}="):
        agent.act(env, obs, info)


def test_the_shipped_model_loads_into_a_default_env_and_its_json_says_what_it_reads():
    import gymnasium as gym

    from agents.ppo import DEFAULT_MODEL

    meta = json.loads(DEFAULT_MODEL.with_suffix(".json").read_text())
    env = gym.make("MarsExplore-v0")
    assert (meta["max_markers"], meta["observation"], meta["marker_features"]) == (
        env.unwrapped.max_markers, env.unwrapped.observer.name, [])
    model = MaskablePPO.load(DEFAULT_MODEL, env=env, device="cpu")  # SB3 checks the spaces
    assert isinstance(model.policy, MarkerSetPolicy)
    assert meta["trained_on"]["robots"] and meta["validation"]["ratio_to_rule"] < 1.0


def test_the_path_distance_model_builds_its_env_and_finishes_an_episode():
    from agents.ppo import DEFAULT_MODEL

    agent = PPOAgent(DEFAULT_MODEL.with_name("ppo_path.zip"))
    assert agent.env_options["marker_features"] == ("path_distance",)
    env = agent.make_env(map=rooms_map(), preset="map3")
    assert env.observer.features[-1] == "path_distance"
    result = agents.run_episode(agent, env, seed=0, max_steps=5000)
    assert result["terminated"] and not result["truncated"] and result["completeness"] > 99.0


def _episode_observations(env, count, seed=0):
    """Observations along an episode driven by slot 0, with their action masks."""
    obs, _ = env.reset(seed=seed)
    out = []
    for _ in range(count):
        out.append((obs, env.action_masks().copy()))
        obs, _, terminated, truncated, _ = env.step(0)
        if terminated or truncated:
            break
    return out


@pytest.mark.parametrize("which", ["fresh", "shipped"])
def test_the_frozen_actor_gives_the_eager_policy_s_logits_and_choices(set_model, which):
    from agents.ppo import DEFAULT_MODEL

    if which == "fresh":
        env, model = set_model
        policy = model.policy
    else:
        policy = MaskablePPO.load(DEFAULT_MODEL, device="cpu").policy
        env = MarsExploreEnv(map=rooms_map(), preset="map3", observation="v2", max_markers=32)
    policy.set_training_mode(False)
    frozen = policy.frozen_actor()
    seen = set()
    for obs, masks in _episode_observations(env, 40):
        n = max(1, int(obs["mask"].sum()))
        seen.add(n)
        eager = _logits(policy, obs)
        np.testing.assert_allclose(frozen.logits(obs), eager[:n], rtol=1e-5, atol=1e-4)
        assert frozen(obs, masks) == policy.greedy_slot(obs, masks) == int(np.argmax(np.where(masks, eager, -np.inf)))
    assert len(seen) >= 3, f"the episode should show several marker counts, saw {sorted(seen)}"
    space = env.observation_space
    empty = {k: np.zeros(space[k].shape, np.float32) for k in space}
    np.testing.assert_allclose(frozen.logits(empty), _logits(policy, empty)[:1], rtol=1e-5, atol=1e-4)


def test_the_kernel_computes_pre_norm_layers_and_leaves_an_unknown_layer_to_torch(set_model, tmp_path):
    env, model = set_model
    obs = _obs_with_markers(env)
    n = int(obs["mask"].sum())
    model.save(tmp_path / "copy.zip")
    policy = MaskablePPO.load(tmp_path / "copy.zip", device="cpu").policy
    policy.set_training_mode(False)
    for layer in policy.features_extractor.layers:
        layer.norm_first = True  # the other order of torch's encoder layer
    frozen = policy.frozen_actor()
    assert frozen.compiled
    np.testing.assert_allclose(frozen.logits(obs), _logits(policy, obs)[:n], rtol=1e-5, atol=1e-4)
    policy.features_extractor.layers[0].activation = th.nn.functional.gelu  # not what the kernel computes
    eager = policy.frozen_actor()
    assert not eager.compiled
    np.testing.assert_allclose(eager.logits(obs), _logits(policy, obs)[:n], rtol=1e-5, atol=1e-4)


def test_the_rollout_kernel_gives_torch_s_values_log_probs_and_actions(set_model, tmp_path):
    from stable_baselines3.common.utils import obs_as_tensor

    env, model = set_model
    model.save(tmp_path / "copy.zip")
    policy = MaskablePPO.load(tmp_path / "copy.zip", device="cpu").policy
    pairs = _episode_observations(env, 24)
    batch = {k: np.stack([obs[k] for obs, _ in pairs]) for k in pairs[0][0]}
    masks = np.stack([m for _, m in pairs])
    assert len({int(m.sum()) for m in masks}) >= 3  # several marker counts in one batch
    obs = obs_as_tensor(batch, "cpu")
    policy.set_training_mode(False)

    def both(deterministic, seed):
        out = []
        for kernel in (True, False):
            policy.rollout_kernel = kernel
            th.manual_seed(seed)
            with th.no_grad():
                out.append(policy(obs, deterministic=deterministic, action_masks=masks))
        policy.rollout_kernel = True
        return out

    for deterministic, seed in ((True, 0), (False, 1), (False, 2)):
        (a, v, lp), (a_t, v_t, lp_t) = both(deterministic, seed)
        assert th.equal(a, a_t) and masks[np.arange(len(masks)), a.numpy()].all()
        np.testing.assert_allclose(v.numpy(), v_t.numpy(), rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(lp.numpy(), lp_t.numpy(), rtol=1e-5, atol=1e-5)
    kernel = policy._kernel
    assert kernel is not None and kernel.compiled and kernel.current()
    with th.no_grad():  # what an optimiser step does: the copy is stale and is made again
        for p in policy.parameters():
            p.mul_(1.1)
    assert not kernel.current()
    (_, v, lp), (_, v_t, lp_t) = both(False, 3)
    assert policy._kernel is not kernel
    np.testing.assert_allclose(v.numpy(), v_t.numpy(), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(lp.numpy(), lp_t.numpy(), rtol=1e-5, atol=1e-5)
    wide = masks.copy()
    wide[0, -1] = True  # a mask that allows an empty slot: torch decides, as SB3 would
    with th.no_grad():
        policy(obs, action_masks=wide)
    policy.set_training_mode(True)
    with th.no_grad():
        assert policy._kernel_outputs(obs, masks) is None  # training mode: torch's pass


def test_the_frozen_actor_keeps_the_weights_it_was_made_with(set_model, tmp_path):
    env, model = set_model
    obs = _obs_with_markers(env)
    model.save(tmp_path / "copy.zip")
    policy = MaskablePPO.load(tmp_path / "copy.zip", device="cpu").policy
    frozen = policy.frozen_actor()
    before = frozen.logits(obs).copy()
    with th.no_grad():
        for p in policy.parameters():
            p.add_(0.05)
    np.testing.assert_array_equal(frozen.logits(obs), before)
    assert np.abs(policy.frozen_actor().logits(obs) - before).max() > 1e-3


def test_a_mask_from_another_step_is_named(set_model):
    env, model = set_model
    obs = dict(_obs_with_markers(env))
    obs["mask"] = np.zeros_like(obs["mask"])
    obs["mask"][:2] = 1.0
    masks = np.zeros(env.max_markers, dtype=bool)
    masks[:3] = True
    with pytest.raises(ValueError, match="different steps"):
        model.policy.frozen_actor()(obs, masks)


def _truth_by_definition(explorer, stride):
    """CriticTruth's features from their definitions: the observable free cells of the episode's
    lattice still unknown, with atan2's octants (the kernel compares instead)."""
    from mars_gym.knowledge import UNKNOWN

    mr = explorer.config.max_range
    x, y, theta = explorer.pose
    ys, xs = np.nonzero(explorer.observable)
    on = (xs % stride == stride // 2) & (ys % stride == stride // 2) & (explorer.grid[ys, xs] == UNKNOWN)
    xs, ys = xs[on], ys[on]
    ranges = np.hypot(xs + 0.5 - x, ys + 0.5 - y) / mr
    bearing = np.mod(np.arctan2(ys + 0.5 - y, xs + 0.5 - x) - theta, 2 * np.pi)
    octant = np.minimum(7, bearing // (np.pi / 4)).astype(int)
    area = float(stride) ** 2 / mr**2

    def scaled(a, cap):
        return 2.0 * min(1.0, np.log1p(a) / np.log1p(cap)) - 1.0

    near = [scaled(area * np.count_nonzero((octant == k) & (ranges < 4)), 64) for k in range(8)]
    far = [scaled(area * np.count_nonzero((octant == k) & (ranges >= 4)), 256) for k in range(8)]
    dist = ([2 * min(1, ranges.mean() / 8) - 1, 2 * min(1, ranges.min() / 8) - 1] if xs.size else [-1.0, -1.0])
    return np.array([scaled(area * xs.size, 256), *near, *far, *dist])


def test_the_critic_s_truth_follows_its_definition_and_changes_no_episode():
    from gymnasium.utils.env_checker import check_env

    from mars_gym.observation import TRUTH_FEATURES

    plain = MarsExploreEnv(map=rooms_map(), preset="map3", max_markers=16)
    told = MarsExploreEnv(map=rooms_map(), preset="map3", max_markers=16, critic_truth=True)
    assert told.observation_space["truth"].shape == (len(TRUTH_FEATURES),)
    check_env(told, skip_render_check=True)
    a, _ = plain.reset(seed=5)
    b, _ = told.reset(seed=5)
    areas, done = [], False
    while not done:
        assert set(b) == set(a) | {"truth"} and all(np.array_equal(a[k], b[k]) for k in a)
        assert told.observation_space.contains(b)
        np.testing.assert_allclose(b["truth"], _truth_by_definition(told.explorer, told.critic_truth.stride),
                                   atol=1e-5)
        areas.append(float(b["truth"][0]))
        a, _, done, truncated, info_a = plain.step(1)
        b, _, done_b, truncated_b, info_b = told.step(1)
        assert info_a["poses"] == info_b["poses"] and (done, truncated) == (done_b, truncated_b)
        done = done or truncated
    assert len(areas) > 3 and areas[0] > -0.5 and np.all(np.diff(areas) <= 1e-6)  # the unknown only shrinks


def test_the_rollout_kernel_reads_the_critic_s_truth():
    from stable_baselines3.common.utils import obs_as_tensor

    env = MarsExploreEnv(map=rooms_map(), preset="map3", max_markers=16, critic_truth=True)
    policy = MaskablePPO(MarkerSetPolicy, env, seed=1, device="cpu", n_steps=32, batch_size=32).policy
    pairs = _episode_observations(env, 16)
    batch = {k: np.stack([obs[k] for obs, _ in pairs]) for k in pairs[0][0]}
    masks = np.stack([m for _, m in pairs])
    obs = obs_as_tensor(batch, "cpu")
    policy.set_training_mode(False)
    out = []
    for kernel in (True, False):
        policy.rollout_kernel = kernel
        with th.no_grad():
            out.append(policy(obs, deterministic=True, action_masks=masks))
    assert policy._kernel is not None and policy._kernel.n_truth == batch["truth"].shape[1]
    np.testing.assert_allclose(out[0][1].numpy(), out[1][1].numpy(), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(out[0][2].numpy(), out[1][2].numpy(), rtol=1e-5, atol=1e-5)
    moved = {k: v.clone() for k, v in obs.items()}
    moved["truth"] = -moved["truth"]
    with th.no_grad():  # the value reads the truth, the actor does not
        _, values, log_prob = policy(moved, deterministic=True, action_masks=masks)
    assert not np.allclose(values.numpy(), out[0][1].numpy())
    np.testing.assert_allclose(log_prob.numpy(), out[0][2].numpy(), rtol=1e-6, atol=1e-6)


def test_a_model_given_the_critic_s_truth_keeps_its_values_and_choices(tmp_path):
    from stable_baselines3.common.utils import obs_as_tensor

    from mars_gym.training.policy import add_critic_truth

    plain = MarsExploreEnv(map=rooms_map(), preset="map3", max_markers=16)
    told = MarsExploreEnv(map=rooms_map(), preset="map3", max_markers=16, critic_truth=True)
    model = MaskablePPO(MarkerSetPolicy, plain, seed=2, device="cpu", n_steps=32, batch_size=32)
    model.learn(64)  # Adam's moments exist
    with pytest.raises(ValueError, match="has no 'truth' key"):
        add_critic_truth(model, plain.observation_space)
    pairs = _episode_observations(told, 12)
    batch = {k: np.stack([obs[k] for obs, _ in pairs]) for k in pairs[0][0]}
    masks = np.stack([m for _, m in pairs])
    obs = obs_as_tensor(batch, "cpu")

    def outputs(policy, keys):
        policy.set_training_mode(False)
        with th.no_grad():
            return policy({k: obs[k] for k in keys}, deterministic=True, action_masks=masks)

    before = outputs(model.policy, plain.observation_space.spaces)
    old_moment = next(iter(model.policy.optimizer.state_dict()["state"].values()))["exp_avg"].clone()
    add_critic_truth(model, told.observation_space)
    after = outputs(model.policy, told.observation_space.spaces)
    assert th.equal(before[0], after[0])
    np.testing.assert_allclose(after[1].numpy(), before[1].numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(after[2].numpy(), before[2].numpy(), rtol=1e-5, atol=1e-6)
    first = model.policy.optimizer.state_dict()["state"][0]["exp_avg"]
    assert th.equal(first, old_moment)  # the moments went with their parameters
    with pytest.raises(ValueError, match="reads the truth already"):
        add_critic_truth(model, told.observation_space)
    model.set_env(told)
    model.learn(32, reset_num_timesteps=False)  # it trains on, and saves and loads with the new space
    model.save(tmp_path / "told.zip")
    assert MaskablePPO.load(tmp_path / "told.zip", env=told, device="cpu").policy.features_extractor.n_truth
    (tmp_path / "told.json").write_text(json.dumps({"max_markers": 16, "observation": "v2", "marker_features": []}))
    for deterministic in (True, False):  # the agent's env need not give the critic's key
        agent = PPOAgent(tmp_path / "told.zip", deterministic=deterministic, seed=0)
        env = agent.make_env(map=rooms_map(), preset="map3")
        obs, info = env.reset(seed=0)
        agent.reset(env, obs, info, seed=0)
        assert "truth" not in obs and env.action_masks()[agent.act(env, obs, info)]
