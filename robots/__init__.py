"""Robot models: one URDF -> one Pinocchio model and one MuJoCo scene, plus the simulation harness."""

import os

# Offscreen rendering on a headless machine: MuJoCo picks its GL backend when it is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")

from robots.actuator import JointCommand, apply_actuator_law
from robots.config import ROBOTS, ContactPoint, RobotConfig, available_robots, get_config
from robots.model import Robot, load_robot
from robots.profiles import RobotProfile, get_profile, register_profile

__all__ = [
    "ROBOTS",
    "ContactPoint",
    "JointCommand",
    "Robot",
    "RobotConfig",
    "RobotProfile",
    "apply_actuator_law",
    "available_robots",
    "get_config",
    "get_profile",
    "load_robot",
    "register_profile",
]
