"""The agent protocol and the episode runner shared by eval.py and the tests.

An agent acts only from what the env gives it: the observation, info, the read-only marker view
(``env.unwrapped.marker_view()``) and the read-only knowledge map (``knowledge_view()``); route
agents, which know the map by definition (design §12), also read the ground truth at reset.

``act`` returns one of:
- an ``int``: the id of the next target marker (MARS agents; ``env.step_marker``);
- a tuple ``(x, y)``: a point goal (frontier and route agents; ``env.step_goal``);
- ``None``: nothing left to do (``env.finish``).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

__all__ = ["Agent", "apply_choice", "run_episode", "EPISODE_KEYS"]

EPISODE_KEYS = ("poses", "completeness", "completeness_reachable", "accuracy", "path_px", "markers_created",
                "markers_abandoned", "decisions", "pt_s", "nt_s", "tt_s", "terminated", "truncated")


class Agent:
    """Base class: a seeded policy over MarsExploreEnv."""

    name = "agent"
    #: keyword arguments the env must be made with for this agent (eval.py applies them); an
    #: agent that never reads the observation asks for ``observation="none"``, so that it does
    #: not pay for building one
    env_options: dict[str, Any] = {}
    #: True for agents that plan before they move (routes): their reset time is the PT column;
    #: for online agents PT is 0 and everything they do counts as navigation time (design §9)
    plans_ahead = False

    def __init__(self, seed: int | None = None):
        self.rng = np.random.default_rng(seed)
        self.planning_time_s = 0.0

    def reset(self, env, obs, info, seed: int | None = None) -> None:
        """Called after ``env.reset``; route agents plan here (their PT)."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def act(self, env, obs, info):
        raise NotImplementedError


def apply_choice(agent: Agent, env, choice):
    """Carry out what ``act`` returned (see the module docstring); the env's step 5-tuple."""
    base = env.unwrapped
    if choice is None:
        return base.finish()
    if isinstance(choice, tuple):
        return base.step_goal(*choice)
    if getattr(agent, "uses_slots", False):
        return env.step(int(choice))  # a slot of the observation (the learned selector)
    return base.step_marker(int(choice))


def run_episode(agent: Agent, env, seed: int, max_steps: int = 10_000_000, reset_options: dict | None = None) -> dict:
    """One episode of ``agent`` on ``env`` from ``seed``; the metrics of design §9 with PT, NT, TT.

    ``reset_options`` go to ``env.reset`` (e.g. a ``pose_hook`` that records every pose)."""
    base = env.unwrapped
    obs, info = env.reset(seed=seed, options=reset_options)
    t0 = time.perf_counter()
    agent.reset(env, obs, info, seed=seed)
    pt = time.perf_counter() - t0
    if agent.plans_ahead:
        t0 = time.perf_counter()
    else:
        pt = 0.0  # its reset counts as navigation
    terminated = truncated = False
    for _ in range(max_steps):
        obs, _, terminated, truncated, info = apply_choice(agent, env, agent.act(env, obs, info))
        if terminated or truncated:
            break
    nt = time.perf_counter() - t0
    m = base.metrics()
    out = {k: m[k] for k in EPISODE_KEYS if k in m}
    out.update(pt_s=pt, nt_s=nt, tt_s=pt + nt, terminated=bool(terminated), truncated=bool(truncated))
    return out
