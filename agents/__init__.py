"""Agents for MarsExploreEnv and their registry: ``agents.make(name, **params)``.

| name | what |
|---|---|
| mst, msp, msa, a3 | MARS with tournament, proximity, age or A3's balanced rule (design §6) |
| random | a uniformly random free-access marker: the floor |
| ttr | time to reach: fewest driving plus weighted turning poses (ours, beyond the paper) |
| frontier, frontier-cost | Yamauchi frontier exploration; nearest, or explore_lite's cost |
| zigzag, aco | the routes that know the map (design §12) |
| ppo | the learned selector (agents/models/ppo_selector.zip) |
"""

from __future__ import annotations

from collections.abc import Callable

from .base import EPISODE_KEYS, Agent, run_episode
from .frontier import FrontierAgent
from .mars import MarsAgent
from .routes import RouteAgent

__all__ = ["make", "names", "register", "Agent", "run_episode", "EPISODE_KEYS"]

_REGISTRY: dict[str, Callable[..., Agent]] = {
    "mst": MarsAgent.factory("tournament", "mst"),
    "msp": MarsAgent.factory("proximity", "msp"),
    "msa": MarsAgent.factory("age", "msa"),
    "a3": MarsAgent.factory("balanced", "a3"),
    "random": MarsAgent.factory("random", "random"),
    "ttr": MarsAgent.factory("ttr", "ttr"),
    "frontier": lambda **kw: FrontierAgent("distance", **kw),
    "frontier-cost": lambda **kw: FrontierAgent("explore_lite", **kw),
    "zigzag": lambda **kw: RouteAgent("zigzag", **kw),
    "aco": lambda **kw: RouteAgent("aco", **kw),
}


def register(name: str, factory: Callable[..., Agent]) -> None:
    _REGISTRY[name] = factory


def _ppo(**kw):
    from .ppo import PPOAgent

    return PPOAgent(**kw)


register("ppo", _ppo)


def names() -> list[str]:
    return list(_REGISTRY)


def make(name: str, **params) -> Agent:
    """The agent ``name`` with ``params`` (e.g. ``make("mst", rho=5, seed=0)``)."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown agent {name!r}; known agents: {names()}")
    try:
        return _REGISTRY[name](**params)
    except TypeError as exc:
        raise ValueError(f"agent {name!r}: bad parameters {params}: {exc}") from exc
