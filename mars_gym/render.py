"""Frames and final-map images: G in the paper's colours (unknown grey, free white, occupied
black), markers red, the driven path, the planned path, the robot and its target (Fig. 6); in a
world with movers, the movers and the ghosts they left in G (docs/movers.md)."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from .files import atomic_path, write_atomic

__all__ = ["render_frame", "encode_png", "PygameMissing", "write_png", "write_final_map", "HumanViewer",
           "VideoRecorder"]

MARKER = (220, 30, 30)
PATH = (40, 90, 230)
PLAN = (250, 160, 0)
ROBOT = (0, 170, 0)
TARGET = (255, 0, 255)
#: an imperfect robot's final map: G's mistakes against the truth, and the path it really drove
FALSE_FREE = (255, 140, 0)
MISSED = (0, 200, 200)
TRUE_PATH = (120, 200, 60)
#: a world with movers: the people, and the cells of G they left occupied (free in the static truth)
MOVER = (255, 190, 0)
GHOST = (190, 60, 220)


def render_frame(explorer, scale: float = 1.0, path: bool = True) -> np.ndarray:
    """An RGB uint8 image (H, W, 3) of the explorer's current state."""
    grid = explorer.grid
    rgb = np.repeat(grid[:, :, None], 3, axis=2).copy()
    if scale != 1.0:
        size = (max(1, round(grid.shape[1] * scale)), max(1, round(grid.shape[0] * scale)))
        rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_NEAREST)
    thick = max(1, round(scale * max(1.0, min(grid.shape) / 400)))
    moving = not explorer.movers_config.static
    if moving:
        ghosts = explorer.ghosts()
        if scale != 1.0:  # a ghost is a cell or two: any of it in a pixel shows
            ghosts = cv2.resize(ghosts.astype(np.float32), (rgb.shape[1], rgb.shape[0]),
                                interpolation=cv2.INTER_AREA) > 0
        rgb[ghosts] = GHOST
    if path and explorer.poses > 0:
        traj = explorer.trajectory[:, :2] * scale
        pts = np.round(traj).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(rgb, [pts], False, PATH, thick, lineType=cv2.LINE_AA)
    plan = explorer.plan
    if plan.shape[0] > 0:
        x, y = explorer.position
        pts = np.round(np.vstack([[x, y], plan]) * scale).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(rgb, [pts], False, PLAN, thick, lineType=cv2.LINE_AA)
    view = explorer.marker_list
    n = explorer.n_markers
    mr = max(1, round(2 * thick))
    for mx, my in zip(view.x[:n], view.y[:n]):
        cv2.circle(rgb, (round((mx + 0.5) * scale), round((my + 0.5) * scale)), mr, MARKER, -1)
    target = explorer.target_xy
    if target is not None:
        cv2.circle(rgb, (round(target[0] * scale), round(target[1] * scale)), 2 * mr + 1, TARGET, thick)
    if moving:
        r = max(1, round(explorer.crowd.radius * scale))
        for mx, my in explorer.mover_positions:
            cv2.circle(rgb, (round(mx * scale), round(my * scale)), r, MOVER, -1)
    x, y, theta = explorer.pose
    radius = max(2, round(explorer.config.radius * scale))
    centre = (round(x * scale), round(y * scale))
    cv2.circle(rgb, centre, radius, ROBOT, -1)
    tip = (round(centre[0] + 2 * radius * np.cos(theta)), round(centre[1] + 2 * radius * np.sin(theta)))
    cv2.line(rgb, centre, tip, ROBOT, thick)
    return rgb


def encode_png(rgb: np.ndarray) -> bytes:
    """An RGB (H, W, 3) or grey (H, W) image as PNG bytes."""
    image = rgb if rgb.ndim == 2 else cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    ok, data = cv2.imencode(".png", image)
    if not ok:
        raise OSError(f"could not encode a PNG of shape {rgb.shape}")
    return data.tobytes()


def write_png(path: str | os.PathLike, rgb: np.ndarray) -> Path:
    """Write an RGB (H, W, 3) or grey (H, W) image atomically (a temporary file renamed into place)."""
    return write_atomic(path, encode_png(rgb))


def write_final_map(explorer, path: str | os.PathLike, scale: float = 1.0, errors: bool | None = None) -> Path:
    """The Fig. 6 style final map of an explorer, as PNG. With ``errors`` (the default for an
    imperfect robot) G's mistakes against the truth have colours of their own: cells G calls free
    that are obstacles (``FALSE_FREE``) and obstacles bounding the observable space that G missed
    (``MISSED``), and the true path is drawn beside the believed one (``TRUE_PATH``)."""
    rgb = render_frame(explorer, scale=scale)
    if errors is None:
        errors = explorer.realism
    if errors:
        if explorer.poses > 0:
            traj = explorer.true_trajectory[:, :2] * scale
            pts = np.round(traj).astype(np.int32).reshape(-1, 1, 2)
            cv2.polylines(rgb, [pts], False, TRUE_PATH, 1, lineType=cv2.LINE_AA)
        false_free, missed = explorer.map_errors()
        for mask, colour in ((missed, MISSED), (false_free, FALSE_FREE)):  # on top: what the image is for
            if scale != 1.0:
                mask = cv2.resize(mask.view(np.uint8), (rgb.shape[1], rgb.shape[0]),
                                  interpolation=cv2.INTER_NEAREST) > 0
            rgb[mask] = colour
    return write_png(path, rgb)


class PygameMissing(RuntimeError):
    """The live view needs pygame, an optional extra (the env raises Gymnasium's
    ``DependencyNotInstalled`` for it)."""


class HumanViewer:
    """A live window (pygame, an optional extra, as in Gymnasium's classic-control envs); with
    ``fps``, ``show`` waits so that frames come at most ``fps`` a second."""

    def __init__(self, title: str = "mars_gym", max_side: int = 1000, fps: float | None = None):
        try:
            import pygame
        except ImportError as exc:
            raise PygameMissing("the live view needs pygame: pip install pygame (or mars_gym[viz])") from exc
        if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY") \
                and os.environ.get("SDL_VIDEODRIVER") not in ("dummy", "offscreen"):
            raise RuntimeError("the live view needs a display: none is set (DISPLAY is empty); "
                               "use --video FILE to record the run instead")
        self.pygame = pygame
        self.max_side = max_side
        self.title = title
        self.fps = fps
        self.screen = None
        self.clock = None

    def show(self, rgb: np.ndarray) -> None:
        pg = self.pygame
        h, w = rgb.shape[:2]
        scale = min(1.0, self.max_side / max(h, w))
        size = (max(1, int(w * scale)), max(1, int(h * scale)))
        if self.screen is None:
            pg.init()
            pg.display.set_caption(self.title)
            self.screen = pg.display.set_mode(size)
        if scale != 1.0:
            rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
        surface = pg.surfarray.make_surface(np.ascontiguousarray(rgb.transpose(1, 0, 2)))
        self.screen.blit(surface, (0, 0))
        pg.event.pump()
        pg.display.flip()
        if self.fps:
            self.clock = self.clock or pg.time.Clock()
            self.clock.tick(self.fps)

    def close(self) -> None:
        if self.screen is not None:
            self.pygame.display.quit()
            self.pygame.quit()
            self.screen = None


class VideoRecorder:
    """Frames to MP4 (OpenCV) or GIF (Pillow), written when closed; no display needed."""

    def __init__(self, path: str | os.PathLike, fps: int = 20, max_side: int = 800):
        self.path = Path(path)
        suffix = self.path.suffix.lower()
        if suffix not in (".mp4", ".gif"):
            raise ValueError(f"video {str(self.path)!r}: use a .mp4 or .gif file name")
        if suffix == ".gif":
            try:
                import PIL  # noqa: F401
            except ImportError as exc:
                raise RuntimeError("GIF output needs Pillow: pip install pillow (or write .mp4)") from exc
        self.fps = int(fps)
        self.max_side = max_side
        self.frames: list[np.ndarray] = []

    def add(self, rgb: np.ndarray) -> None:
        h, w = rgb.shape[:2]
        scale = min(1.0, self.max_side / max(h, w))
        if scale != 1.0:
            rgb = cv2.resize(rgb, (int(w * scale) // 2 * 2, int(h * scale) // 2 * 2), interpolation=cv2.INTER_AREA)
        self.frames.append(rgb)

    def close(self) -> Path | None:
        if not self.frames:
            return None
        with atomic_path(self.path) as tmp:
            if self.path.suffix.lower() == ".gif":
                from PIL import Image

                images = [Image.fromarray(f) for f in self.frames]
                images[0].save(tmp, save_all=True, append_images=images[1:], duration=int(1000 / self.fps), loop=0)
            else:
                h, w = self.frames[0].shape[:2]
                writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h))
                if not writer.isOpened():
                    raise RuntimeError(f"OpenCV cannot write MP4 to {self.path}")
                for f in self.frames:
                    writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
                writer.release()
        return self.path
