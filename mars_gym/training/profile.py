"""Where training time goes: MaskablePPO on one env of the training config, under cProfile.

    python -m mars_gym.training.profile [--config CONFIG.yaml] [--steps 4096] [--model warm_start.zip]
    python -m mars_gym.training.profile --workers [--config CONFIG.yaml] [--stage N] [--steps 8192] [--model M]

Runs ``--steps`` env steps of ``learn`` in this process (one env, no workers, so every second is
seen) and splits the wall time into the simulator (``Explorer.advance``: poses, LiDAR, markers,
planning), the observation, the env's other work, the policy's forward passes while collecting,
the PPO update and the rest (SB3's buffers and callbacks). With ``--model`` the policy starts
from that model (a warm start behaves like the trained policy; a fresh policy wanders).

``--workers`` measures training as ``train.py`` runs it instead, with no profiler: stage
``--stage``'s workers (the first by default; ``workers_per_entry`` per entry) in the config's
``env_processes``, its hyperparameters and torch threads, and decisions/s summed over the
workers, with the wall time split into PPO's update, the policy's forward passes while
collecting, and the rest (the workers' steps and SB3). The speed settings of ppo.yaml were
chosen with it; give a config that changes one of them to measure it.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import time
from pathlib import Path

from mars_gym import __version__

#: (row, file suffix, function name) whose cumulative time makes each row
PARTS = (
    ("simulator (Explorer.advance)", "explorer.py", "advance"),
    ("observation (observe)", "observation.py", "observe"),
    ("env step, all of it", "mars_explore.py", "step"),
    ("policy forward while collecting", "policies.py", "forward"),
    ("PPO update (train)", "ppo_mask.py", "train"),
    ("learn, all of it", "ppo_mask.py", "learn"),
)


def cumulative(stats: pstats.Stats, suffix: str, name: str) -> float:
    """Cumulative seconds of the outermost calls of ``name`` in files ending with ``suffix``."""
    return sum(entry[3] for (file, _, func), entry in stats.stats.items() if file.endswith(suffix) and func == name)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="profile", description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--config", default=None, help="training config (default the shipped ppo.yaml)")
    parser.add_argument("--steps", type=int, default=4096)
    parser.add_argument("--model", default=None, help="start from this model (e.g. a run's warm_start.zip)")
    parser.add_argument("--workers", action="store_true",
                        help="time training as train.py runs it (a stage's workers), no profiler")
    parser.add_argument("--stage", type=int, default=1,
                        help="with --workers: the curriculum stage whose workers run (1 = the first)")
    args = parser.parse_args(argv)
    from .config import DEFAULT_CONFIG, env_kwargs, load_config, policy_kwargs
    from .environments import make_env_fn

    if args.steps < 1:
        print(f"error: --steps must be >= 1, got {args.steps}", file=sys.stderr)
        return 2
    config = Path(args.config) if args.config else None
    if args.model:
        model_path = Path(args.model)
        if not model_path.is_file():
            print(f"error: --model {args.model!r}: no such file", file=sys.stderr)
            return 2
        beside = model_path.parent / "config.yaml"  # a run folder's model: the env its config made
        if config is None and beside.is_file():
            config = beside
    try:
        cfg = load_config(config or DEFAULT_CONFIG)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.workers:
        from .config import is_adaptive

        n = len(cfg["curriculum"])
        if not 1 <= args.stage <= n:
            print(f"error: --stage must be 1-{n} for {config or DEFAULT_CONFIG}, got {args.stage}", file=sys.stderr)
            return 2
        if is_adaptive(cfg["curriculum"][args.stage - 1]):
            print(f"error: --stage {args.stage} of {config or DEFAULT_CONFIG} draws its envs from validation "
                  "(an adaptive stage): give a stage that lists them", file=sys.stderr)
            return 2
        return _workers(cfg, args.steps, args.model, config or DEFAULT_CONFIG, args.stage)
    if args.stage != 1:
        print("error: --stage needs --workers", file=sys.stderr)
        return 2
    import torch as th
    from sb3_contrib import MaskablePPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from .policy import MarkerSetPolicy

    th.set_num_threads(1)
    venv = DummyVecEnv([make_env_fn(env_kwargs(cfg), 0, int(cfg.get("seed", 0)))])
    ppo = {**cfg["ppo"], "n_steps": min(int(cfg["ppo"]["n_steps"]) * 4, args.steps)}
    if args.model:
        try:
            model = MaskablePPO.load(args.model, env=venv, device="cpu", custom_objects={"n_steps": ppo["n_steps"]})
        except ValueError as exc:  # SB3: the spaces of the model and of the config's env differ
            print(f"error: --model {args.model!r} does not read the env of {config or DEFAULT_CONFIG} ({exc}); "
                  "give the config it was trained with (--config), or keep the model in its run folder "
                  "beside its config.yaml", file=sys.stderr)
            return 2
    else:
        model = MaskablePPO(MarkerSetPolicy, venv, device="cpu", seed=0, policy_kwargs=policy_kwargs(cfg), **ppo)
    model.learn(ppo["n_steps"])  # compile the kernels outside the profile
    profiler = cProfile.Profile()
    t0 = time.perf_counter()
    profiler.enable()
    model.learn(args.steps, reset_num_timesteps=False)
    profiler.disable()
    wall = time.perf_counter() - t0
    stats = pstats.Stats(profiler)
    seconds = {row: cumulative(stats, suffix, name) for row, suffix, name in PARTS}
    env_other = seconds["env step, all of it"] - seconds["simulator (Explorer.advance)"] - \
        seconds["observation (observe)"]
    rest = wall - seconds["env step, all of it"] - seconds["policy forward while collecting"] - \
        seconds["PPO update (train)"]
    rows = [("simulator (Explorer.advance)", seconds["simulator (Explorer.advance)"]),
            ("observation (observe)", seconds["observation (observe)"]),
            ("env, the rest (info, rewards, Monitor)", env_other),
            ("policy forward while collecting", seconds["policy forward while collecting"]),
            ("PPO update (train)", seconds["PPO update (train)"]),
            ("SB3 and the rest", rest)]
    print(f"{args.steps} env steps in {wall:.1f} s under cProfile: {args.steps / wall:.0f} decisions/s, "
          f"one process (no workers)")
    print("| part | s | share |\n|---|---|---|")
    for row, s in rows:
        print(f"| {row} | {s:.1f} | {100 * s / wall:.0f} % |")
    return 0


def _workers(cfg: dict, steps: int, model_path: str | None, config, stage: int = 1) -> int:
    """``--workers``: stage ``stage``'s workers (1-based), timed as train.py runs them."""
    import torch as th

    from .callbacks import TorchThreadsCallback
    from .config import policy_kwargs, stages
    from .environments import make_vec_env
    from .policy import MarkerSetPolicy
    from .rollouts import WorkerRolloutPPO

    threads = cfg["torch_threads"]
    th.set_num_threads(int(threads["collect"]))
    venv = make_vec_env(cfg, stages(cfg)[stage - 1][2], int(cfg.get("seed", 0)))
    try:
        if model_path:
            try:
                model = WorkerRolloutPPO.load(model_path, env=venv, device="cpu", custom_objects=dict(cfg["ppo"]))
            except ValueError as exc:
                print(f"error: --model {model_path!r} does not read the env of {config} ({exc})", file=sys.stderr)
                return 2
        else:
            model = WorkerRolloutPPO(MarkerSetPolicy, venv, device="cpu", seed=0, policy_kwargs=policy_kwargs(cfg),
                                     **cfg["ppo"])
        model.worker_rollouts = cfg["rollouts"] == "workers"
        callback = TorchThreadsCallback(threads["collect"], threads["update"])
        rollout = model.n_steps * venv.num_envs
        model.learn(rollout, callback=callback)  # start the workers, compile their kernels
        spent = {"update": 0.0, "forward": 0.0}
        train, forward = model.train, model.policy.forward

        def timed_train():
            t = time.perf_counter()
            train()
            spent["update"] += time.perf_counter() - t

        def timed_forward(*a, **k):
            t = time.perf_counter()
            out = forward(*a, **k)
            spent["forward"] += time.perf_counter() - t
            return out

        model.train, model.policy.forward = timed_train, timed_forward
        t0 = time.perf_counter()
        model.learn(steps, callback=TorchThreadsCallback(threads["collect"], threads["update"]),
                    reset_num_timesteps=False)
        wall = time.perf_counter() - t0
    finally:
        venv.close()
    done = model.num_timesteps - rollout
    processes = len(getattr(venv.venv, "processes", [None]))  # the workers' processes; a DummyVecEnv's is this one
    print(f"stage {stage}: {done} env steps in {wall:.1f} s: {done / wall:.0f} decisions/s, {venv.num_envs} workers "
          f"in {processes} process{'es' if processes > 1 else ''}, rollouts {cfg['rollouts']}, "
          f"rollout {rollout} ({model.n_steps} per worker), {model.n_epochs} epochs of batches of "
          f"{model.batch_size}, torch threads {threads['collect']} collecting / {threads['update']} updating")
    rows = [("PPO update (train)", spent["update"]), ("policy forward while collecting", spent["forward"]),
            ("the workers' steps, SB3 and the rest", wall - spent["update"] - spent["forward"])]
    print("| part | s | share |\n|---|---|---|")
    for row, sec in rows:
        print(f"| {row} | {sec:.1f} | {100 * sec / wall:.0f} % |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
