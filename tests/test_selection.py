"""Free access and the rules of Algorithm A3 (design §6)."""

import numpy as np
import pytest

from mars_gym.knowledge import FREE, UNKNOWN, new_knowledge
from mars_gym.raster import disk_offsets, paint_min
from mars_gym.selection import free_access, select_index

BORN = np.array([5, 1, 3, 1])
IDS = np.array([4, 2, 3, 1])
DIST = np.array([10.0, 50.0, 20.0, 80.0])


def test_rules_on_free_access_markers():
    free = np.array([True, True, True, False])
    rng = np.random.default_rng(0)
    assert select_index("proximity", BORN, IDS, DIST, free, rng) == 0
    assert select_index("age", BORN, IDS, DIST, free, rng) == 1  # born 1 (index 3 has no access)
    # balanced: oldest (d 50) vs closest (d 10): 50 > 2 x 10, so the closest
    assert select_index("balanced", BORN, IDS, DIST, free, rng, mu=2.0) == 0
    assert select_index("balanced", BORN, IDS, DIST, free, rng, mu=6.0) == 1


def test_age_ties_go_to_the_smaller_id():
    free = np.array([True, True, True, True])
    assert select_index("age", BORN, IDS, DIST, free, np.random.default_rng(0)) == 3


def test_tournament_draws_rho_and_the_closest_wins():
    free = np.array([True, True, True, False])
    wins = {select_index("tournament", BORN, IDS, DIST, free, np.random.default_rng(s), rho=2) for s in range(50)}
    assert wins == {0, 2}  # marker 1 (farthest of Mf) can never win a pair; 3 has no free access
    # rho >= |Mf|: the tournament is proximity
    assert select_index("tournament", BORN, IDS, DIST, free, np.random.default_rng(1), rho=3) == 0


def test_fallback_without_free_access_is_a_tournament_over_all():
    free = np.zeros(4, bool)
    picks = {select_index(rule, BORN, IDS, DIST, free, np.random.default_rng(s), rho=4)
             for rule in ("age", "proximity", "balanced") for s in range(5)}
    assert picks == {0}  # rho = |M|: the closest of all
    with pytest.raises(ValueError, match="unknown selection rule"):
        select_index("nearest", BORN, IDS, DIST, free, np.random.default_rng(0))


def test_free_access_needs_known_free_cells_and_clearance():
    grid, d2 = new_knowledge((40, 60))
    grid[:, :] = FREE
    off = disk_offsets(10.0)
    paint_min(d2, 30, 10, *off)  # a known obstacle at (30, 10)
    # robot at (5.5, 20.5), target at (55.5, 20.5): the line passes 10 px from the obstacle
    assert free_access(grid, d2, 5.5, 20.5, 55.5, 20.5, 4.0, 8.0, 2.0)
    assert not free_access(grid, d2, 5.5, 20.5, 55.5, 20.5, 4.0, 12.0, 2.0)  # mOd 12 > 10 px
    grid[20, 40] = UNKNOWN
    assert not free_access(grid, d2, 5.5, 20.5, 55.5, 20.5, 4.0, 8.0, 2.0)
    # unknown cells within the reach radius of the target do not count
    grid[20, 40] = FREE
    grid[20, 53] = UNKNOWN
    assert free_access(grid, d2, 5.5, 20.5, 55.5, 20.5, 4.0, 8.0, 2.0)


def test_free_access_near_the_robot_checks_only_its_radius():
    grid, d2 = new_knowledge((40, 60))
    grid[:, :] = FREE
    paint_min(d2, 5, 16, *disk_offsets(10.0))  # 4 px beside the robot
    assert free_access(grid, d2, 5.5, 20.5, 50.5, 30.5, 4.0, 6.0, 2.0)
    assert not free_access(grid, d2, 5.5, 20.5, 50.5, 30.5, 4.0, 6.0, 4.5)
