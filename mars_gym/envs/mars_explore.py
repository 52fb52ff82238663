"""MarsExploreEnv: the Gymnasium adapter over the MARS-SLAM explorer."""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..config import RobotConfig, default_preset_name, preset
from ..explorer import BLOCK_RULES, PRUNE_DEFAULT, Explorer, MarkerView, check_planning
from ..markers import cluster_labels
from ..movers import MoverConfig, mover_preset
from ..observation import CLUSTER_LINK_GAMMAS, TRUTH_KEY, CriticTruth, Slots, make_observation
from ..odometry import PoseConfig, pose_preset
from ..render import HumanViewer, PygameMissing, render_frame, write_final_map
from ..selection import ttr_among
from ..sensor import SensorConfig, check_cell_size, sensor_preset
from ..world import World, load_map
from .action import make_action

__all__ = ["MarsExploreEnv", "DECISIONS"]

#: how long an agent's choice holds: one target (Algorithm 1), or the chosen marker's cluster
DECISIONS = ("target", "region")
#: what ``reward_scale`` counts: poses, or T (the poses to drive the LiDAR range mS)
REWARD_UNITS = ("pose", "range_time")

MapSpec = str | os.PathLike | np.ndarray | World


class MarsExploreEnv(gym.Env):
    """
    ## Description
    MARS-SLAM exploration (Ribeiro et al., Appl. Sci. 2025): a differential-drive robot with a 2D
    LiDAR maps an unknown occupancy grid. Virtual markers, placed where a beam reaches the range
    limit without a hit, track the regions not yet seen; the agent chooses which marker the robot
    drives to next. The map is complete when no marker is left (Algorithm 1). The simulator follows
    docs/design.md, the project's reading of the paper; the core lives in ``mars_gym.explorer`` and
    knows nothing of Gymnasium.

    ## Action Space
    Chosen by ``action_type`` (``mars_gym.envs.action``); every agent acts through ``step``:
    - ``"slot"`` (default): ``Discrete(max_markers)``, the slot of the marker to drive to, in the
      observation's slot order (``"v2"``: soonest reached first; ``"v1"``: nearest first;
      ``slot_ids()`` names each slot's marker). ``action_masks()`` marks the occupied slots
      (MaskablePPO reads it). A slot that holds no marker is not an error: slot 0 is taken
      instead and ``info["invalid_action"]`` is True.
    - ``"marker"``: ``Discrete(2**31 - 1)``, the id of any marker of the whole list
      ``marker_view()`` (the scripted rules). An id not alive now (nearly every sample of the
      space) takes slot 0's marker instead, and ``info["invalid_action"]`` is True.
    - ``"goal"``: ``Box(2)`` from -1 to the largest map's width and height, a point (x, y) in
      pixels that the robot drives to (frontier exploration, the routes); ``action.GOAL_DONE``
      (-1, -1) ends the episode. A point outside this episode's map is moved to the nearest cell
      inside it, and ``info["invalid_action"]`` is True.
    So every sample of the action space acts, as Gymnasium's checker and random agents expect.
    With the marker list empty, a slot or marker action ends the episode. An action outside the
    space raises ``ValueError``.

    ## Observation Space
    Chosen by ``observation`` (see ``mars_gym.observation``); every value lies in [-1, 1].
    - ``"v2"`` (default), in the robot's units (design §14): a ``Dict`` of ``markers``
      (``max_markers x F`` rows, flattened; the K markers with the lowest time to reach), ``mask``
      (1 where a slot holds a marker) and ``robot``. T is the poses to drive one sensor range.
      Per marker: presence; drive (straight-line distance, T / 8); turn (poses to turn in place to
      face it, T); cos and sin of its bearing; free access (design §6); unknown_near (unknown share of
      the ~2.3 mS square around it); markers_near (others within mS, / 16); cluster_size (markers
      chained by links under 1.5 gamma, / 32); age (T / 40); angle_to_previous (angle at the robot
      between it and the previous target, / pi; -1 before the first target); and, in
      ``marker_features``, ``path_distance`` (over A*'s passable cells, T / 8; 1 when unreachable
      or beyond 8 mS). Robot: cos and sin of the heading, the known share of the observable free
      space, markers alive / K, the pose budget used, the poses of a half turn (T). F = 11 + extras.
    - ``"v1"``: the first build's features, kept for the shipped model: per slot presence, x and
      y in the robot's frame and the distance (divided by the map diagonal), distance / mS, age,
      free access, extras ``unknown_around`` and ``path_distance``; robot x, y, heading, known
      share of the map, markers alive, budget used.
    - ``"none"``: ``{"none": [0]}``, for agents that never read it (the scripted rules): they
      then pay nothing for building one; slot actions still work.
    - With ``critic_truth=True``, one more key, ``truth``: where the truth's observable free space
      still unknown lies around the robot (``observation.CriticTruth``), for a critic in training
      only. It is privileged: no agent reads it, and a policy's actor never does.

    ## Rewards
    ``-(poses simulated in the step) / reward_scale``, so that the return tracks the paper's NP
    metric. When the episode ends (terminated or truncated), the observable free space left
    unknown is charged too (design §13): ``uncovered_cells / (2 mS x speed) / reward_scale``, the poses
    a LiDAR sweep of width 2 mS would need to cover it. With ``reward_unit="range_time"`` both are
    counted in T (the poses to drive mS, observation v2's unit) instead of poses: a return then
    reads the same for robots of every range and speed, as v2's observation does.
    ``coverage_penalty=False`` turns the charge off.
    With ``shaping_gamma`` set (the learner's discount), every step also adds the potential-based
    term ``gamma * phi(s') - phi(s)`` (Ng, Harada and Russell 1999: the optimal policy is unchanged),
    where ``phi(s) = -(that charge for the observable free space unknown in s)`` and
    ``phi = 0`` once terminated; ``info["potential"]`` is phi of the new state.

    ## Starting State
    The start cell is drawn uniformly from the largest free component's cells with clearance of at
    least radius + mOd, the heading uniformly in [-pi, pi), both from ``np_random``; or given with
    ``reset(options={"start": (x, y, theta)})``. Then the 360 deg initial rotation runs (Algorithm 1,
    lines 6-11). ``options={"pose_hook": (n, fn)}`` calls ``fn(explorer)`` after every n-th pose of
    the episode, the rotation included (recording, live view; it changes no pose). With several
    maps, one is drawn from ``np_random`` at every reset.

    ## Episode End
    Terminated when the marker list is empty after the initial rotation (the map is complete by
    the paper's criterion; with ``completion_check`` only once the check finds no unknown cell that a
    cell the robot can get to sees into).
    Truncated when ``max_episode_poses`` poses have been simulated. Each step keeps its target
    until the target ends, as Algorithm 1 does (it asks for a target only when there is none):
    ``info["target_end"]`` says how (``state.END_REACHED`` 1, ``END_REMOVED`` 2 by A4,
    ``END_ABANDONED`` 3 after replans, paths or the pose cap, ``END_PRUNED`` 4 by the pruning
    rule). A target pursued for ``target_pose_cap`` poses is abandoned and its spot blocked.
    With ``decision="region"`` a step holds the agent's choice for the chosen marker's region:
    its cluster at the time of the choice (markers chained by links under 1.5 gamma, the
    observation's ``cluster_size``); when a target ends, the next is the region's marker ``ttr``
    picks, until none of the region's markers is left (``info["targets"]`` counts them).

    ## Arguments
    - ``map``: a built-in name (``map1``, ``map2``, ``map3``), a path to a PNG or ROS YAML, a grey
      array, a ``World``, a sequence of these (one drawn per reset) or a callable
      ``f(np_random) -> World``. Default ``"map1"``.
    - ``preset``: robot preset of Table 3 (``map1``, ``map2``, ``map3``) or a ``RobotConfig``;
      default: a built-in map's own preset (known by its pixels, whatever the file is called),
      ``map2`` for every other map and for a callable (``config.default_preset_name``); the maps
      of a sequence must agree, else give ``preset``.
    - ``robot``: dict of preset overrides (e.g. ``{"max_range": 70}``).
    - ``planner``: ``"a5"`` (the paper's pose-list search, A* where it fails) or ``"astar"``.
    - ``completion_check``: before declaring the map complete, place a marker for every unknown
      cell that a cell the robot can get to sees into, and send the robot to look from there (the
      shadow-effect check, design §5). Default False, the paper's behaviour.
    - ``max_markers``: K, the number of marker slots. Default 32.
    - ``observation``: ``"v2"`` (default), ``"v1"`` or ``"none"``, see above.
    - ``marker_features``: extra per-marker features of the observation. Default none.
    - ``critic_truth``: add the critic's privileged key ``truth`` (see Observation Space). Default False.
    - ``target_pose_cap``: poses one target may take before it is abandoned; default the poses to
      drive 4 x (H + W) at top speed (sized from measured runs: docs/selection.md).
    - ``prune_unreachable``: drop a marker once G shows that the robot can never reach it (no
      cell within reach can hold the robot, or no path through cells not known to be blocked);
      beyond the paper. Default False, the paper's behaviour (docs/selection.md has the figures).
    - ``blocks``: what a target that is abandoned (or pruned) blocks for new markers: ``"local"``
      (default), the cells near it that G shows the robot cannot get to; ``"disk"``, all within
      gamma / 2, the rule before (design §7). A reached one blocks the disk either way.
    - ``retrace``: a robot wedged where A* plans no way back to the start drives back along its
      own poses after an abandoned target (design §7). Default True; False is the build before.
    - ``follow_replan``: a target that stalled follows its A* replan even where it has free access,
      which looks no further than the reach radius short of the target and so can hold through a
      wall (design §7). Default False, today's episodes.
    - ``max_episode_poses``: truncation; default 200 (H + W) / speed (5 M poses on map3).
    - ``reward_scale``: poses (or T, by ``reward_unit``) per unit of reward. Default 1000.
    - ``reward_unit``: ``"pose"`` (default) or ``"range_time"`` (T = mS / speed poses), what
      ``reward_scale`` counts. Training across robots uses ``range_time`` (docs/ppo.md): in poses,
      a robot of T = 250 earns 4x the reward of one of T = 62.5 for the same route, which the
      critic cannot tell from v2's observation.
    - ``coverage_penalty``: charge uncovered space at the end. Default True.
    - ``shaping_gamma``: the discount of the potential-based shaping (see Rewards), in (0, 1];
      default None, no shaping.
    - ``plan_on``: ``"knowledge"`` (plan on G, default) or ``"truth"`` (the route baselines that
      know the map, design §12).
    - ``end_on_empty``: an empty marker list ends the episode (default True, the paper's rule);
      False for agents that decide themselves when they are done (goal actions, ``GOAL_DONE``).
    - ``action_type``: ``"slot"`` (default), ``"marker"`` or ``"goal"``, see Action Space.
    - ``decision``: ``"target"`` (default, Algorithm 1: the agent is asked at every target's end)
      or ``"region"`` (the choice holds for the chosen marker's cluster, see Episode End; slot
      and marker actions only). Every agent compared must run under the same setting.
    - ``sensor``: the LiDAR, a preset of ``sensor.SENSOR_PRESETS`` (``"ideal"``, the default and
      the paper's; ``"lds01"``, ``"rplidar_a1"``, ``"utm30lx"``, ``"lms200"``) or a
      ``SensorConfig``; ``sensor_settings`` changes its fields (``{"dropout": 0.05}``).
    - ``pose``: how the robot knows its pose, ``"exact"`` (default), ``"odometry"`` or
      ``"matched"`` (``odometry.POSE_PRESETS``), or a ``PoseConfig``; ``pose_settings`` changes
      its fields. With either not ideal, G is fused from noisy scans at the believed pose, the
      robot acts on its belief and moves by the truth (docs/realism.md).
    - ``movers``: people walking through the map, a preset of ``movers.MOVER_PRESETS``
      (``"static"``, the default and the paper's frozen world; ``"office"``, a few people;
      ``"crowd"``, tens) or a ``MoverConfig``; ``movers_settings`` changes its fields
      (``{"count": 8}``). The LiDAR sees them, the fused map clears their ghosts, and they block
      the robot (docs/movers.md).
    - ``cell_size``: metres per pixel for the sensor's and the odometry's figures; default the
      map's own (a ROS YAML's ``resolution``), else 0.05 m.
    - ``render_mode``: ``None``, ``"rgb_array"`` or ``"human"`` (a pygame window, drawn after
      every step; pygame is an optional extra and a display is needed).

    ## Information
    ``reset`` and ``step`` return ``info`` with: ``poses`` (poses so far, the rotation included),
    ``step_poses`` (poses of this step; at reset, the rotation's), ``completeness`` and
    ``completeness_reachable`` (% of the observable and of the reachable free space known, design
    §9), ``accuracy`` (% of known cells right), ``path_px`` (distance driven), ``markers_created``,
    ``markers_abandoned``, ``markers_alive``, ``decisions`` (targets set), ``map`` (the map's name)
    and ``potential`` (phi of the shaping, see Rewards). ``step`` adds ``invalid_action`` (an empty
    slot, a marker not alive or a point off the map was asked for: see Action Space),
    ``targets`` (targets the step set: 1, more with ``decision="region"``), the map's and the
    pose's quality (``occupied_precision``, ``occupied_recall``, ``false_free``,
    ``pose_error_rms_px``, ``collisions``, ``false_markers``, and ``lost``: the belief left the map,
    which ends the episode), what the movers did (``ghost_cells``, ``mover_collisions``,
    ``abandoned_by_movers``),
    and ``target_end``, how the step's (last) target ended: ``state.END_REACHED`` 1,
    ``END_REMOVED`` 2 (A4 removed it), ``END_ABANDONED`` 3 (replans, paths or the pose cap ran out;
    its spot is blocked), ``END_PRUNED`` 4 (the pruning rule dropped it), 0 when the step had no
    target.
    ``metrics()`` gives these and more (poses per target end, targets capped, markers pruned).

    ## Registered ids
    - ``MarsExplore-v0``: this class, every argument at its default (map1 unless ``map=``).
    - ``MarsExplore-Map1-v0``, ``-Map2-v0``, ``-Map3-v0``: the built-in map with its own preset.
    - ``MarsExplore-Generated-v0``: a generated map per episode (``mapgen.MapSampler``: the four
      families at 200 x 300 px in the map3 style, map seeds 0-99,999) with the map3 preset.

    ## Version History
    - v0, unreleased (after 0.1.0): a step keeps its target until the target ends, as Algorithm 1
      does (``target_end``; a pose cap per target in place of a pose budget per step); action
      types (``slot``, ``marker``, ``goal``) in place of ``step_marker``, ``step_goal`` and
      ``finish``; observation v2 the default (v1 selectable); a map that is not built in gets
      the map2 robot (was map1); completeness leaves out thin free space (``World.thin_free``).
      Results of 0.1.0 are not comparable; the id stays v0 until the first release.
    - v0, 0.1.0: the first build (slot actions with a pose budget per step, observation v1).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(
        self,
        map: MapSpec | Sequence[MapSpec] | Callable[[np.random.Generator], World] = "map1",
        preset: str | RobotConfig | None = None,
        robot: dict | None = None,
        planner: str = "a5",
        completion_check: bool = False,
        max_markers: int = 32,
        target_pose_cap: int | None = None,
        prune_unreachable: bool | None = None,
        blocks: str = "local",
        retrace: bool = True,
        follow_replan: bool = False,
        max_episode_poses: int | None = None,
        reward_scale: float = 1000.0,
        reward_unit: str = "pose",
        coverage_penalty: bool = True,
        shaping_gamma: float | None = None,
        plan_on: str = "knowledge",
        end_on_empty: bool = True,
        observation: str = "v2",
        marker_features: tuple[str, ...] = (),
        critic_truth: bool = False,
        sensor: str | SensorConfig = "ideal",
        sensor_settings: dict | None = None,
        pose: str | PoseConfig = "exact",
        pose_settings: dict | None = None,
        movers: str | MoverConfig = "static",
        movers_settings: dict | None = None,
        cell_size: float | None = None,
        action_type: str = "slot",
        decision: str = "target",
        render_mode: str | None = None,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        # numpy scalars are as good as Python numbers here (they come from arrays and sweeps)
        if isinstance(max_markers, bool) or not isinstance(max_markers, numbers.Integral) or max_markers < 1:
            raise ValueError(f"max_markers must be an integer >= 1, got {max_markers!r}")
        max_markers = int(max_markers)
        if isinstance(reward_scale, bool) or not isinstance(reward_scale, numbers.Real) or not reward_scale > 0:
            raise ValueError(f"reward_scale must be a number > 0, got {reward_scale!r}")
        if reward_unit not in REWARD_UNITS:
            raise ValueError(f"reward_unit must be one of {list(REWARD_UNITS)}, got {reward_unit!r}")
        self.reward_unit = reward_unit
        for name, value in (("target_pose_cap", target_pose_cap), ("max_episode_poses", max_episode_poses)):
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1):
                raise ValueError(f"{name} must be an integer >= 1 or None, got {value!r}")
        if shaping_gamma is not None and (isinstance(shaping_gamma, bool) or not isinstance(shaping_gamma, numbers.Real)
                                          or not 0.0 < shaping_gamma <= 1.0):
            raise ValueError(f"shaping_gamma must be a number in (0, 1] or None, got {shaping_gamma!r}")
        self.shaping_gamma = None if shaping_gamma is None else float(shaping_gamma)
        if decision not in DECISIONS:
            raise ValueError(f"decision must be one of {list(DECISIONS)}, got {decision!r}")
        if decision == "region" and action_type == "goal":
            raise ValueError("decision='region' holds a marker's region: it needs slot or marker actions, "
                             "not action_type='goal'")
        for name, value in (("end_on_empty", end_on_empty), ("completion_check", completion_check),
                            ("coverage_penalty", coverage_penalty), ("prune_unreachable", prune_unreachable),
                            ("retrace", retrace), ("follow_replan", follow_replan),
                            ("critic_truth", critic_truth)):
            # bool("no") is True: a switch takes a bool (numpy's too), or None where it has a default
            if not isinstance(value, (bool, np.bool_)) and not (value is None and name == "prune_unreachable"):
                raise ValueError(f"{name} must be True or False, got {value!r}")
        check_planning(planner, plan_on)  # here, not at the first reset
        if blocks not in BLOCK_RULES:
            raise ValueError(f"blocks must be one of {list(BLOCK_RULES)}, got {blocks!r}")
        self.blocks = blocks
        self.retrace = bool(retrace)
        self.follow_replan = bool(follow_replan)
        if robot is not None and not isinstance(robot, dict):
            raise ValueError(f"robot must be a dict of preset settings (e.g. {{'max_range': 70}}), got {robot!r}")
        self.decision = decision
        self.render_mode = render_mode
        self.plan_on = plan_on
        self.end_on_empty = bool(end_on_empty)
        self.planner = planner
        self.completion_check = bool(completion_check)
        self.max_markers = max_markers
        self.reward_scale = float(reward_scale)
        self.coverage_penalty = bool(coverage_penalty)
        for name, value in (("sensor_settings", sensor_settings), ("pose_settings", pose_settings),
                            ("movers_settings", movers_settings)):
            if value is not None and not isinstance(value, dict):
                raise ValueError(f"{name} must be a dict of settings (e.g. {{'dropout': 0.05}}), got {value!r}")
        self.sensor = sensor_preset(sensor, **(sensor_settings or {}))
        self.pose = pose_preset(pose, **(pose_settings or {}))
        self.movers = mover_preset(movers, **(movers_settings or {}))
        self.cell_size = None if cell_size is None else check_cell_size(cell_size)
        self._worlds = self._load_maps(map)
        if preset is None:
            preset = _default_preset(self._worlds)
        self.config = _make_config(preset, robot or {})
        # poses per unit of reward: the step's poses and the uncovered charge are divided by it
        unit = self.config.max_range / self.config.speed_px if reward_unit == "range_time" else 1.0
        self.reward_poses = self.reward_scale * unit
        self.target_pose_cap_arg = None if target_pose_cap is None else int(target_pose_cap)
        self.prune_unreachable = PRUNE_DEFAULT if prune_unreachable is None else bool(prune_unreachable)
        self._episode_budget_arg = None if max_episode_poses is None else int(max_episode_poses)
        self.observer = make_observation(observation, max_markers, marker_features)
        self.observation_space = self.observer.space()
        self.critic_truth = CriticTruth() if critic_truth else None
        if self.critic_truth is not None:
            if observation == "none":
                raise ValueError("critic_truth=True goes with a marker observation, not observation='none'")
            self.observation_space = spaces.Dict({**self.observation_space.spaces, TRUTH_KEY: CriticTruth.space()})
        self.action_type = make_action(action_type)
        self.action_space = self.action_type.space(self)
        self.explorer: Explorer | None = None
        self._slots: Slots | None = None
        self._explorers: dict[int, Explorer] = {}
        self._terminal = False
        self._viewer = None

    # --- set-up ---------------------------------------------------------------------------------
    @staticmethod
    def _load_maps(map_spec) -> list[World] | Callable:
        if callable(map_spec) and not isinstance(map_spec, (World, np.ndarray)):
            return map_spec
        if isinstance(map_spec, (str, os.PathLike, np.ndarray, World)):
            return [load_map(map_spec)]
        if not isinstance(map_spec, Sequence):
            raise ValueError(f"map must be a built-in name, a file, an array, a World, a list of them or a "
                             f"callable(np_random) -> map; got {type(map_spec).__name__} {map_spec!r}")
        specs = list(map_spec)
        if not specs:
            raise ValueError("map: an empty sequence of maps")
        return [load_map(m) for m in specs]

    def largest_map_shape(self) -> tuple[float, float]:
        """(height, width) of the largest map this env may draw, in pixels: the goal action's
        bounds (inf for a map source of unknown size)."""
        if callable(self._worlds):
            size = getattr(self._worlds, "size", None)
            return (float(size[0]), float(size[1])) if size is not None else (math.inf, math.inf)
        return (float(max(w.height for w in self._worlds)), float(max(w.width for w in self._worlds)))

    def _pick_world(self) -> tuple[int, World]:
        if callable(self._worlds):
            world = self._worlds(self.np_random)
            if not isinstance(world, World):
                world = load_map(world)
            return -1, world
        i = int(self.np_random.integers(len(self._worlds))) if len(self._worlds) > 1 else 0
        return i, self._worlds[i]

    def _episode_budget(self, world: World) -> int:
        speed = self.config.speed_px
        return self._episode_budget_arg or int(math.ceil(200 * (world.height + world.width) / speed))

    # --- Gymnasium API --------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        index, world = self._pick_world()
        if index >= 0 and index in self._explorers:
            explorer = self._explorers[index]
        else:
            explorer = Explorer(world, self.config, planner=self.planner,
                                completion_check=self.completion_check, plan_on=self.plan_on,
                                end_on_empty=self.end_on_empty, target_pose_cap=self.target_pose_cap_arg,
                                prune_unreachable=self.prune_unreachable, blocks=self.blocks,
                                retrace=self.retrace, follow_replan=self.follow_replan,
                                sensor=self.sensor, pose=self.pose, cell_size=self.cell_size,
                                movers=self.movers)
            if index >= 0:
                self._explorers[index] = explorer
        explorer.pose_hook = options.get("pose_hook")
        explorer.reset(rng=self.np_random, start=options.get("start"))
        self.explorer = explorer
        self.max_episode_poses = self._episode_budget(world)
        self._terminal = False
        self._slots = Slots(explorer, self.observer)
        if self.critic_truth is not None:
            self.critic_truth.reset(explorer)
        self._obs = self._observe()
        self._potential = self.potential()
        if self.render_mode == "human":
            self.render()
        info = self._info(step_poses=explorer.poses)
        info["potential"] = self._potential
        return self._obs, info

    def step(self, action):
        if self.explorer is None:
            raise RuntimeError("call reset() before step()")
        if self._terminal:
            raise RuntimeError("the episode has ended; call reset()")
        target = self.action_type.target(self, action)
        if target.finish:  # a goal-driven agent found nothing left to explore
            self.explorer.finish()
        return self._step_to(target.marker_id, target.invalid, goal=target.goal)

    def slot_ids(self) -> np.ndarray:
        """The ids of the markers in the observation's slots, slot by slot (read-only)."""
        if self._slots is None:
            raise RuntimeError("call reset() before slot_ids()")
        return self._slots.ids

    def knowledge_view(self) -> np.ndarray:
        """G, the knowledge map (150 unknown, 255 free, 0 occupied), read-only."""
        return _readonly_view(self.explorer.grid)

    def obstacle_distance_view(self) -> np.ndarray:
        """Squared distance (px^2, int32) from each cell to the nearest known obstacle of G, as the
        planners read it (capped far away), read-only: what A*'s passability rule needs."""
        return _readonly_view(self.explorer.d2)

    def robot_pose(self) -> tuple[float, float, float]:
        """The robot's (x, y, theta) in pixels and radians."""
        return self.explorer.pose

    def ground_truth_view(self) -> np.ndarray:
        """The map itself (True where free), read-only: only for agents that know the map by
        definition, the route baselines of design §12."""
        return _readonly_view(self.explorer.world.free)

    def _step_to(self, marker_id: int | None, invalid: bool, goal: tuple[float, float] | None = None):
        ex = self.explorer
        k0 = ex.poses
        targets = 0
        if not ex.done and (marker_id is not None or goal is not None):
            region = self._region_of(marker_id) if self.decision == "region" and goal is None else None
            while True:
                if goal is not None:
                    ex.set_goal(*goal)
                else:
                    ex.set_target(marker_id)
                targets += 1
                # Algorithm 1: the target is kept until it ends (reached, removed, abandoned, pruned);
                # the explorer's pose cap per target bounds the step, the episode budget truncates it
                ex.advance(max(1, self.max_episode_poses - ex.poses))
                if region is None or ex.done or ex.poses >= self.max_episode_poses:
                    break
                view = ex.markers()
                left = np.flatnonzero(np.isin(view.ids, region))
                if left.size == 0:
                    break
                marker_id = ttr_among(view, left)
        used = ex.poses - k0
        terminated = ex.done
        truncated = not terminated and ex.poses >= self.max_episode_poses
        reward = -used / self.reward_poses
        if (terminated or truncated) and self.coverage_penalty:
            reward -= self.uncovered_charge() / self.reward_poses
        potential = 0.0 if terminated else self.potential()
        if self.shaping_gamma is not None:
            reward += self.shaping_gamma * potential - self._potential
        self._potential = potential
        self._terminal = terminated or truncated
        self._slots = Slots(ex, self.observer)  # the slot order of this step, for the observer and the action
        self._obs = self._observe()
        info = self._info(step_poses=used, exact=self._terminal)
        info["invalid_action"] = invalid
        info["target_end"] = ex.target_end
        info["targets"] = targets
        info["potential"] = potential
        if self.render_mode == "human":
            self.render()
        return self._obs, float(reward), bool(terminated), bool(truncated), info

    def _observe(self) -> dict[str, np.ndarray]:
        obs = self.observer.observe(self.explorer, self.max_episode_poses, self._slots)
        if self.critic_truth is not None:
            obs[TRUTH_KEY] = self.critic_truth.observe(self.explorer)
        return obs

    def _region_of(self, marker_id: int) -> np.ndarray:
        """Ids of the markers in the cluster of ``marker_id`` now (links under 1.5 gamma)."""
        view = self.explorer.markers()
        at = np.flatnonzero(view.ids == marker_id)
        if at.size == 0:
            return np.array([marker_id], dtype=np.int64)  # set_target names the bad id
        labels = cluster_labels(view.x, view.y, CLUSTER_LINK_GAMMAS * self.config.gamma_px)
        return view.ids[labels == labels[at[0]]].copy()

    def uncovered_charge(self) -> float:
        """Poses charged for the observable free space still unknown (design §13)."""
        return self.explorer.observable_unknown / (2.0 * self.config.max_range * self.config.speed_px)

    def potential(self) -> float:
        """phi of the shaping: minus the charge for the observable free space still unknown, in reward units."""
        return -self.uncovered_charge() / self.reward_poses

    def _info(self, step_poses: int, exact: bool = True) -> dict[str, Any]:
        m = self.explorer.metrics(exact=exact)
        return {
            "poses": m["poses"],
            "step_poses": int(step_poses),
            "completeness": m["completeness"],
            "completeness_reachable": m["completeness_reachable"],
            "accuracy": m["accuracy"],
            "path_px": m["path_px"],
            "markers_created": m["markers_created"],
            "markers_abandoned": m["markers_abandoned"],
            "markers_alive": m["markers_alive"],
            "decisions": m["decisions"],
            "map": self.explorer.world.name,
            # how right the map and the pose are (docs/realism.md); exact and 1.0 with the ideal robot
            "occupied_precision": m["occupied_precision"],
            "occupied_recall": m["occupied_recall"],
            "false_free": m["false_free"],
            "pose_error_rms_px": m["pose_error_rms_px"],
            "collisions": m["collisions"],
            "false_markers": m["false_markers"],
            "lost": m["lost"],
            # what the movers did (docs/movers.md); 0 in the static world
            "ghost_cells": m["ghost_cells"],
            "stale_ghost_cells": m["stale_ghost_cells"],
            "mover_collisions": m["mover_collisions"],
            "abandoned_by_movers": m["abandoned_by_movers"],
        }

    def action_masks(self) -> np.ndarray:
        """Occupied slots (the first min(K, markers alive)); with none (a finished episode) slot 0,
        so that one action stays valid."""
        mask = np.zeros(self.max_markers, dtype=bool)
        n = self.explorer.n_markers if self.explorer is not None else 0
        mask[: max(1, min(self.max_markers, n))] = True
        return mask

    def marker_view(self) -> MarkerView:
        """The whole marker list, read-only (for scripted policies): the view the step's slots index."""
        if self._slots is None:
            raise RuntimeError("call reset() before marker_view()")
        return self._slots.view

    def metrics(self) -> dict:
        return self.explorer.metrics()

    def render(self):
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. You can specify the "
                "render_mode at initialization, e.g. gym.make(\"MarsExplore-v0\", render_mode=\"rgb_array\")")
            return None
        if self.explorer is None:
            raise RuntimeError("call reset() before render()")
        frame = render_frame(self.explorer)
        if self.render_mode == "rgb_array":
            return frame
        if self._viewer is None:
            try:
                self._viewer = HumanViewer("MarsExplore-v0", fps=self.metadata["render_fps"])
            except PygameMissing as exc:
                raise gym.error.DependencyNotInstalled(str(exc)) from exc
        self._viewer.show(frame)
        return None

    def save_map(self, path: str | os.PathLike, scale: float = 1.0):
        """Write the current (final) map with path and markers as PNG."""
        return write_final_map(self.explorer, path, scale=scale)

    def close(self):
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None


def _readonly_view(array: np.ndarray) -> np.ndarray:
    """A read-only view of the core's array, no copy: it follows the episode."""
    view = array.view()
    view.setflags(write=False)
    return view


def _default_preset(worlds) -> str:
    if callable(worlds):
        return default_preset_name(None)
    names = {default_preset_name(w.builtin_name) for w in worlds}
    if len(names) > 1:
        raise ValueError(f"map: the maps call for different robot presets {sorted(names)}; pass preset=")
    return names.pop()


def _make_config(preset_name: str | RobotConfig, overrides: dict) -> RobotConfig:
    if isinstance(preset_name, RobotConfig):
        return preset_name.replace(**overrides) if overrides else preset_name
    return preset(preset_name, **overrides)
