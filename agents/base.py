"""The agent protocol and the episode runner shared by eval.py and the tests.

An agent acts only from what the env gives it: the observation, info and the env's read-only
views (``env.unwrapped.marker_view()``, ``knowledge_view()``, ``obstacle_distance_view()``,
``robot_pose()``), never the simulator's internals; route agents, which know the map by
definition (design §12), also read ``ground_truth_view()`` at reset.

``act`` returns an action of the env's ``action_type``, which the agent asks for in its
``env_options`` (``mars_gym.envs.action``): a marker id (the MARS rules), a slot of the
observation (the learned selector) or a point goal (frontier, routes; ``GOAL_DONE`` when nothing
is left). ``run_episode`` passes it to ``env.step``, so that wrappers see every step.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

__all__ = ["Agent", "run_episode", "EPISODE_KEYS"]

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
    #: what else the agent is made of, beyond its name and parameters (a learned model's digest);
    #: eval.py records it and runs again when it changes
    identity: dict[str, Any] = {}

    def __init__(self, seed: int | None = None):
        self.rng = np.random.default_rng(seed)
        self.planning_time_s = 0.0

    def reset(self, env, obs, info, seed: int | None = None) -> None:
        """Called after ``env.reset``; route agents plan here (their PT)."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def act(self, env, obs, info):
        raise NotImplementedError


def run_episode(agent: Agent, env, seed: int, max_steps: int = 10_000_000, reset_options: dict | None = None) -> dict:
    """One episode of ``agent`` on ``env`` from ``seed``; the metrics of design §9 with PT, NT, TT.

    ``reset_options`` go to ``env.reset`` (e.g. a ``pose_hook`` that records every pose)."""
    base = env.unwrapped
    wanted = agent.env_options.get("action_type", "slot")
    if base.action_type.name != wanted:
        raise ValueError(f"agent {agent.name!r} acts with {wanted!r} actions, the env with "
                         f"{base.action_type.name!r}: make the env with the agent's env_options")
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
        obs, _, terminated, truncated, info = env.step(agent.act(env, obs, info))
        if terminated or truncated:
            break
    nt = time.perf_counter() - t0
    m = base.metrics()
    out = {k: m[k] for k in EPISODE_KEYS if k in m}
    out.update(pt_s=pt, nt_s=nt, tt_s=pt + nt, terminated=bool(terminated), truncated=bool(truncated))
    return out
