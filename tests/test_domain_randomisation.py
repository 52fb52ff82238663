"""Domain randomisation (issue 25, item 3): a robot and a map drawn at every training episode."""

import numpy as np
import pytest
import yaml

from mars_gym.config import PRESETS
from mars_gym.training.domain_randomisation import BASE_SIZES, DomainRandomisation, RandomisedEnv

ENV = {"observation": "v2", "max_markers": 16, "action_type": "slot", "completion_check": True}


def test_a_draw_lies_between_the_presets_either_side_and_grows_with_its_map():
    domain = DomainRandomisation(presets=("map2", "map1"), speed=(1.0, 1.0), size_scale=(1.0, 1.0))
    rng = np.random.default_rng(0)
    draws = [domain.draw(rng) for _ in range(300)]
    lo, hi = PRESETS["map2"], PRESETS["map1"]
    for d in draws:
        r = d["robot"]
        assert lo.max_range <= r["max_range"] <= hi.max_range
        assert lo.obstacle_dist <= r["obstacle_dist"] <= hi.obstacle_dist
        assert lo.radius <= r["radius"] < r["obstacle_dist"]
        assert lo.m2p - 1e-9 <= r["m2p"] <= hi.m2p + 1e-9  # speed 1: the interpolated m2p itself
        assert BASE_SIZES["map2"] <= d["size"] <= BASE_SIZES["map1"]
        assert d["style"] == d["preset"]
    # one point on the chain sets range, speed and size alike (the range rounded to whole pixels)
    ranges = [d["robot"]["max_range"] for d in draws]
    assert np.corrcoef(ranges, [d["size"][0] for d in draws])[0, 1] > 0.99
    assert np.corrcoef(ranges, [d["robot"]["m2p"] for d in draws])[0, 1] > 0.99
    # the nearer preset gives the style: both halves of the chain are drawn
    assert {d["preset"] for d in draws} == {"map2", "map1"}
    assert min(d["robot"]["max_range"] for d in draws) < 80 and max(d["robot"]["max_range"] for d in draws) > 135


def test_the_default_domain_spans_every_validation_robot_and_is_the_seed_s():
    domain = DomainRandomisation()
    draws = [domain.draw(np.random.default_rng(s)) for s in range(400)]
    ranges = [d["robot"]["max_range"] for d in draws]
    speeds = [d["robot"]["m2p"] for d in draws]
    assert min(ranges) <= 28 and max(ranges) >= 140
    assert min(speeds) < 6 and max(speeds) == pytest.approx(30.0)  # the map3 robot's own speed, the cap
    assert all(d["robot"]["m2p"] <= 30.0 for d in draws)
    assert {d["family"] for d in draws} == {"bsp", "office", "warehouse", "cave"}
    assert all(0 <= d["seed"] < 100_000 for d in draws)
    assert domain.draw(np.random.default_rng(7)) == domain.draw(np.random.default_rng(7))


@pytest.mark.parametrize("kwargs, named", [({"presets": ("map3",)}, "two robot presets"),
                                           ({"presets": ("map3", "map9")}, "map9"),
                                           ({"speed": (2.0, 1.0)}, "speed"),
                                           ({"size_scale": (0.0, 1.0)}, "size_scale"),
                                           ({"max_m2p": -1}, "max_m2p"),
                                           ({"families": ("maze",)}, "maze")])
def test_a_bad_domain_is_named(kwargs, named):
    with pytest.raises(ValueError, match=named):
        DomainRandomisation(**kwargs)


def test_a_randomised_env_draws_a_robot_per_episode_and_repeats_from_its_seed():
    domain = DomainRandomisation(presets=("map3", "map2"), size_scale=(0.5, 0.5))  # small maps: a fast test
    env = RandomisedEnv(domain, **ENV)
    obs, _ = env.reset(seed=11)
    first = env.episode
    assert env.observation_space.contains(obs)
    assert env.unwrapped.env.config.max_range == first["robot"]["max_range"]
    assert env.unwrapped.env.explorer.world.height == first["size"][0]
    again = RandomisedEnv(domain, **ENV)
    obs2, _ = again.reset(seed=11)
    assert again.episode == first
    for key in obs:
        np.testing.assert_array_equal(obs[key], obs2[key])
    robots = set()
    for seed in range(12, 18):
        env.reset(seed=seed)
        robots.add(env.episode["robot"]["max_range"])
    assert len(robots) >= 4
    steps, done = 0, False
    while not done and steps < 400:  # the slots the env allows, to the episode's end
        obs, reward, term, trunc, info = env.step(int(np.flatnonzero(env.action_masks())[0]))
        assert env.observation_space.contains(obs) and np.isfinite(reward)
        done, steps = term or trunc, steps + 1
    assert done, "an episode on a small map ends within 400 decisions"


def test_a_randomised_env_passes_gymnasium_s_checker():
    from gymnasium.utils.env_checker import check_env

    domain = DomainRandomisation(presets=("map3", "map2"), size_scale=(0.5, 0.5))
    check_env(RandomisedEnv(domain, **ENV), skip_render_check=True)


def test_a_domain_belongs_to_later_training_stages_only(tmp_path):
    from mars_gym.training.config import env_kwargs, load_config, stages

    base = {"curriculum": [{"timesteps": 64, "envs": [{}, {}]},
                           {"timesteps": 64, "envs": [{"domain": True}, {"domain": {"speed": [1, 2]}}]}],
            "validation": {"sets": [{}]}}
    config = tmp_path / "dr.yaml"
    config.write_text(yaml.safe_dump(base))
    cfg = load_config(config)
    kinds = [type(env_kwargs(cfg, env).get("domain")).__name__ for env in stages(cfg)[1][2]]
    assert kinds == ["DomainRandomisation"] * 4  # 2 entries x 2 workers
    assert env_kwargs(cfg, stages(cfg)[1][2][2])["domain"].speed == (1.0, 2.0)
    for bad, named in (({**base, "curriculum": [{"timesteps": 64, "envs": [{"domain": True}, {}]}]},
                        r"curriculum\[0\].envs"),
                       ({**base, "validation": {"sets": [{"domain": True}]}}, r"validation.sets\[0\]"),
                       ({**base, "curriculum": [base["curriculum"][0],
                                                {"timesteps": 64, "envs": [{"domain": {"m2p": [1, 2]}}, {}]}]},
                        "domain.m2p")):
        config.write_text(yaml.safe_dump(bad))
        with pytest.raises(ValueError, match=named):
            load_config(config)


@pytest.mark.slow  # a training run in a subprocess
def test_a_run_with_a_domain_stage_trains_and_its_model_records_the_domain(tmp_path):
    import json
    import subprocess
    import sys
    from pathlib import Path

    small = {"presets": ["map3", "map2"], "size_scale": [0.5, 0.5]}
    config = tmp_path / "dr.yaml"
    config.write_text(yaml.safe_dump({
        "env": {"size": [100, 140], "families": ["office", "cave"], "max_markers": 8},
        "curriculum": [{"timesteps": 64, "envs": [{}, {}]},
                       {"timesteps": 128, "envs": [{"domain": small}, {"domain": small}]}],
        "warm_start": {"episodes": 1, "dagger_rounds": 0, "dagger_episodes": 1, "epochs": 1, "value_episodes": 1,
                       "value_epochs": 1},
        "validation": {"map_seeds": [900000, 900001], "start_seeds": 1, "freq": 64, "sets": [{}]},
        "checkpoint_freq": 64, "ppo": {"n_steps": 16, "batch_size": 64, "n_epochs": 1}}))
    run, export = tmp_path / "run", tmp_path / "model" / "m.zip"
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, str(root / "train" / "train.py"), "--config", str(config), "--run", str(run),
                          "--export", str(export), "--no-progress"], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "stage 2/2" in out.stdout
    robots = json.loads(export.with_suffix(".json").read_text())["trained_on"]["robots"]
    assert {"domain": small, "sensor": "ideal", "pose": "exact", "movers": "static"} in robots


def test_a_domain_may_draw_the_floor_plan_families():
    # PLAN_FAMILIES are opt-in: named, they are what the domain draws, on robots between its presets
    domain = DomainRandomisation(presets=("map3", "map2"), size_scale=(0.5, 0.5), families=("house", "dungeon"))
    draws = [domain.draw(np.random.default_rng(s)) for s in range(20)]
    assert {d["family"] for d in draws} == {"house", "dungeon"}
    env = RandomisedEnv(domain, **ENV)
    obs, _ = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    assert env.unwrapped.env.explorer.world.name.startswith(env.episode["family"])
