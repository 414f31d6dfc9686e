"""Whole-body control: turns plans (MPC forces, swing trajectories, poses) into joint torques."""

from wbc.stand import StandController, gravity_compensation

__all__ = ["StandController", "gravity_compensation"]
