"""Whole-body control: turns plans (MPC forces, swing trajectories, poses) into joint torques."""

from wbc.classical import ClassicalConfig, ClassicalController, default_classical_config
from wbc.stand import StandController, gravity_compensation
from wbc.whole_body import WBCConfig, WBCReference, WBCSolution, WholeBodyController

__all__ = [
    "ClassicalConfig",
    "ClassicalController",
    "StandController",
    "WBCConfig",
    "WBCReference",
    "WBCSolution",
    "WholeBodyController",
    "default_classical_config",
    "gravity_compensation",
]
