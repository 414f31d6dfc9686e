"""Robot models: one URDF -> one Pinocchio model and one MuJoCo scene, plus the simulation harness."""

import os

# Offscreen rendering on a headless machine: MuJoCo picks its GL backend when it is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")

from robots.actuator import JointCommand, apply_actuator_law
from robots.config import ROBOTS, ContactPoint, RobotConfig, available_robots, get_config
from robots.model import Robot, load_robot

__all__ = [
    "ROBOTS",
    "ContactPoint",
    "JointCommand",
    "Robot",
    "RobotConfig",
    "apply_actuator_law",
    "available_robots",
    "get_config",
    "load_robot",
]
