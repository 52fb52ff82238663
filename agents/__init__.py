"""Agents that choose markers for MarsExploreEnv (see the baselines issue)."""
