"""Every episode of the env as a ROS bag, whatever agent plays it (docs/replay.md)."""

from __future__ import annotations

import os
from pathlib import Path

import gymnasium as gym

from ..files import check_writable
from ..recording import RunRecorder

__all__ = ["RecordEpisodeBags"]


class RecordEpisodeBags(gym.Wrapper):
    """Writes each episode of a ``MarsExploreEnv`` as a rosbag2 folder,
    ``folder/{name_prefix}_{episode:06d}`` (``bags.write_bag``: /scan, /odom, /tf, /ground_truth
    and the final /map), when it ends (terminated or truncated), or at the next ``reset`` or at
    ``close`` if it was cut short; as Gymnasium's ``RecordVideo`` does for frames. It records
    every pose through the explorer's pose hook, beside a hook of the caller's
    (``options={"pose_hook": (n, fn)}``), so that training and evaluation runs can be opened in
    rviz or fed to another SLAM. Needs ``rosbags`` (``mars_gym[ros]``)."""

    def __init__(self, env: gym.Env, folder: str | os.PathLike, name_prefix: str = "episode"):
        super().__init__(env)
        from ..bags import typestore

        typestore()  # rosbags is there, before any episode
        self.folder = check_writable(folder, "folder", folder=True)
        self.name_prefix = name_prefix
        self.episode = 0
        self.written: list[Path] = []
        self._recorder: RunRecorder | None = None

    def reset(self, *, seed=None, options=None):
        self._write()  # an episode cut short by this reset is kept too
        options = dict(options or {})
        recorder = self._recorder = RunRecorder()
        theirs = options.get("pose_hook")

        def hook(explorer):
            recorder(explorer)
            if theirs is not None and explorer.poses % theirs[0] == 0:
                theirs[1](explorer)

        options["pose_hook"] = (1, hook)
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        out = self.env.step(action)
        if out[2] or out[3]:
            self._write()
        return out

    def close(self):
        self._write()
        super().close()

    def _write(self) -> None:
        recorder, self._recorder = self._recorder, None
        if recorder is None or not recorder.times:
            return
        from ..bags import write_bag

        explorer = self.env.unwrapped.explorer
        path = Path(self.folder) / f"{self.name_prefix}_{self.episode:06d}"
        self.written.append(write_bag(recorder.recording(), path, grid=explorer.grid,
                                      resolution=explorer.cell_size))
        self.episode += 1
