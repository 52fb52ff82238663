"""Domain randomisation for training: a robot and a map drawn afresh at every episode.

A curriculum entry fixes one robot for a worker's whole stage, so a policy sees a handful of robots
and learns them, not what lies between (issue 25 found the shipped model 1.13x ttr's poses with the
map1 robot, which one worker of one stage ran). With ``domain`` in a worker's env section, each
episode draws a point on the chain of robot presets (map3 - map2 - map1 of Table 3) and takes the
range, obstacle distance and radius at that point (geometric interpolation between the two presets
either side), a speed of its own (a multiple of the interpolated ``m2p``), and a generated map of a
training seed, in the nearest preset's style, of a size scaled as the presets' training maps are.

``RandomisedEnv`` is a Gymnasium env over a ``MarsExploreEnv`` it makes again at every reset with
the drawn robot and map. The spaces do not change (observation v2 is in the robot's units, design
§14; the actions are slots), and every draw comes from the env's ``np_random``, so an episode is
fixed by the seed of its reset.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

from mars_gym.config import PRESETS
from mars_gym.mapgen import ALL_FAMILIES, FAMILIES, generate
from mars_gym.world import World

__all__ = ["DomainRandomisation", "RandomisedEnv", "BASE_SIZES", "domain_from_table"]

#: (height, width) of the maps each preset's robot trains on at scale 1 (ppo.yaml's and its
#: validation sets': the map3 robot on 200 x 300, map2's on 400 x 600, map1's on 600 x 900); each
#: preset's name is also a map style of ``mapgen.STYLES``
BASE_SIZES = {"map3": (200, 300), "map2": (400, 600), "map1": (600, 900)}
#: the keys a ``domain`` table may give, with their defaults
DOMAIN_DEFAULTS = {"presets": ["map3", "map2", "map1"], "speed": [0.8, 4.0], "max_m2p": 30.0,
                   "size_scale": [0.75, 1.25]}


class DomainRandomisation:
    """The draw of one episode's robot and map.

    - ``presets``: the chain of robot presets, in order; a draw lies uniformly on it, and its range,
      obstacle distance and radius are the geometric interpolation of the two presets either side
      (rounded to whole pixels, the radius kept below the obstacle distance).
    - ``speed``: (low, high), drawn log-uniformly: the robot's ``m2p`` (pixels per metre, so its
      speed in px a pose) over the interpolated presets' ``m2p``, capped at ``max_m2p``. The defaults
      span every validation robot: the map3 robot from its own speed (m2p 5) to 4x it (training's
      base, m2p 20), map2's and map1's about their own (15 and 30).
    - ``size_scale``: (low, high), drawn log-uniformly: the map's size over the interpolated
      ``BASE_SIZES`` of the presets either side.
    - ``families``, ``seeds``: the generator families and the training map seeds.
    """

    def __init__(self, presets=("map3", "map2", "map1"), speed=(0.8, 4.0), max_m2p: float = 30.0,
                 size_scale=(0.75, 1.25), families=FAMILIES, seeds=range(0, 100_000)):
        presets = tuple(presets)
        if len(presets) < 2:
            raise ValueError(f"domain: 'presets' needs two robot presets or more to draw between, got {list(presets)}")
        for name in presets:
            if name not in PRESETS or name not in BASE_SIZES:
                raise ValueError(f"domain: unknown robot preset {name!r} in 'presets'; known: {sorted(BASE_SIZES)}")
        for key, pair in (("speed", speed), ("size_scale", size_scale)):
            if len(pair) != 2 or not all(isinstance(v, (int, float)) and v > 0 for v in pair) or pair[0] > pair[1]:
                raise ValueError(f"domain: {key!r} must be [low, high] with 0 < low <= high, got {list(pair)}")
        if isinstance(max_m2p, bool) or not isinstance(max_m2p, (int, float)) or not max_m2p > 0:
            raise ValueError(f"domain: 'max_m2p' must be a number > 0, got {max_m2p!r}")
        for family in families:
            if family not in ALL_FAMILIES:
                raise ValueError(f"domain: unknown map family {family!r}; known: {list(ALL_FAMILIES)}")
        if len(seeds) == 0:
            raise ValueError("domain: no map seeds to draw from")
        self.presets = presets
        self.speed = (float(speed[0]), float(speed[1]))
        self.max_m2p = float(max_m2p)
        self.size_scale = (float(size_scale[0]), float(size_scale[1]))
        self.families = tuple(families)
        self.seeds = seeds

    def draw(self, rng: np.random.Generator) -> dict:
        """One episode: ``preset`` (the nearest preset, whose style the map takes), ``robot`` (the
        overrides over it), ``style``, ``size``, ``family`` and ``seed`` of the map."""
        u = rng.uniform(0.0, len(self.presets) - 1)
        i = min(int(u), len(self.presets) - 2)
        f = u - i
        a, b = PRESETS[self.presets[i]], PRESETS[self.presets[i + 1]]

        def between(x: float, y: float) -> float:
            return x ** (1.0 - f) * y ** f

        obstacle_dist = max(2, round(between(a.obstacle_dist, b.obstacle_dist)))
        robot = {"max_range": max(obstacle_dist + 1, round(between(a.max_range, b.max_range))),
                 "obstacle_dist": obstacle_dist,
                 "radius": min(obstacle_dist - 1, max(1, round(between(a.radius, b.radius)))),
                 "m2p": min(self.max_m2p, between(a.m2p, b.m2p) * _log_uniform(rng, *self.speed))}
        nearest = self.presets[i + int(f >= 0.5)]
        scale = _log_uniform(rng, *self.size_scale)
        (ha, wa), (hb, wb) = BASE_SIZES[self.presets[i]], BASE_SIZES[self.presets[i + 1]]
        size = (max(64, round(between(ha, hb) * scale)), max(64, round(between(wa, wb) * scale)))
        family = self.families[int(rng.integers(len(self.families)))]
        seed = int(self.seeds[int(rng.integers(len(self.seeds)))])
        return {"preset": nearest, "robot": robot, "style": nearest,
                "size": size, "family": family, "seed": seed}

    def world(self, episode: dict) -> World:
        grid = generate(episode["family"], *episode["size"], seed=episode["seed"], style=episode["style"])
        return World.from_image(grid, name=f"{episode['family']}_{episode['style']}_{episode['seed']}")

    def __repr__(self) -> str:
        return (f"DomainRandomisation(presets={list(self.presets)}, speed={list(self.speed)}, max_m2p={self.max_m2p}, "
                f"size_scale={list(self.size_scale)}, families={list(self.families)}, seeds={self.seeds})")


def _log_uniform(rng: np.random.Generator, low: float, high: float) -> float:
    return float(math.exp(rng.uniform(math.log(low), math.log(high)))) if high > low else float(low)


def domain_from_table(table, families, seeds) -> DomainRandomisation:
    """A ``DomainRandomisation`` from a config's ``domain`` table (``true`` for the defaults), named
    on a bad key."""
    if table is True:
        table = {}
    if not isinstance(table, dict):
        raise ValueError(f"'domain' must be true or a table of {sorted(DOMAIN_DEFAULTS)}, got {table!r}")
    unknown = sorted(set(table) - set(DOMAIN_DEFAULTS))
    if unknown:
        raise ValueError(f"unknown key(s) {[f'domain.{k}' for k in unknown]}; known: {sorted(DOMAIN_DEFAULTS)}")
    given = {**DOMAIN_DEFAULTS, **table}
    return DomainRandomisation(given["presets"], given["speed"], given["max_m2p"], given["size_scale"], families, seeds)


class RandomisedEnv(gym.Env):
    """``MarsExplore-v0`` with a robot and a map drawn at every reset (``DomainRandomisation``).

    ``env_kwargs`` are the ``MarsExploreEnv`` keywords that stay (observation, sensor, pose,
    rewards, ...); ``map``, ``preset`` and ``robot`` are drawn. ``episode`` says what the last
    reset drew; ``action_masks`` and ``unwrapped``'s views are the inner env's.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, domain: DomainRandomisation, **env_kwargs):
        from mars_gym.envs import MarsExploreEnv

        for key in ("map", "preset", "robot"):
            if key in env_kwargs:
                raise ValueError(f"RandomisedEnv draws {key!r} at every reset; do not give it")
        self.domain = domain
        self.env_kwargs = dict(env_kwargs)
        self.render_mode = self.env_kwargs.get("render_mode")
        first = domain.draw(np.random.default_rng(0))
        self.env = MarsExploreEnv(map=np.full(first["size"], 255, dtype=np.uint8), preset=first["preset"],
                                  robot=first["robot"], **self.env_kwargs)
        self.observation_space = self.env.observation_space
        self.action_space = self.env.action_space
        self.episode: dict | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        from mars_gym.envs import MarsExploreEnv

        super().reset(seed=seed)
        episode = self.domain.draw(self.np_random)
        self.env.close()
        self.env = MarsExploreEnv(map=self.domain.world(episode), preset=episode["preset"], robot=episode["robot"],
                                  **self.env_kwargs)
        self.episode = episode
        return self.env.reset(seed=int(self.np_random.integers(2**31)), options=options)

    def step(self, action):
        return self.env.step(action)

    def action_masks(self) -> np.ndarray:
        return self.env.action_masks()

    def render(self):
        return self.env.render()

    def close(self):
        self.env.close()
