"""The MARS selection rules as agents (Algorithm A3, design §6): mst, msp, msa, a3, random, and our
time-to-reach rule ttr."""

from __future__ import annotations

import numbers

import numpy as np

from mars_gym.selection import RULES, TURN_WEIGHT, select

from .base import Agent

__all__ = ["MarsAgent"]


class MarsAgent(Agent):
    """Picks the next marker from the full list with one of the rules of ``mars_gym.selection``.

    rule: ``tournament`` (MST), ``proximity`` (MSP), ``age`` (MSA), ``balanced`` (A3 as printed),
    ``random`` (uniform over free-access markers: the floor) or ``ttr`` (fewest driving plus
    weighted turning poses; beyond the paper). rho: tournament size; mu: A3's balance parameter;
    turn_weight: ttr's weight of turning poses. With no free-access marker every rule falls back
    to A3's tournament.
    """

    # it names a marker of the whole list (marker_view()) and never reads the observation
    env_options = {"observation": "none", "action_type": "marker"}
    #: the parameters each rule reads: rho by all (A3's tournament when no marker has free
    #: access), mu by A3's balance only, turn_weight by ttr only
    RULE_PARAMETERS = {"tournament": ("rho",), "proximity": ("rho",), "age": ("rho",), "balanced": ("rho", "mu"),
                       "random": ("rho",), "ttr": ("rho", "turn_weight")}

    @classmethod
    def factory(cls, rule: str, name: str):
        """``agents.make``'s maker of ``rule``: a parameter the rule never reads is refused, so that
        ``msp:turn_weight=9`` is no second label for plain msp."""
        def make(**params):
            unread = sorted(set(params) - {"seed"} - set(cls.RULE_PARAMETERS[rule]))
            if unread:
                raise ValueError(f"agent {name!r} ({rule} rule) never reads {unread}; it takes "
                                 f"{list(cls.RULE_PARAMETERS[rule])} (and seed)")
            return cls(rule, **params)

        return make

    def __init__(self, rule: str = "proximity", rho: int = 3, mu: float = 2.0, turn_weight: float = TURN_WEIGHT,
                 seed: int | None = None):
        super().__init__(seed)
        if rule not in RULES:
            raise ValueError(f"unknown selection rule {rule!r}; known: {list(RULES)}")
        if isinstance(turn_weight, bool) or not isinstance(turn_weight, numbers.Real) or not (
                np.isfinite(turn_weight) and turn_weight >= 0):
            raise ValueError(f"turn_weight must be a number >= 0, got {turn_weight!r}")
        self.turn_weight = float(turn_weight)
        if isinstance(rho, bool) or not isinstance(rho, numbers.Integral) or rho < 1:
            raise ValueError(f"rho must be an integer >= 1, got {rho!r}")
        if isinstance(mu, bool) or not isinstance(mu, numbers.Real) or not mu > 0:
            raise ValueError(f"mu must be a number > 0, got {mu!r}")
        self.rule = rule
        self.rho = int(rho)
        self.mu = float(mu)
        self.name = {"tournament": "mst", "proximity": "msp", "age": "msa", "balanced": "a3"}.get(rule, rule)

    def act(self, env, obs, info):
        view = env.unwrapped.marker_view()
        if len(view) == 0:
            # the initial rotation saw the whole map: Algorithm 1 ends at once, with nothing to
            # pick; any marker action ends the episode
            return 0
        return select(self.rule, view, self.rng, self.rho, self.mu, self.turn_weight)
