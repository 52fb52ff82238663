"""Train the learned marker selector: MaskablePPO (sb3-contrib) with ``MarkerSetPolicy``.

    python train/train.py [--config CONFIG.yaml] [--run runs/ppo] [--resume]
                          [--export agents/models/ppo_selector.zip] [--sensor lds01] [--pose matched]
                          [--movers office]
    mars-gym-train ...    (the same, installed as a console script)

On generated maps only:

1. **Warm start** (``warm_start``): behaviour cloning of a scripted rule (``ttr``), DAgger rounds
   in which the cloned policy drives and the rule relabels what it saw, then the critic fitted to
   the Monte Carlo returns of the cloned policy. Saved as ``warm_start.zip``.
2. **MaskablePPO** through the ``curriculum``: stages of env steps, each with one env per worker
   (families, map sizes, robots). Checkpoints every ``checkpoint_freq`` steps.
3. **Validation** (``validation``): every ``freq`` steps the greedy policy runs the same paired
   episodes as the rule (generated maps that training never draws); the geometric-mean ratio of
   poses picks ``best_model.zip``. ``validation.csv`` holds the curve.

The run folder (``run_folder``) holds config.yaml, warm_start.zip/.json, checkpoints/,
validation.csv, validation_baseline.json, best_model.zip, model.zip, train_time.json and tb/.
``--resume`` goes on from the newest checkpoint (or from the warm start) in the stage it belongs
to, so a run longer than a session finishes over several. It prints decisions/s and simulated
poses/s.

This file keeps the command line and the stage loop, as rl-zoo's ``train.py`` does over its
experiment manager; the parts live beside it: ``config`` (the config, its checks and the env
keywords it describes), ``environments`` (the workers), ``warm_start``, ``validation``,
``callbacks`` and ``run_folder``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import yaml

from mars_gym import __version__
from mars_gym.files import check_writable, write_atomic
from mars_gym.movers import mover_names
from mars_gym.odometry import pose_names
from mars_gym.sensor import sensor_names

from .config import (
    DEFAULT_CONFIG,
    is_adaptive,
    load_config,
    policy_kwargs,
    resume_problem,
    stage_learning_rate,
    stages,
    validation_sets,
    validation_weighted_envs,
)
from .environments import make_vec_env
from .run_folder import add_train_time, checkpoint_steps, export, latest_checkpoint, save_checkpoint, save_model
from .validation import read_validation, run_validation, validation_baseline
from .warm_start import warm_start

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="train.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--config", default=None,
                        help="YAML; the keys it gives replace those of the shipped ppo.yaml (default: "
                             "that file; with --resume, the run's config.yaml)")
    parser.add_argument("--run", default="runs/ppo", help="run folder")
    parser.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in --run")
    parser.add_argument("--export", default=None, help="copy the best model here when done")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--sensor", default=None, choices=sensor_names(),
                        help="the LiDAR of every worker (sets env.sensor; docs/realism.md)")
    parser.add_argument("--pose", default=None, choices=pose_names(),
                        help="how every worker knows its pose (sets env.pose)")
    parser.add_argument("--movers", default=None, choices=mover_names(),
                        help="people walking through every worker's maps (sets env.movers; docs/movers.md)")
    args = parser.parse_args(argv)

    run = Path(args.run)
    started = (run / "warm_start.zip").is_file() or latest_checkpoint(run) is not None
    if args.resume and not started and not (run / "config.yaml").is_file():
        print(f"error: --resume: nothing to resume in {run} (no config.yaml, warm start or checkpoint); "
              "check --run, or start a run without --resume", file=sys.stderr)
        return 2
    try:  # every output is checked before any work
        check_writable(run, "--run", folder=True)
        if args.export:
            check_writable(args.export, "--export")
            if Path(args.export).suffix != ".zip":
                raise ValueError(f"--export {args.export!r}: a model is a .zip (its settings go beside it as .json)")
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    config = args.config
    if config is None:
        config = run / "config.yaml" if args.resume and (run / "config.yaml").is_file() else DEFAULT_CONFIG
    try:
        cfg = load_config(Path(config), env_overrides={k: v for k, v in (("sensor", args.sensor),
                                                                         ("pose", args.pose),
                                                                         ("movers", args.movers)) if v is not None},
                          saved_run=Path(config) == run / "config.yaml")
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if started and not args.resume:
        print(f"error: {run} holds a started run; pass --resume to go on, or choose another --run", file=sys.stderr)
        return 2
    if args.resume and (run / "config.yaml").is_file():
        problem = resume_problem(yaml.safe_load((run / "config.yaml").read_text()), cfg)
        if problem:
            print(f"error: {run}/config.yaml: {problem}; resume with --config {run}/config.yaml, or give a "
                  "config that only appends curriculum stages", file=sys.stderr)
            return 2
    run.mkdir(parents=True, exist_ok=True)
    write_atomic(run / "config.yaml", yaml.safe_dump(cfg, sort_keys=False))

    import torch as th

    from .callbacks import training_callbacks
    from .policy import MarkerSetPolicy
    from .rollouts import WorkerRolloutPPO

    th.set_num_threads(int(cfg["torch_threads"]["collect"]))  # the workers hold the other core
    seed = int(cfg.get("seed", 0))
    plan = stages(cfg)
    tb = str(run / "tb")
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        tb = None
    t0 = time.perf_counter()
    checkpoint = latest_checkpoint(run) if args.resume else None
    venv = None
    start_from = checkpoint if checkpoint is not None else run / "warm_start.zip"
    if start_from.is_file():
        print(f"resuming from {start_from}", flush=True)
        # loaded for the workers of the stage it is in, with the config's hyperparameters: a warm
        # start made under other settings (another workers_per_entry, n_steps) takes this run's
        steps = checkpoint_steps(start_from)
        index = next((i for i, (_, end, _) in enumerate(plan) if steps < end), len(plan) - 1)
        venv = make_vec_env(cfg, _stage_envs(cfg, run, plan, index, steps)[0], seed + 100 * index + steps)
        model = load_checkpoint(start_from, venv, cfg, tb)
        venv_key = _venv_key(cfg, index, steps)
    else:
        venv = make_vec_env(cfg, plan[0][2], seed)
        model = WorkerRolloutPPO(MarkerSetPolicy, venv, seed=seed, verbose=0, tensorboard_log=tb, device="cpu",
                                 policy_kwargs=policy_kwargs(cfg), **cfg["ppo"])
        warm_start(model, cfg, run, seed)
        venv_key = _venv_key(cfg, 0, 0)
    model.worker_rollouts = cfg["rollouts"] == "workers"
    try:
        baseline = validation_baseline(cfg, run)
    except ValueError as exc:  # the run folder's baseline is of other episodes than the config's
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not read_validation(run):
        run_validation(model, cfg, run, baseline)  # the warm start's point of the curve
    progress = not args.no_progress and _has_progress_bar()
    for index, (start, end, _) in enumerate(plan):
        while model.num_timesteps < end:
            adaptive = is_adaptive(cfg["curriculum"][index])
            envs, chunk_end = _stage_envs(cfg, run, plan, index, model.num_timesteps)
            if _venv_key(cfg, index, model.num_timesteps) != venv_key:
                venv.close()
                venv = make_vec_env(cfg, envs, seed + 100 * index + model.num_timesteps)
                venv_key = _venv_key(cfg, index, model.num_timesteps)
                model.set_env(venv)
            # the stage's learning rate (its own or ppo.learning_rate), constant over the stage
            model.learning_rate = stage_learning_rate(cfg, index)
            model._setup_lr_schedule()  # SB3's own schedule of a constant rate
            drawn = f", workers drawn from validation: {_drawn(envs, cfg)}" if adaptive else ""
            print(f"stage {index + 1}/{len(plan)}: steps {max(start, model.num_timesteps)}-{chunk_end}{drawn}",
                  flush=True)
            model.learn(total_timesteps=chunk_end - model.num_timesteps,
                        callback=training_callbacks(cfg, run, baseline), progress_bar=progress,
                        reset_num_timesteps=False, tb_log_name="ppo")
        save_checkpoint(model, run)
    if venv is not None:
        venv.close()
    if not read_validation(run) or int(read_validation(run)[-1]["timesteps"]) < model.num_timesteps:
        run_validation(model, cfg, run, baseline)
    save_model(model, run / "model.zip")
    wall = time.perf_counter() - t0
    add_train_time(run, wall, model.num_timesteps)
    print(f"trained {model.num_timesteps} steps ({wall:.0f} s in this session); run folder {run}")
    if args.export:
        export(run, cfg, Path(args.export))
    return 0


def load_checkpoint(path: Path, venv, cfg: dict, tensorboard_log: str | None = None):
    """A checkpoint or warm start loaded to go on under ``cfg``: its hyperparameters and its seed.
    SB3's ``load`` reseeds the model and its envs with the seed saved in the file, so without this a
    run folder started from another run's checkpoint would replay that run's draws whatever its own
    config's ``seed`` (in a run's own folder the two are equal: ``resume_problem`` keeps the seed)."""
    from .rollouts import WorkerRolloutPPO

    return WorkerRolloutPPO.load(path, env=venv, device="cpu", tensorboard_log=tensorboard_log,
                                 custom_objects={**cfg["ppo"], "seed": int(cfg.get("seed", 0))})


def _stage_envs(cfg: dict, run: Path, plan: list, index: int, steps: int) -> tuple[list[dict], int]:
    """The worker envs of stage ``index`` at ``steps``, and the step its chunk ends at: a listed
    stage's own envs to its end; an adaptive stage's drawn from the validation sets by the last
    validation's ratios (``validation_weighted_envs``), up to the next validation."""
    _, end, envs = plan[index]
    if not is_adaptive(cfg["curriculum"][index]):
        return envs, end
    rows = read_validation(run)
    last = rows[-1] if rows else {}
    ratios = [float(r) for r in last["set_ratios"].split(";")] if last.get("set_ratios") else None
    next_validation = int(last.get("timesteps", 0)) + int(cfg["validation"]["freq"])
    return validation_weighted_envs(cfg, ratios, int(cfg.get("seed", 0)) + steps), \
        min(end, max(next_validation, steps + 1))


def _venv_key(cfg: dict, index: int, steps: int) -> tuple:
    """What the workers were made for: a listed stage keeps its workers to its end; an adaptive
    stage draws them anew for each chunk, which starts at ``steps``."""
    return (index, steps) if is_adaptive(cfg["curriculum"][index]) else (index,)


def _drawn(envs: list[dict], cfg: dict) -> str:
    """Which validation sets the workers of an adaptive chunk run, as set indices."""
    sets = validation_sets(cfg)
    return ", ".join(str(sets.index(env)) for env in envs[:: int(cfg.get("workers_per_entry", 1))])


def _has_progress_bar() -> bool:
    try:
        import rich  # noqa: F401
        import tqdm  # noqa: F401
    except ImportError:
        return False
    return True


if __name__ == "__main__":
    sys.exit(main())
