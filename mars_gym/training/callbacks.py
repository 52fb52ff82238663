"""The callbacks of a training run, as SB3's own are: top-level classes with explicit parameters.

- ``SpeedCallback`` prints decisions/s (env steps) and simulated poses/s, summed over the workers;
- ``ValidationCallback`` runs the paired validation every ``freq`` env steps (``validation``);
- ``TorchThreadsCallback`` gives the learner one torch thread while the workers step and two
  in PPO's update, when the workers wait;
- ``AtomicCheckpointCallback`` saves ``checkpoints/ppo_<steps>_steps.zip`` every ``freq`` env
  steps, atomically: SB3's ``CheckpointCallback`` writes in place, so a run killed while saving
  would leave a broken newest checkpoint, the one ``--resume`` takes.
"""

from __future__ import annotations

import time
from pathlib import Path

from stable_baselines3.common.callbacks import BaseCallback, CallbackList

from .run_folder import save_checkpoint
from .validation import read_validation, run_validation

__all__ = ["SpeedCallback", "ValidationCallback", "TorchThreadsCallback", "AtomicCheckpointCallback",
           "training_callbacks"]


class SpeedCallback(BaseCallback):
    """Prints decisions/s (env steps) and simulated poses/s, summed over the workers, every
    ``every_s`` seconds and at the end."""

    def __init__(self, every_s: float = 60.0, verbose: int = 0):
        super().__init__(verbose)
        self.every_s = float(every_s)

    def _on_training_start(self) -> None:
        self.t0 = self.t_last = time.perf_counter()
        self.steps0 = self.num_timesteps
        self.poses = 0

    def _on_step(self) -> bool:
        self.poses += sum(int(i.get("step_poses", 0)) for i in self.locals["infos"])
        if time.perf_counter() - self.t_last >= self.every_s:
            self.t_last = time.perf_counter()
            self.report()
        return True

    def report(self) -> None:
        dt = max(1e-9, time.perf_counter() - self.t0)
        steps = self.num_timesteps - self.steps0
        print(f"[speed] {self.num_timesteps} steps: {steps / dt:,.0f} decisions/s (env steps/s), "
              f"{self.poses / dt:,.0f} simulated poses/s", flush=True)

    def _on_training_end(self) -> None:
        self.report()


class ValidationCallback(BaseCallback):
    """Validates every ``freq`` env steps against the rule's ``baseline`` and keeps the best model
    in ``run`` (``validation.run_validation``); a resumed run counts from its last row."""

    def __init__(self, cfg: dict, run: Path, baseline: list[dict], freq: int, verbose: int = 0):
        super().__init__(verbose)
        self.cfg = cfg
        self.run = Path(run)
        self.baseline = baseline
        self.freq = int(freq)

    def _on_training_start(self) -> None:
        done = read_validation(self.run)
        self.last = int(done[-1]["timesteps"]) if done else 0

    def _on_step(self) -> bool:
        if self.num_timesteps - self.last >= self.freq:
            run_validation(self.model, self.cfg, self.run, self.baseline)
            self.last = self.num_timesteps
        return True


class TorchThreadsCallback(BaseCallback):
    """The learner's torch threads: ``collect`` while the rollout runs (the workers hold the cores),
    ``update`` for PPO's update that follows it (the workers wait for it). Measured with
    ``mars_gym.training.profile``'s bench: 2 threads in the update cut its time by 16-20 %."""

    def __init__(self, collect: int = 1, update: int = 2, verbose: int = 0):
        super().__init__(verbose)
        self.collect, self.update = int(collect), int(update)

    def _on_rollout_start(self) -> None:
        import torch as th

        th.set_num_threads(self.collect)

    def _on_rollout_end(self) -> None:
        import torch as th

        th.set_num_threads(self.update)

    def _on_training_end(self) -> None:
        import torch as th

        th.set_num_threads(self.collect)

    def _on_step(self) -> bool:
        return True


class AtomicCheckpointCallback(BaseCallback):
    """Saves ``run/checkpoints/ppo_<steps>_steps.zip`` every ``freq`` env steps, atomically."""

    def __init__(self, run: Path, freq: int, verbose: int = 0):
        super().__init__(verbose)
        self.run = Path(run)
        self.freq = int(freq)

    def _on_training_start(self) -> None:
        self.last = self.num_timesteps

    def _on_step(self) -> bool:
        if self.num_timesteps - self.last >= self.freq:
            save_checkpoint(self.model, self.run)
            self.last = self.num_timesteps
        return True


def training_callbacks(cfg: dict, run: Path, baseline: list[dict]) -> CallbackList:
    """The callbacks of a stage, with the config's frequencies and threads."""
    threads = cfg.get("torch_threads") or {"collect": 1, "update": 1}
    return CallbackList([SpeedCallback(), TorchThreadsCallback(threads["collect"], threads["update"]),
                         ValidationCallback(cfg, run, baseline, int(cfg["validation"]["freq"])),
                         AtomicCheckpointCallback(run, int(cfg["checkpoint_freq"]))])
