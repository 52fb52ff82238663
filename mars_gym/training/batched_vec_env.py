"""A VecEnv that steps several envs in each worker process (training's envs; docs/ppo.md, issue 25
item 1).

SB3's ``SubprocVecEnv`` runs one env per process and makes a round trip to every process at every
step: with 8 envs on 2 cores the learner wakes 8 processes, each takes a core from the others,
and the learner waits on 8 pipes. ``BatchedSubprocVecEnv`` deals the envs out to fewer
processes (``process_groups``), and each process steps its group in turn, with one message each
way per step. Every env steps, resets and auto-resets exactly as in ``SubprocVecEnv`` (the same
calls in the same order, the same ``terminal_observation`` and ``TimeLimit.truncated`` infos, the
observations stacked by its own function), so the episodes, and the weights a run trains, do not
depend on the number of processes; only the speed does (docs/ppo.md has the figures: a run's
validation, which runs its episodes the same way, gains the most).
"""

from __future__ import annotations

import multiprocessing as mp
import traceback
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import CloudpickleWrapper, VecEnv, VecEnvIndices
from stable_baselines3.common.vec_env.subproc_vec_env import _stack_obs  # SubprocVecEnv's own stacking

__all__ = ["BatchedSubprocVecEnv", "process_groups"]


def process_groups(n_envs: int, n_processes: int) -> list[list[int]]:
    """The envs of each of ``min(n_envs, n_processes)`` processes, dealt in turn (process p steps
    envs p, p + n, p + 2n, ...): a config lists its workers entry by entry, each entry's copies side
    by side, so dealing spreads every kind of env, and its cost, over the processes."""
    if n_envs < 1 or n_processes < 1:
        raise ValueError(f"need n_envs >= 1 and n_processes >= 1, got {n_envs} and {n_processes}")
    n = min(n_envs, n_processes)
    return [list(range(p, n_envs, n)) for p in range(n)]


def _step(env: gym.Env, action, reset_info: dict) -> tuple:
    """One env's step as ``SubprocVecEnv``'s worker takes it (SB3's VecEnv API, auto-reset)."""
    observation, reward, terminated, truncated, info = env.step(action)
    done = terminated or truncated
    info["TimeLimit.truncated"] = truncated and not terminated
    if done:
        info["terminal_observation"] = observation
        observation, reset_info = env.reset()
    return observation, reward, done, info, reset_info


def _worker(remote, parent_remote, env_fns_wrapper: CloudpickleWrapper) -> None:
    """A process's loop: each command applies to the envs of its group that the command names (all
    of them for step, reset and close), and one answer goes back: ("ok", results) or ("error",
    (whether it is an AttributeError, the traceback)). Envs that cannot be made answer every
    command with the error that stopped them."""
    from stable_baselines3.common.env_util import is_wrapped
    from stable_baselines3.common.vec_env.patch_gym import _patch_env

    parent_remote.close()
    try:
        envs = [_patch_env(fn()) for fn in env_fns_wrapper.var]
        unmade = None
    except Exception:
        envs, unmade = [], traceback.format_exc()
    reset_infos: list[dict] = [{} for _ in envs]
    observations: list = [None] * len(envs)  # each env's latest observation, where a segment starts
    while True:
        try:
            cmd, data = remote.recv()
        except (EOFError, KeyboardInterrupt):
            break
        try:
            if unmade is not None and cmd != "close":
                raise RuntimeError(f"the envs could not be made:\n{unmade}")
            if cmd == "step":
                out = []
                for i, (env, action) in enumerate(zip(envs, data, strict=True)):
                    *result, reset_infos[i] = _step(env, action, reset_infos[i])
                    observations[i] = result[0]
                    out.append((*result, reset_infos[i]))
            elif cmd == "reset":
                out = []
                for i, (env, (seed, options)) in enumerate(zip(envs, data, strict=True)):
                    maybe_options = {"options": options} if options else {}
                    observation, reset_infos[i] = env.reset(seed=seed, **maybe_options)
                    observations[i] = observation
                    out.append((observation, reset_infos[i]))
            elif cmd == "collect":
                from .rollouts import collect_segment

                weights, n_steps, seeds, gamma = data
                if any(o is None for o in observations):
                    raise RuntimeError("collect before reset: the envs have no observation to start from")
                out = collect_segment(envs, observations, reset_infos, weights, n_steps, seeds, gamma)
            elif cmd == "close":
                for env in envs:
                    env.close()
                remote.send(("ok", None))
                remote.close()
                break
            elif cmd == "get_spaces":
                out = [(env.observation_space, env.action_space) for env in envs]
            elif cmd == "render":
                out = [envs[i].render() for i in data]
            elif cmd == "env_method":
                local, name, args, kwargs = data
                out = [envs[i].get_wrapper_attr(name)(*args, **kwargs) for i in local]
            elif cmd == "get_attr":
                local, name = data
                out = [envs[i].get_wrapper_attr(name) for i in local]
            elif cmd == "has_attr":
                out = []
                for env in envs:
                    try:
                        env.get_wrapper_attr(data)
                        out.append(True)
                    except AttributeError:
                        out.append(False)
            elif cmd == "set_attr":
                local, name, value = data
                for i in local:
                    setattr(envs[i], name, value)
                out = None
            elif cmd == "is_wrapped":
                local, wrapper_class = data
                out = [is_wrapped(envs[i], wrapper_class) for i in local]
            else:
                raise NotImplementedError(f"{cmd!r} is not a command of BatchedSubprocVecEnv's workers")
        except Exception as exc:  # the learner raises it, naming the process and its envs
            remote.send(("error", (isinstance(exc, AttributeError), traceback.format_exc())))
            continue
        remote.send(("ok", out))


class BatchedSubprocVecEnv(VecEnv):
    """``SubprocVecEnv`` with the envs dealt out to ``n_processes`` processes (``process_groups``),
    each stepping its group in turn: one message each way per process and step.

    :param env_fns: the envs' constructors, in order (env i is ``env_fns[i]()``)
    :param n_processes: worker processes (at most one per env); the results do not depend on it
    :param start_method: multiprocessing's start method (``spawn``: safe beside torch's threads)
    """

    def __init__(self, env_fns: list[Callable[[], gym.Env]], n_processes: int, start_method: str = "spawn"):
        self.groups = process_groups(len(env_fns), n_processes)
        self.waiting = False
        self.closed = False
        ctx = mp.get_context(start_method)
        self.remotes, work_remotes = zip(*[ctx.Pipe() for _ in self.groups], strict=True)
        self.processes = []
        for work_remote, remote, group in zip(work_remotes, self.remotes, self.groups, strict=True):
            fns = CloudpickleWrapper([env_fns[i] for i in group])
            process = ctx.Process(target=_worker, args=(work_remote, remote, fns), daemon=True)
            process.start()
            self.processes.append(process)
            work_remote.close()
        # env i: (its process, its place in the process's group)
        self._where = {i: (p, local) for p, group in enumerate(self.groups) for local, i in enumerate(group)}
        for remote in self.remotes:
            remote.send(("get_spaces", None))
        try:
            observation_space, action_space = self._gather("get_spaces")[0]
        except RuntimeError:  # an env that could not be made: the other processes go too
            self.close()
            raise
        super().__init__(len(env_fns), observation_space, action_space)

    def _answer(self, process: int, cmd: str):
        try:
            status, out = self.remotes[process].recv()
        except (EOFError, ConnectionResetError) as exc:  # the process is gone: say which, and how it ended
            self.processes[process].join(timeout=5)
            raise RuntimeError(f"BatchedSubprocVecEnv: worker process {process} (envs {self.groups[process]}) ended "
                               f"before answering {cmd!r}, exit code {self.processes[process].exitcode}; a script "
                               "that makes these envs needs the `if __name__ == '__main__':` guard (spawn)") from exc
        if status == "error":
            missing_attribute, text = out
            kind = AttributeError if missing_attribute else RuntimeError  # VecEnv's get_attr callers catch the first
            raise kind(f"BatchedSubprocVecEnv: {cmd!r} failed in worker process {process} (envs "
                       f"{self.groups[process]}):\n{text}")
        return out

    def _collect(self, cmd: str, targets: list[tuple[int, list[int]]]) -> list:
        """The answers of ``targets``' processes (each a list over the positions given with it), by
        position; every answer is read before a failure is raised, so that the pipes stay in step."""
        answers: list[Any] = [None] * sum(len(positions) for _, positions in targets)
        error = None
        for p, positions in targets:
            try:
                values = self._answer(p, cmd) or [None] * len(positions)
            except (AttributeError, RuntimeError) as exc:
                error = error or exc
                continue
            for position, value in zip(positions, values, strict=True):
                answers[position] = value
        if error is not None:
            raise error
        return answers

    def _gather(self, cmd: str) -> list:
        """Every process's answer (a list over its group), in env order."""
        return self._collect(cmd, list(enumerate(self.groups)))

    def step_async(self, actions: np.ndarray) -> None:
        for remote, group in zip(self.remotes, self.groups, strict=True):
            remote.send(("step", [actions[i] for i in group]))
        self.waiting = True

    def step_wait(self):
        try:
            results = self._gather("step")
        finally:
            self.waiting = False  # every answer is read, failed or not
        obs, rews, dones, infos, self.reset_infos = zip(*results, strict=True)
        return _stack_obs(obs, self.observation_space), np.stack(rews), np.stack(dones), infos

    def collect_segments(self, weights, n_steps: int, seeds: list, gamma: float) -> list[dict]:
        """Each env's next ``n_steps`` steps, collected in its process under ``weights`` with its own
        generator (``seeds[i]``; ``rollouts.collect_segment``), in env order."""
        for remote, group in zip(self.remotes, self.groups, strict=True):
            remote.send(("collect", (weights, n_steps, [seeds[i] for i in group], gamma)))
        segments = self._gather("collect")
        self.reset_infos = [s["reset_info"] for s in segments]
        return segments

    def reset(self):
        for remote, group in zip(self.remotes, self.groups, strict=True):
            remote.send(("reset", [(self._seeds[i], self._options[i]) for i in group]))
        results = self._gather("reset")
        obs, self.reset_infos = zip(*results, strict=True)
        self._reset_seeds()  # seeds and options are used once, as SubprocVecEnv uses them
        self._reset_options()
        return _stack_obs(obs, self.observation_space)

    def close(self) -> None:
        if self.closed:
            return
        if self.waiting:
            for remote in self.remotes:
                remote.recv()
        for remote in self.remotes:
            try:
                remote.send(("close", None))
            except (BrokenPipeError, ConnectionResetError):  # a process that died hears nothing
                pass
        for remote in self.remotes:
            try:
                remote.recv()
            except (EOFError, ConnectionResetError):  # and has nothing to say
                pass
        for process in self.processes:
            process.join()
        for remote in self.remotes:
            remote.close()
        self.closed = True

    def _by_process(self, indices: VecEnvIndices) -> list[tuple[int, list[int], list[int]]]:
        """(process, its local env indices, their positions in ``indices``) for each process named."""
        out: dict[int, tuple[list[int], list[int]]] = {}
        for position, i in enumerate(self._get_indices(indices)):
            p, local = self._where[i]
            out.setdefault(p, ([], []))
            out[p][0].append(local)
            out[p][1].append(position)
        return [(p, local, positions) for p, (local, positions) in out.items()]

    def _call(self, cmd: str, indices: VecEnvIndices, make_data: Callable[[list[int]], Any]) -> list:
        targets = self._by_process(indices)
        for p, local, _ in targets:
            self.remotes[p].send((cmd, make_data(local)))
        return self._collect(cmd, [(p, positions) for p, _, positions in targets])

    def get_images(self) -> Sequence[np.ndarray | None]:
        return self._call("render", None, lambda local: local)

    def has_attr(self, attr_name: str) -> bool:
        for remote in self.remotes:
            remote.send(("has_attr", attr_name))
        return all(self._gather("has_attr"))

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self._call("get_attr", indices, lambda local: (local, attr_name))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._call("set_attr", indices, lambda local: (local, attr_name, value))

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        return self._call("env_method", indices, lambda local: (local, method_name, method_args, method_kwargs))

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return self._call("is_wrapped", indices, lambda local: (local, wrapper_class))
