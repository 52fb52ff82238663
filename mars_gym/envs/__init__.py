from .bag_recorder import RecordEpisodeBags
from .mars_explore import MarsExploreEnv

__all__ = ["MarsExploreEnv", "RecordEpisodeBags"]
