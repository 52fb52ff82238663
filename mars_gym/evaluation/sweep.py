"""The runs of a sweep: which maps, agents and seeds, how each run is keyed, and one run's work.

A map is known by its contents (``World.digest``), not its file name: two files called
``map.png`` in two folders are two maps (labelled by their folders), and an edited map is a new
one that is run again. An agent is a registry name with optional parameters
(``mst:rho=5,mu=2``); the parameters are part of its label and recorded with each run.
"""

from __future__ import annotations

import json
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import agents
from mars_gym.config import parse_value
from mars_gym.world import MapError, World, builtin_map_names

__all__ = ["MapEntry", "AgentSpec", "RunTask", "expand_maps", "parse_agent", "run_key", "run_slot", "run_task",
           "BUILTIN_SET"]

BUILTIN_SET = "built-in"
FILES_SET = "files"


@dataclass
class MapEntry:
    label: str  # readable and unique within the sweep
    source: str  # a built-in name or a path
    map_set: str  # the --maps argument it came from (a folder's name, "built-in" or "files")
    world: World = field(repr=False)

    @property
    def digest(self) -> str:
        return self.world.digest()


@dataclass(frozen=True)
class AgentSpec:
    name: str
    params: dict
    #: what else makes the agent itself (``Agent.identity``: a learned selector's model digest),
    #: recorded in ``agent_params`` and part of the run key, so that a new model is run again
    identity: dict = field(default_factory=dict)
    #: the env settings the agent fixes itself (``Agent.env_options``: its action type and the like)
    env_options: dict = field(default_factory=dict)

    @property
    def chooses_marker(self) -> bool:
        """It decides by picking a marker (its action type says so), as Algorithm 1 does."""
        from mars_gym.envs.action import make_action

        return make_action(self.env_options.get("action_type", "slot")).chooses_marker

    def takes(self, setting: str) -> bool:
        """Whether a sweep's marker-choosing ``setting`` (``completion_check``, ``planner``,
        ``decision``) applies to this agent: it picks markers and does not fix the setting itself."""
        return self.chooses_marker and setting not in self.env_options

    @property
    def label(self) -> str:
        if not self.params:
            return self.name
        return self.name + ":" + ",".join(f"{k}={v}" for k, v in sorted(self.params.items()))

    @property
    def params_json(self) -> str:
        both = {**self.params, **self.identity}
        return json.dumps(both, sort_keys=True) if both else ""


def parse_agent(text: str, option: str = "--agents", seed_option: str = "--seeds") -> AgentSpec:
    """``mst`` or ``mst:rho=5,mu=2``: a registry name and its parameters, checked by making it
    (errors name ``option``, the command line's flag)."""
    name, _, rest = text.partition(":")
    params: dict = {}
    for item in filter(None, rest.split(",")):
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"{option} {text!r}: parameters are KEY=VALUE, separated by commas")
        if key == "seed":
            raise ValueError(f"{option} {text!r}: the seed comes from {seed_option}")
        if key in params:
            raise ValueError(f"{option} {text!r}: {key!r} given twice")
        params[key] = parse_value(value)
    if name not in agents.names():
        raise ValueError(f"{option}: unknown agent {name!r}; known agents: {agents.names()}")
    agent = agents.make(name, seed=0, **params)  # a bad parameter fails here, naming the agent
    return AgentSpec(name, params, dict(getattr(agent, "identity", None) or {}), dict(agent.env_options))


def expand_maps(specs: list[str], notes: list[str] | None = None) -> list[MapEntry]:
    """Every map of ``--maps`` (built-in names, files, folders of .png / .yaml), loaded once.

    Labels are file stems, made unique by their folders where stems collide; the same contents
    given twice are one map (``notes``, when given, gets a line for each such file)."""
    found: list[tuple[str, Path | str, str]] = []  # (stem, source, map set)
    for spec in specs:
        p = Path(spec)
        if spec in builtin_map_names():
            found.append((spec, spec, BUILTIN_SET))
        elif p.is_dir():
            files = sorted([*p.glob("*.png"), *p.glob("*.pgm"), *p.glob("*.yaml"), *p.glob("*.yml")])
            # a map_server image beside its YAML is one map, read through the YAML
            yaml_images = set()
            for f in files:
                if f.suffix in (".yaml", ".yml"):
                    yaml_images |= {f.with_suffix(s) for s in (".pgm", ".png")}
            files = [f for f in files if f not in yaml_images]
            if not files:
                raise MapError(f"--maps {spec!r}: the folder holds no .png, .pgm or .yaml map")
            found += [(f.stem, f, p.resolve().name or spec) for f in files]
        elif p.is_file():
            found.append((p.stem, p, FILES_SET))
        else:
            raise MapError(f"--maps {spec!r}: no such file or folder, and not a built-in map ({builtin_map_names()})")
    entries: list[MapEntry] = []
    seen: dict[str, MapEntry] = {}
    for stem, source, map_set in found:
        world = World.from_file(source)  # unreadable maps fail here
        if world.digest() in seen:  # the same map twice (a path and its built-in name, a copy): run once
            if notes is not None and str(source) != seen[world.digest()].source:
                notes.append(f"note: {source} has the same contents as {seen[world.digest()].source}: "
                             "it is run once, as the latter")
            continue
        entry = MapEntry(stem, str(source), map_set, world)
        seen[world.digest()] = entry
        entries.append(entry)
    stems = [e.label for e in entries]
    for e in entries:
        if stems.count(e.label) > 1:
            e.label = _distinct_label(Path(e.source), [Path(o.source) for o in entries if o.label == e.label])
    return entries


def _distinct_label(path: Path, clashing: list[Path]) -> str:
    """The shortest tail of the path (folders/stem) that no other clashing path shares."""
    parts = path.resolve().with_suffix("").parts
    for n in range(2, len(parts) + 1):
        tail = parts[-n:]
        if all(Path(o).resolve().with_suffix("").parts[-n:] != tail for o in clashing if o != path):
            return "/".join(tail)
    return "/".join(parts)


@dataclass(frozen=True)
class RunTask:
    """One run of a sweep: a map, a robot, an agent with its env settings, a seed."""

    map: str  # the map's label
    map_digest: str  # its contents
    map_set: str
    path: str  # a built-in name or a file, for a worker to load
    preset: str
    agent: str  # the agent's label: name, parameters, variant suffixes (+cc, @astar)
    agent_name: str
    params: dict  # the agent's parameters
    agent_params: str  # params and identity as JSON: part of the run key
    env: dict  # env keywords over the agent's own options
    seed: int
    settings: str  # the settings key (preset, overrides, prune, decision)
    overrides: dict  # robot overrides
    cost: float = 0.0  # a rough size, to start the longest first
    image: bool = False  # also render the final map
    sensor: str = "ideal"  # the LiDAR's preset (part of the settings key when not ideal)
    pose: str = "exact"  # how the robot knows its pose (likewise)
    movers: str = "static"  # people walking through the map (likewise)
    movers_settings: tuple = ()  # (field, value) pairs over the movers' preset: ``retry_blocked``

    def movers_config(self):
        from mars_gym.movers import mover_preset

        return mover_preset(self.movers, **dict(self.movers_settings))

    def row(self) -> dict:
        """The fields a runs.csv row keeps of its task."""
        row = {k: getattr(self, k) for k in ("map", "map_digest", "map_set", "preset", "agent", "agent_params",
                                             "seed", "settings", "sensor", "pose")}
        row["movers"] = self.movers_config().key()  # the preset's name, or it with the fields changed
        return row

    def slot(self) -> tuple:
        return run_slot(self.row())

    def key(self) -> tuple:
        return run_key(self.row())


def run_slot(row: dict) -> tuple:
    """Where a run stands in a sweep: the map's contents, robot, agent label (with its
    completion check and planner), seed and settings. One version of the agent fills it."""
    return row["map_digest"], row["preset"], row["agent"], str(row["seed"]), row["settings"]


def run_key(row: dict) -> tuple:
    """What makes two runs the same run: its slot and the agent's parameters and identity (its
    model, if it learned one), ``agent_params``."""
    return (*run_slot(row), row["agent_params"] or "")


def run_task(task: RunTask, world: World | None = None) -> dict:
    """One run, in a worker: its runs.csv row. A run that raises gives a row with ``error`` set
    (and no results), so that the sweep records it and goes on."""
    row = task.row()
    try:
        row.update(_run(task, world))
        row["error"] = ""
    except Exception as exc:  # noqa: BLE001 - every failure of a run is recorded, not raised
        last = traceback.extract_tb(exc.__traceback__)[-1]
        row["error"] = f"{type(exc).__name__}: {exc} ({Path(last.filename).name}:{last.lineno})"
    return row


def _run(task: RunTask, world: World | None) -> dict:
    from mars_gym.envs import MarsExploreEnv
    from mars_gym.evaluation.report import QUALITY_COLUMNS
    from mars_gym.render import encode_png, render_frame

    agent = agents.make(task.agent_name, seed=task.seed, **task.params)
    options = dict(agent.env_options)
    options.update(task.env)
    world = world if world is not None else World.from_file(task.path)
    if world.digest() != task.map_digest:
        raise MapError(f"map {task.path!r} changed on disk since the sweep started")
    env = MarsExploreEnv(map=world, preset=task.preset, robot=task.overrides, sensor=task.sensor, pose=task.pose,
                         movers=task.movers_config(), **options)
    result = agents.run_episode(agent, env, seed=task.seed)
    out = {"planner": env.planner, "prune": int(env.prune_unreachable), "follow_replan": int(env.follow_replan)}
    if task.image:
        # the final map comes back as PNG bytes, for the sweep to write: a worker on another
        # machine of a cluster could not write into the sweep's folder
        out["image_png"] = encode_png(render_frame(env.unwrapped.explorer, scale=0.5))
    metrics = env.unwrapped.metrics()
    out.update({k: metrics[k] for k in ("targets_capped", "markers_pruned", "poses_abandoned", "poses_pruned",
                                        *QUALITY_COLUMNS)})
    out["lost"] = int(out["lost"])
    out.update(result)
    env.close()
    return out
