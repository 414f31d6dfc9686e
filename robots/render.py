"""Offscreen rendering with a camera that tracks the base (MuJoCo's EGL backend on a headless machine)."""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np

from robots.model import Robot

__all__ = ["VideoRecorder", "tracking_camera"]


def tracking_camera(robot: Robot, model: mujoco.MjModel) -> mujoco.MjvCamera:
    """A camera that follows the base, at a distance scaled to the robot's size."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    cam.trackbodyid = robot.mj_base_body
    cam.distance = 3.0 * float(robot.q_nominal[2]) + 0.6
    cam.elevation = -15.0
    cam.azimuth = 135.0
    return cam


class VideoRecorder:
    """Collects frames of a run and writes them to an MP4 (H.264 through imageio-ffmpeg).

    Args:
        robot: robot being simulated. model: the MjModel the simulation runs (it may be perturbed).
        path: output file. fps: frame rate. width, height: pixels.
    """

    def __init__(
        self, robot: Robot, model: mujoco.MjModel, path: str | Path, fps: int = 30, width: int = 640, height: int = 480
    ) -> None:
        self.path = Path(path)
        self.fps = fps
        self.renderer = mujoco.Renderer(model, height=height, width=width)
        self.camera = tracking_camera(robot, model)
        self.frames: list[np.ndarray] = []

    def frame_every(self, dt: float) -> int:
        """Physics steps between frames."""
        return max(1, int(round(1.0 / (self.fps * dt))))

    def __call__(self, data: mujoco.MjData) -> None:
        self.renderer.update_scene(data, camera=self.camera)
        self.frames.append(self.renderer.render().copy())

    def write(self) -> Path:
        import imageio.v2 as imageio

        self.path.parent.mkdir(parents=True, exist_ok=True)
        with imageio.get_writer(self.path, fps=self.fps, codec="libx264", quality=7, macro_block_size=8) as w:
            for f in self.frames:
                w.append_data(f)
        self.renderer.close()
        return self.path
