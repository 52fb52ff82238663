"""A tiny end-to-end training run: warm start, curriculum, validation, export; resume after a kill;
the ppo agent obeys masks."""

import csv
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

import agents
from agents.ppo import PPOAgent
from mars_gym.envs import MarsExploreEnv

ROOT = Path(__file__).resolve().parents[1]


TINY = {
    "env": {"size": [100, 140], "families": ["office", "cave"], "max_markers": 8},
    "curriculum": [{"timesteps": 256, "envs": [{}, {}]},
                   {"timesteps": 128, "learning_rate": 5.0e-5, "envs": [{"size": [110, 150]}, {"robot": {"m2p": 10}}]}],
    "warm_start": {"episodes": 1, "dagger_rounds": 1, "dagger_episodes": 1, "epochs": 1, "value_episodes": 1,
                   "value_epochs": 2},
    "validation": {"map_seeds": [900000, 900001], "start_seeds": 1, "freq": 128,
                   "sets": [{}, {"sensor": "lds01", "robot": {"m2p": 10}}]},
    "checkpoint_freq": 64,
    "ppo": {"n_steps": 16, "batch_size": 64, "n_epochs": 1},  # 2 workers per entry: 64 steps a rollout
}


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("train")
    config = tmp / "tiny.yaml"
    config.write_text(yaml.safe_dump(TINY))
    run = tmp / "run"
    export = tmp / "model" / "ppo_selector.zip"
    cmd = [sys.executable, str(ROOT / "train" / "train.py"), "--config", str(config), "--run", str(run),
           "--export", str(export), "--no-progress"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "decisions/s" in out.stdout and "simulated poses/s" in out.stdout
    return run, export, cmd, out


@pytest.mark.slow  # a training run in a subprocess
def test_training_writes_a_run_folder(tiny_model):
    run, export, _, out = tiny_model
    for name in ("config.yaml", "warm_start.zip", "warm_start.json", "model.zip", "best_model.zip",
                 "validation.csv", "validation_baseline.json", "train_time.json"):
        assert (run / name).is_file(), name
    assert list((run / "checkpoints").glob("ppo_*_steps.zip"))
    assert "stage 1/2" in out.stdout and "stage 2/2" in out.stdout
    warm = json.loads((run / "warm_start.json").read_text())
    assert [r["driver"] for r in warm["rounds"]] == ["ttr", "policy"] and warm["value"]["samples"] > 0
    assert warm["rounds"][1]["labels_total"] > warm["rounds"][0]["labels"]
    rows = list(csv.DictReader((run / "validation.csv").open()))
    steps = [int(r["timesteps"]) for r in rows]
    assert steps[0] == 0 and steps[-1] == 384 and steps == sorted(set(steps))
    assert all(int(r["episodes"]) == 4 for r in rows) and rows[0]["best"] == "1"
    assert all(len(r["set_ratios"].split(";")) == 2 for r in rows)  # a ratio per validation set
    baseline = json.loads((run / "validation_baseline.json").read_text())
    assert len(baseline) == 4 and {b["agent"] for b in baseline} == {"ttr"}
    assert [b["set"] for b in baseline] == [0, 0, 1, 1]
    meta = json.loads(export.with_suffix(".json").read_text())
    assert meta["max_markers"] == 8 and meta["observation"] == "v2"
    assert {"preset": "map3", "robot": {"m2p": 10}, "sensor": "ideal", "pose": "exact",
            "movers": "static"} in meta["trained_on"]["robots"]
    assert meta["validation"]["sensor"] == "ideal" and meta["validation"]["pose"] == "exact"
    assert meta["validation"]["sets"] == TINY["validation"]["sets"]
    assert [110, 150] in meta["trained_on"]["sizes"]
    from sb3_contrib import MaskablePPO

    final = MaskablePPO.load(run / "model.zip", device="cpu")  # the last stage ran at its own rate
    assert final.learning_rate == 5.0e-5 and final.lr_schedule(1.0) == 5.0e-5


@pytest.mark.slow  # a training run in a subprocess
def test_a_killed_run_resumes_from_its_last_checkpoint(tmp_path):
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(TINY))
    run = tmp_path / "run"
    cmd = [sys.executable, str(ROOT / "train" / "train.py"), "--config", str(config), "--run", str(run),
           "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while not list((run / "checkpoints").glob("ppo_*_steps.zip")) and time.monotonic() < deadline:
        assert proc.poll() is None, "the run ended before its first checkpoint"
        time.sleep(0.2)
    proc.kill()
    proc.wait()
    assert not (run / "model.zip").exists()
    refused = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert refused.returncode == 2 and "--resume" in refused.stderr
    again = subprocess.run([*cmd[:2], "--run", str(run), "--resume", "--no-progress"], capture_output=True,
                           text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "resuming from" in again.stdout
    assert json.loads((run / "train_time.json").read_text())["timesteps"] == 384
    steps = [int(r["timesteps"]) for r in csv.DictReader((run / "validation.csv").open())]
    assert steps == sorted(set(steps)) and steps[-1] == 384


@pytest.mark.slow  # the tiny run's checkpoint
def test_a_checkpoint_goes_on_under_the_configs_seed_not_the_one_saved_in_it(tiny_model):
    from mars_gym.training.config import load_config
    from mars_gym.training.train import load_checkpoint

    run = tiny_model[0]
    checkpoint = sorted((run / "checkpoints").glob("ppo_*_steps.zip"))[0]
    cfg = load_config(run / "config.yaml", saved_run=True)
    assert load_checkpoint(checkpoint, None, cfg).seed == cfg["seed"] == 0
    # a run folder started from another run's checkpoint (the A/B recipe of docs/ppo.md) draws its own
    reseeded = load_checkpoint(checkpoint, None, {**cfg, "seed": 5, "ppo": {**cfg["ppo"], "n_epochs": 3}})
    assert reseeded.seed == 5 and reseeded.n_epochs == 3


@pytest.mark.slow  # a training run in a subprocess
def test_ppo_agent_reloads_evaluates_and_never_picks_a_masked_marker(tiny_model):
    _, export, _, _ = tiny_model
    agent = PPOAgent(export, seed=0)
    env = MarsExploreEnv(map=np.pad(np.full((90, 130), 255, np.uint8), 5), preset="map3", **agent.env_options)
    obs, info = env.reset(seed=0)
    for _ in range(200):
        action = agent.act(env, obs, info)
        assert env.action_masks()[action]
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    result = agents.run_episode(PPOAgent(export, seed=1), env, seed=1)
    assert result["poses"] > 0 and result["completeness"] > 50.0


@pytest.mark.slow  # a training run in a subprocess, then validation in spawned processes
def test_validation_in_two_processes_is_validation_in_one(tiny_model):
    from sb3_contrib import MaskablePPO

    from mars_gym.training.config import load_config
    from mars_gym.training.validation import validate, validation_baseline

    run, _, _, _ = tiny_model
    cfg = load_config(run / "config.yaml", saved_run=True)
    baseline = validation_baseline(cfg, run)
    model = MaskablePPO.load(run / "model.zip", device="cpu")
    one, two = (validate(model.policy, cfg, baseline, processes=n) for n in (1, 2))
    del one["seconds"], two["seconds"]
    assert one == two and one["episodes"] == len(baseline) == 4


def test_a_run_with_extra_marker_features_runs_its_rule_without_them(tmp_path):
    from mars_gym.training.config import load_config
    from mars_gym.training.validation import validation_env

    config = tmp_path / "extra.yaml"
    config.write_text(yaml.safe_dump({**TINY, "env": {**TINY["env"], "marker_features": ["path_distance"]}}))
    cfg = load_config(config)
    rule = validation_env(cfg, "office", 900000, **agents.make("ttr").env_options)  # the baseline's env
    policy = validation_env(cfg, "office", 900000)
    assert rule.unwrapped.observer.name == "none"
    assert policy.unwrapped.observer.features[-1] == "path_distance"
    assert policy.observation_space["markers"].shape == (8 * policy.unwrapped.observer.n_features,)


def test_tasks_in_processes_come_back_in_their_order():
    from mars_gym.training.validation import in_processes

    tasks = [(2, i) for i in range(7)]
    assert in_processes(pow, tasks, 2, costs=[i % 3 for i in range(7)]) == [2 ** i for i in range(7)]
    assert in_processes(pow, tasks, 1) == [2 ** i for i in range(7)]


def test_missing_model_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="no model at"):
        agents.make("ppo", model_path=tmp_path / "nothing.zip")


def test_a_run_goes_on_only_under_its_own_config_or_one_with_stages_appended():
    from mars_gym.training.config import resume_problem

    saved = {"env": {"max_markers": 8}, "ppo": {"gamma": 0.99}, "curriculum": [{"timesteps": 10, "envs": [{}]}]}
    longer = {**saved, "curriculum": saved["curriculum"] + [{"timesteps": 5, "envs": [{"size": [90, 90]}]}]}
    assert resume_problem(saved, saved) is None and resume_problem(saved, longer) is None
    assert "'ppo'" in resume_problem(saved, {**saved, "ppo": {"gamma": 0.9}})
    changed = {**saved, "curriculum": [{"timesteps": 20, "envs": [{}]}]}
    assert "changes the run's stages" in resume_problem(saved, changed)


def test_training_takes_the_sensor_and_pose_and_the_model_records_them(tmp_path):
    from mars_gym.training.config import env_kwargs, load_config, resume_problem
    from mars_gym.training.train import main

    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(TINY))
    cfg = load_config(config, env_overrides={"sensor": "lds01", "pose": "matched"})
    kwargs = env_kwargs(cfg)
    assert kwargs["sensor"] == "lds01" and kwargs["pose"] == "matched"
    env = MarsExploreEnv(**{**kwargs, "map": "map3"})
    env.reset(seed=0)
    assert env.explorer.realism and env.explorer.pose_config.mode == "matched"
    assert env_kwargs(load_config(config))["sensor"] == "ideal"  # the default: the paper's robot
    # a run saved before the settings existed ran the ideal robot and may go on under the defaults
    old = yaml.safe_load(yaml.safe_dump(load_config(config)))
    for key in ("sensor", "pose"):
        del old["env"][key]
    assert resume_problem(old, load_config(config)) is None
    assert "'env'" in resume_problem(old, cfg)
    with pytest.raises(SystemExit):  # an unknown preset is refused by the command line, before any work
        main(["--config", str(config), "--run", str(tmp_path / "run"), "--sensor", "nope"])
    assert not (tmp_path / "run").exists()


def test_a_run_made_before_the_speed_settings_resumes_as_it_ran(tmp_path):
    from mars_gym.training.config import OLD_DEFAULTS, load_config, resume_problem, stages

    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(TINY))
    new = load_config(config)
    assert new["workers_per_entry"] == 2 and len(stages(new)[0][2]) == 2 * len(TINY["curriculum"][0]["envs"])
    old = yaml.safe_load(yaml.safe_dump(new))
    del old["workers_per_entry"], old["torch_threads"], old["validation"]["sets"]  # what such a run saved
    del old["env_processes"], old["rollouts"]
    del old["env"]["reward_unit"]
    old["env"]["reward_scale"] = 1000.0
    assert set(OLD_DEFAULTS) == {"rollouts", "workers_per_entry", "torch_threads", "validation", "env"}
    saved = tmp_path / "config.yaml"
    saved.write_text(yaml.safe_dump(old))
    as_saved = load_config(saved, saved_run=True)  # what train.py --resume reads from the run folder
    assert as_saved["workers_per_entry"] == 1 and as_saved["torch_threads"] == {"collect": 1, "update": 1}
    assert as_saved["rollouts"] == "lockstep" and new["rollouts"] == "workers"  # SB3's own collection, as it ran
    assert as_saved["validation"]["sets"] == [{}]  # the base env alone, as it validated
    assert (as_saved["env"]["reward_unit"], as_saved["env"]["reward_scale"]) == ("pose", 1000.0)  # rewards in poses
    assert resume_problem(old, as_saved) is None
    assert "the run was made with another" in resume_problem(old, new)
    # the processes the envs step in change no episode: a run resumes under any number of them
    assert as_saved["env_processes"] == "auto"
    assert resume_problem(as_saved, {**as_saved, "env_processes": 1}) is None
    # where the actions' draws come from changes the episodes: a run keeps its way of collecting
    assert "'rollouts'" in resume_problem(as_saved, {**as_saved, "rollouts": "workers"})


@pytest.mark.parametrize("key, value, named", [("workers_per_entry", 0, "workers_per_entry"),
                                               ("env_processes", 0, "'env_processes' must be auto or an integer"),
                                               ("env_processes", "many", "'env_processes' must be auto"),
                                               ("rollouts", "async", "'rollouts' must be one of"),
                                               ("torch_threads", {"learn": 2}, "torch_threads.learn"),
                                               ("torch_threads", {"collect": 1, "update": 0}, "torch_threads.update")])
def test_bad_speed_settings_are_named(tmp_path, key, value, named):
    from mars_gym.training.config import load_config

    config = tmp_path / "bad.yaml"
    config.write_text(yaml.safe_dump({**TINY, key: value}))
    with pytest.raises(ValueError, match=named):
        load_config(config)


def test_the_observed_masks_are_the_workers_own(tmp_path):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from mars_gym.training.config import env_kwargs, load_config, stages
    from mars_gym.training.environments import ObservedActionMasks, make_env_fn

    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(TINY))
    cfg = load_config(config)
    envs = stages(cfg)[0][2]
    inner = DummyVecEnv([make_env_fn(env_kwargs(cfg, env), rank, 5) for rank, env in enumerate(envs)])
    venv = ObservedActionMasks(inner)
    venv.reset()
    rng = np.random.default_rng(0)
    seen_counts, dones = set(), 0
    for _ in range(400):
        ours = np.stack(venv.env_method("action_masks"))
        theirs = np.stack(inner.env_method("action_masks"))
        np.testing.assert_array_equal(ours, theirs)
        seen_counts.update(int(m.sum()) for m in ours)
        actions = [int(rng.choice(np.flatnonzero(m))) for m in ours]
        _, _, done, _ = venv.step(np.array(actions))
        dones += int(done.sum())
    assert dones >= 1, "the test should cross an episode's end (the reset's masks)"
    assert len(seen_counts) >= 3
    assert venv.env_method("get_wrapper_attr", "max_markers") == inner.env_method("get_wrapper_attr", "max_markers")


def test_an_adaptive_stage_draws_more_of_the_sets_validation_says_it_loses(tmp_path):
    from mars_gym.training.config import LOSS_WEIGHT_POWER, load_config, validation_weighted_envs, worker_env

    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump({**TINY, "curriculum": TINY["curriculum"] + [{"timesteps": 64,
                                                                                   "envs": "validation"}]}))
    cfg = load_config(config)
    sets = [worker_env(cfg, e) for e in cfg["validation"]["sets"]]
    draws = [validation_weighted_envs(cfg, [0.8, 1.3], seed) for seed in range(2000)]
    assert all(len(d) == 2 * 2 for d in draws)  # the first stage's 2 entries, 2 workers each
    share = np.mean([env == sets[1] for d in draws for env in d])
    expected = 1.3 ** LOSS_WEIGHT_POWER / (0.8 ** LOSS_WEIGHT_POWER + 1.3 ** LOSS_WEIGHT_POWER)
    assert abs(share - expected) < 0.03 and share > 0.8
    assert validation_weighted_envs(cfg, [0.8, 1.3], 7) == validation_weighted_envs(cfg, [0.8, 1.3], 7)
    uniform = np.mean([env == sets[1] for s in range(2000) for env in validation_weighted_envs(cfg, None, s)])
    assert abs(uniform - 0.5) < 0.03
    first = tmp_path / "first.yaml"
    first.write_text(yaml.safe_dump({**TINY, "curriculum": [{"timesteps": 64, "envs": "validation"}]}))
    with pytest.raises(ValueError, match=r"curriculum\[0\].envs"):
        load_config(first)


@pytest.mark.slow  # a training run in a subprocess
def test_a_run_with_an_adaptive_stage_redraws_its_workers_at_each_validation(tmp_path):
    config = tmp_path / "adaptive.yaml"
    config.write_text(yaml.safe_dump({**TINY, "curriculum": [{"timesteps": 64, "envs": [{}, {}]},
                                                             {"timesteps": 128, "envs": "validation"}],
                                      "validation": {**TINY["validation"], "freq": 64}}))
    run = tmp_path / "run"
    out = subprocess.run([sys.executable, str(ROOT / "train" / "train.py"), "--config", str(config), "--run",
                          str(run), "--no-progress"], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.count("workers drawn from validation") == 2, out.stdout
    steps = [int(r["timesteps"]) for r in csv.DictReader((run / "validation.csv").open())]
    assert steps == [0, 64, 128, 192]


def test_the_all_robots_config_loads_and_ends_at_a_lower_learning_rate():
    from mars_gym.training.config import is_adaptive, load_config, stage_learning_rate, stages

    cfg = load_config(ROOT / "train" / "ppo_all_robots.yaml")
    assert not any(is_adaptive(stage) for stage in cfg["curriculum"])
    assert stage_learning_rate(cfg, 2) < stage_learning_rate(cfg, 1) == cfg["ppo"]["learning_rate"]
    assert cfg["curriculum"][2]["envs"] == cfg["curriculum"][1]["envs"]  # the same workers, fine-tuned
    from mars_gym.training.domain_randomisation import domain_from_table

    fixed = {(e["preset"], e["sensor"]) for _, _, envs in stages(cfg)[:-1] for e in envs if not e.get("domain")}
    drawn = [e for _, _, envs in stages(cfg)[:-1] for e in envs if e.get("domain")]
    assert ("map3", "ideal") in fixed and {e["sensor"] for e in drawn} == {"ideal", "lds01"}
    for e in drawn:  # the domain spans the three robots of Table 3
        assert domain_from_table(e["domain"], e["families"], range(1)).presets == ("map3", "map2", "map1")


@pytest.mark.parametrize("name, shared", [("ppo_plans.yaml", 2), ("ppo_plans_domain.yaml", 1)])
def test_the_floor_plan_configs_resume_the_all_robots_run_and_validate_on_plans(name, shared):
    # each goes on from a checkpoint of ppo_all_robots.yaml's run (200,352 or 100,352 steps): the
    # stages before it must be that run's; their validation holds its eight sets and two of floor plans
    from mars_gym.mapgen import PLAN_FAMILIES
    from mars_gym.training.config import load_config, stages, validation_sets

    plans, base = load_config(ROOT / "train" / name), load_config(ROOT / "train" / "ppo_all_robots.yaml")
    assert stages(plans)[:shared] == stages(base)[:shared] and stages(plans)[shared] != stages(base)[shared]
    drawn = {f for e in stages(plans)[shared][2] if e.get("domain") for f in e["families"]}
    assert set(PLAN_FAMILIES) <= drawn
    sets = validation_sets(plans)
    assert sets[:8] == validation_sets(base) and all(set(s["families"]) == set(PLAN_FAMILIES) for s in sets[8:])


def test_a_baseline_of_other_episodes_is_named(tmp_path):
    from mars_gym.training.config import load_config
    from mars_gym.training.validation import validation_baseline

    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(TINY))
    (tmp_path / "validation_baseline.json").write_text(json.dumps(
        [{"family": "office", "map_seed": 900000, "start": 0, "agent": "ttr", "poses": 10, "completeness": 99.0}]))
    with pytest.raises(ValueError, match="other validation episodes"):
        validation_baseline(load_config(config), tmp_path)


def test_the_learning_curve_draws_each_validation_set_by_its_name(tmp_path):
    pytest.importorskip("matplotlib")
    from mars_gym.training import plot_curve

    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text(yaml.safe_dump({"validation": {"sets": [
        {}, {"preset": "map1", "robot": {"m2p": 30}}, {"sensor": "lds01"}]}}))
    header = "timesteps,ratio,worst,wins,episodes,truncated,completeness_gap,decisions,poses,seconds,best,set_ratios"
    (run / "validation.csv").write_text(f"{header}\n0,0.95,1.3,5,12,0,0.0,100,1000,1.0,1,0.9;1.1;0.85\n"
                                        f"1000,0.91,1.2,7,12,0,0.0,100,1000,1.0,1,0.8;1.05;0.9\n")
    assert plot_curve._set_names(run) == ["0: base", "1: map1 robot m2p=30", "2: lds01"]
    assert plot_curve._set_ratios({"set_ratios": "0.8;1.05;0.9"}) == [0.8, 1.05, 0.9]
    assert plot_curve._set_ratios({}) == []  # a run from before the sets
    out = tmp_path / "curve.png"
    assert plot_curve.main([str(run), "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from PIL import Image

    assert Image.open(out).size[0] > 1500  # three panels, not two


def test_profile_times_the_workers_of_the_stage_it_is_given(tmp_path, capsys, monkeypatch):
    # stage 2 of TINY (another size, another robot): its entries are the workers made and timed
    from mars_gym.training import environments, profile

    made = []
    original = environments.make_vec_env
    monkeypatch.setattr(environments, "make_vec_env",
                        lambda cfg, envs, seed: made.append(envs) or original(cfg, envs, seed))
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump({**TINY, "workers_per_entry": 1}))
    assert profile.main(["--workers", "--config", str(config), "--stage", "2", "--steps", "16"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("stage 2: ")
    assert ", 2 workers in 2 processes, rollouts workers, rollout 32 (16 per worker)" in out
    (envs,) = made
    assert [e["size"] for e in envs] == [[110, 150], [100, 140]] and envs[1]["robot"] == {"m2p": 10}


@pytest.mark.slow  # two warm starts
def test_the_warm_start_is_the_same_from_the_same_seed(tmp_path):
    import torch as th

    from mars_gym.training.config import load_config, policy_kwargs, stages
    from mars_gym.training.environments import make_vec_env
    from mars_gym.training.policy import MarkerSetPolicy
    from mars_gym.training.rollouts import WorkerRolloutPPO
    from mars_gym.training.warm_start import warm_start

    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump({**TINY, "warm_start": {**TINY["warm_start"], "episodes": 2}}))
    cfg = load_config(config)
    reports, weights = [], []
    for name in ("a", "b"):
        venv = make_vec_env(cfg, stages(cfg)[0][2], 0)
        model = WorkerRolloutPPO(MarkerSetPolicy, venv, seed=0, device="cpu", policy_kwargs=policy_kwargs(cfg),
                                 **cfg["ppo"])
        (tmp_path / name).mkdir()
        report = warm_start(model, cfg, tmp_path / name, 0)
        venv.close()
        reports.append([{k: v for k, v in r.items() if k != "seconds"} for r in report["rounds"]]
                       + [{k: v for k, v in report["value"].items() if k != "seconds"}])
        weights.append(th.cat([p.detach().flatten() for p in model.policy.parameters()]))
    assert reports[0] == reports[1] and reports[0][0]["labels"] > 0
    assert th.equal(weights[0], weights[1])


def test_the_path_distance_config_loads_from_a_path_given_as_a_string():
    from mars_gym.training.config import load_config, stages

    cfg = load_config(str(ROOT / "train" / "ppo_path.yaml"))
    assert cfg["env"]["marker_features"] == ["path_distance"]
    assert any("house" in env.get("families", ()) for _, _, envs in stages(cfg) for env in envs)
    with pytest.raises(ValueError, match="no config file"):
        load_config(str(ROOT / "train" / "no_such.yaml"))
