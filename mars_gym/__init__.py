"""mars_gym: a fast simulator and Gymnasium benchmark for MARS-SLAM marker-based exploration.

Importing the package registers ``MarsExplore-v0`` (idempotently).
"""

from .config import PRESETS, RobotConfig, preset, preset_names
from .explorer import Explorer, MarkerView
from .world import MapError, World, builtin_map_names, load_map

__all__ = ["Explorer", "MarkerView", "World", "MapError", "RobotConfig", "PRESETS", "preset",
           "preset_names", "load_map", "builtin_map_names", "MarsExploreEnv", "ENV_ID"]
__version__ = "0.1.0"

ENV_ID = "MarsExplore-v0"
ENTRY_POINT = "mars_gym.envs.mars_explore:MarsExploreEnv"


def _variants() -> dict[str, dict]:
    """The registered ids and their keywords (the env's docstring, "Registered ids")."""
    from .mapgen import MapSampler

    ids = {ENV_ID: {}}
    for n in (1, 2, 3):
        ids[f"MarsExplore-Map{n}-v0"] = {"map": f"map{n}", "preset": f"map{n}"}
    ids["MarsExplore-Generated-v0"] = {"map": MapSampler(), "preset": "map3"}
    return ids


def _register() -> None:
    try:
        import gymnasium
    except ImportError:  # the simulator core runs without gymnasium
        return
    for env_id, kwargs in _variants().items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=ENTRY_POINT, kwargs=kwargs)


def __getattr__(name):
    if name == "MarsExploreEnv":  # the env needs gymnasium; the core does not
        from .envs.mars_explore import MarsExploreEnv

        return MarsExploreEnv
    raise AttributeError(f"module 'mars_gym' has no attribute {name!r}")


_register()
