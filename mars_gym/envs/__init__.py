from .mars_explore import MarsExploreEnv

__all__ = ["MarsExploreEnv"]
