"""The MARS selection rules as agents (Algorithm A3, SPEC §6): mst, msp, msa, a3 and random."""

from __future__ import annotations

from mars_gym.selection import select

from .base import Agent

__all__ = ["MarsAgent"]


class MarsAgent(Agent):
    """Picks the next marker from the full list with one of the rules of ``mars_gym.selection``.

    rule: ``tournament`` (MST), ``proximity`` (MSP), ``age`` (MSA), ``balanced`` (A3 as printed) or
    ``random`` (uniform over free-access markers: the floor). rho: tournament size; mu: A3's
    balance parameter. With no free-access marker every rule falls back to A3's tournament.
    """

    def __init__(self, rule: str = "proximity", rho: int = 3, mu: float = 2.0, seed: int | None = None):
        super().__init__(seed)
        if int(rho) < 1:
            raise ValueError(f"rho must be >= 1, got {rho!r}")
        if float(mu) <= 0:
            raise ValueError(f"mu must be > 0, got {mu!r}")
        self.rule = rule
        self.rho = int(rho)
        self.mu = float(mu)
        self.name = {"tournament": "mst", "proximity": "msp", "age": "msa", "balanced": "a3"}.get(rule, rule)

    def act(self, env, obs, info):
        return select(self.rule, env.unwrapped.marker_view(), self.rng, self.rho, self.mu)
