"""The simulator's behaviour is pinned: refactors of the core must leave every pose where it was.

The figures are those of docs/summary_quick.md (seed 0, map1 with its own preset); a change that
moves them changes every table and must say so.
"""

import pytest

import agents
from mars_gym.envs import MarsExploreEnv

PINNED = {"msp": (44_529, 100.0), "frontier": (25_335, 100.0)}


@pytest.mark.slow  # full map1 episodes
@pytest.mark.parametrize("name", sorted(PINNED))
def test_map1_poses_are_those_of_the_published_tables(name):
    agent = agents.make(name, seed=0)
    env = MarsExploreEnv(map="map1", **agent.env_options)
    result = agents.run_episode(agent, env, seed=0)
    poses, completeness = PINNED[name]
    assert result["poses"] == poses and round(result["completeness"], 2) == completeness
