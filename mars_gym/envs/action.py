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
    """A marker of the whole list, by id. Ids are counted per episode, so the space admits any id
    a run can reach; an id that is not alive now (any sample of the space, nearly) is not an
    error: the marker of slot 0 (reached soonest) is taken and ``info["invalid_action"]`` says so,
    as ``slot`` does for an empty slot. With the list empty, any action ends the episode."""

    name = "marker"

    def space(self, env) -> spaces.Space:
        return spaces.Discrete(MAX_MARKER_ID)

    def target(self, env, action) -> Target:
        marker_id = _as_int(action, env.action_space)
        if env.explorer.n_markers == 0:
            return Target()
        if env.explorer.has_marker(marker_id):
            return Target(marker_id=marker_id)
        return Target(marker_id=int(env.slot_ids()[0]), invalid=True)


class GoalAction(ActionType):
    """A point goal (x, y) in pixels; ``GOAL_DONE`` ends the episode. The space spans the largest
    map the env may draw (-1 up to its width and height; unbounded for a map source of unknown
    size); a point outside this episode's map (a sample of the space on a smaller map, say) is
    moved to the nearest cell centre inside it and ``info["invalid_action"]`` says so."""

    name = "goal"
    chooses_marker = False  # a point goal: the agent plans its own way (A* to its points)

    def space(self, env) -> spaces.Space:
        height, width = env.largest_map_shape()
        return spaces.Box(low=-1.0, high=np.array([width, height], dtype=np.float64), shape=(2,), dtype=np.float64)

    def target(self, env, action) -> Target:
        goal = np.asarray(action, dtype=np.float64)
        if goal.shape != (2,):
            raise ValueError(f"action must be a point (x, y), got {action!r}")
        if np.array_equal(goal, GOAL_DONE):
            return Target(finish=True)
        if not np.all(np.isfinite(goal)):
            raise ValueError(f"action must be a point (x, y) of finite numbers, got {action!r}")
        h, w = env.explorer.world.shape
        invalid = not (0 <= goal[0] < w and 0 <= goal[1] < h)
        if invalid:  # the nearest cell centre on the map; a point on it is driven to as given
            goal = np.clip(goal, 0.5, np.array([w - 0.5, h - 0.5]))
        return Target(goal=(float(goal[0]), float(goal[1])), invalid=invalid)


ACTION_TYPES = {cls.name: cls for cls in (SlotAction, MarkerAction, GoalAction)}


def make_action(name: str) -> ActionType:
    if name not in ACTION_TYPES:
        raise ValueError(f"unknown action_type {name!r}; known: {list(ACTION_TYPES)}")
    return ACTION_TYPES[name]()
