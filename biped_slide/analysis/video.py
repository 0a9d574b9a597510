"""An animation of a run: the logged states replayed in PyBullet's software renderer, saved as a GIF.

Any engine's log can be replayed (the reference simulator's too): the
robot's joints are set to each logged q and PyBullet's TinyRenderer, which
needs no screen, draws the frame with the camera following the foot.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pybullet as pb
from PIL import Image

from biped_slide.model import BipedModel
from biped_slide.sim.terrain import Terrain


def write_video(
    model: BipedModel,
    terrain: Terrain,
    q: np.ndarray,
    dt: float,
    path: Path,
    fps: float = 25.0,
    size: tuple[int, int] = (480, 270),
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Render the configurations ``q`` (one row per tick of ``dt`` s) to an animated GIF at ``fps``."""
    from biped_slide.sim.pybullet_world import PyBulletWorld

    if not (fps > 0 and dt > 0):
        raise ValueError(f"fps and dt must be positive, got fps={fps!r}, dt={dt!r}")
    world = PyBulletWorld(model, 0.0, dt=dt, terrain=terrain)
    c = world.client
    stride = max(1, round(1.0 / (fps * dt)))
    frames: list[Image.Image] = []
    ticks = range(0, len(q), stride)
    width, height = size
    try:
        zero = np.zeros(model.nq)
        for i, k in enumerate(ticks):
            world.reset(q[k], zero)
            x = float(model.contact_point(q[k])[0])
            z = terrain.height(x)
            view = pb.computeViewMatrix([x, -3.2, z + 0.6], [x, 0.0, z + 0.45], [0, 0, 1], physicsClientId=c)
            proj = pb.computeProjectionMatrixFOV(40.0, width / height, 0.1, 20.0, physicsClientId=c)
            _, _, rgb, _, _ = pb.getCameraImage(
                width, height, view, proj, renderer=pb.ER_TINY_RENDERER, physicsClientId=c
            )
            frames.append(Image.fromarray(np.asarray(rgb, dtype=np.uint8).reshape(height, width, 4)[:, :, :3]))
            if progress is not None:
                progress(i + 1, len(ticks))
    finally:
        world.close()
    path.parent.mkdir(parents=True, exist_ok=True)
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=round(1000 / fps), loop=0)
    return path
