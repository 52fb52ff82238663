import numpy as np
import pytest


def rooms_map(height: int = 120, width: int = 160) -> np.ndarray:
    """Two rooms joined by a door, with a box: small enough for fast full episodes (map3 preset)."""
    g = np.zeros((height, width), np.uint8)
    g[4:-4, 4:-4] = 255
    g[4:-4, width // 2 : width // 2 + 3] = 0
    g[height // 2 - 8 : height // 2 + 8, width // 2 : width // 2 + 3] = 255  # door, 16 px
    g[20:32, 20:30] = 0
    return g


@pytest.fixture
def small_map() -> np.ndarray:
    return rooms_map()
