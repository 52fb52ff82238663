"""What an action of MarsExploreEnv names, chosen by one keyword (``action_type``).

Every agent acts through ``env.step``, whatever it chooses, so that wrappers (Monitor,
RecordEpisodeStatistics, TimeLimit) see every episode:

- ``"slot"``: ``Discrete(max_markers)``, a slot of the observation (the learned selector);
- ``"marker"``: the id of a marker of the whole list, ``marker_view().ids`` (the scripted rules);
- ``"goal"``: a point (x, y) in pixels that is no marker (frontier exploration, the routes), or
  ``GOAL_DONE`` to say that nothing is left to explore.

Each turns an action into a ``Target``: the marker to drive to, or the point, or the end.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

__all__ = ["ACTION_TYPES", "GOAL_DONE", "ActionType", "GoalAction", "MarkerAction", "SlotAction", "Target",
           "make_action"]

#: the goal action that ends the episode: a goal-driven agent found nothing left to explore
GOAL_DONE = np.array([-1.0, -1.0])
#: marker ids are counted per episode from 0; the space admits any a run can reach
MAX_MARKER_ID = 2**31 - 1


@dataclass(frozen=True)
class Target:
    marker_id: int | None = None
    goal: tuple[float, float] | None = None
    finish: bool = False
    invalid: bool = False  # a slot that holds no marker: slot 0 was taken instead


def _as_int(action, space: spaces.Discrete) -> int:
    if isinstance(action, np.ndarray) and action.shape in ((), (1,)):
        action = action.reshape(()).item()
    if isinstance(action, bool) or not isinstance(action, (int, np.integer)) or not space.contains(int(action)):
        raise ValueError(f"action must be an integer in [0, {space.n}), got {action!r}")
    return int(action)


class ActionType:
    name = ""
    #: the agent picks a marker (Algorithm 1's decision): the marker-choosing settings of a sweep
    #: (completion check, planner, decision) apply to it
    chooses_marker = True

    def space(self, env) -> spaces.Space:
        raise NotImplementedError

    def target(self, env, action) -> Target:
        raise NotImplementedError


class SlotAction(ActionType):
    """The slot of the observation's marker rows (``"v2"``: soonest reached first). A slot that
    holds no marker is not an error: slot 0 is taken and ``info["invalid_action"]`` says so. With
    the list empty, any slot ends the episode."""

    name = "slot"

    def space(self, env) -> spaces.Space:
        return spaces.Discrete(env.max_markers)

    def target(self, env, action) -> Target:
        slot = _as_int(action, env.action_space)
        ids = env.slot_ids()
        if len(ids) == 0:
            return Target()
        invalid = slot >= len(ids)
        return Target(marker_id=int(ids[0] if invalid else ids[slot]), invalid=invalid)


class MarkerAction(ActionType):
    """A marker of the whole list, by id. An id that is not in the list is an error; with the
    list empty (the map is complete), any action ends the episode."""

    name = "marker"

    def space(self, env) -> spaces.Space:
        return spaces.Discrete(MAX_MARKER_ID)

    def target(self, env, action) -> Target:
        marker_id = _as_int(action, env.action_space)
        if env.explorer.n_markers == 0:
            return Target()
        return Target(marker_id=marker_id)  # Explorer.set_target refuses an id not in the list


class GoalAction(ActionType):
    """A point goal (x, y) in pixels, inside the map; ``GOAL_DONE`` ends the episode."""

    name = "goal"
    chooses_marker = False  # a point goal: the agent plans its own way (A* to its points)

    def space(self, env) -> spaces.Space:
        return spaces.Box(low=-1.0, high=np.inf, shape=(2,), dtype=np.float64)  # pixels, exactly

    def target(self, env, action) -> Target:
        goal = np.asarray(action, dtype=np.float64)
        if goal.shape != (2,):
            raise ValueError(f"action must be a point (x, y), got {action!r}")
        if np.array_equal(goal, GOAL_DONE):
            return Target(finish=True)
        return Target(goal=(float(goal[0]), float(goal[1])))  # Explorer.set_goal refuses one outside the map


ACTION_TYPES = {cls.name: cls for cls in (SlotAction, MarkerAction, GoalAction)}


def make_action(name: str) -> ActionType:
    if name not in ACTION_TYPES:
        raise ValueError(f"unknown action_type {name!r}; known: {list(ACTION_TYPES)}")
    return ACTION_TYPES[name]()
