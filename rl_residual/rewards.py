"""Reward as a weighted sum of named terms.

Each term is a function of a :class:`RewardContext` returning a raw, unweighted float; the logged
contribution of a term is ``weight * raw * policy_dt`` and the reward is the sum of the
contributions, so ``reward == sum(terms)`` holds by construction (and is tested).

========================  =========================================================================
term                      raw value
========================  =========================================================================
track_lin_vel             exp(-|v_xy_cmd - v_xy_base|^2 / sigma) (base frame)
track_ang_vel             exp(-(wz_cmd - wz_base)^2 / sigma)
lin_vel_error             |v_xy_cmd - v_xy_base|^2 [m^2/s^2]: quadratic, unlike the kernel it does
                          not flatten out near zero error (small gait-frequency oscillations count)
yaw_rate_error            (wz_cmd - wz_base)^2 [rad^2/s^2], the same for the yaw rate
lin_vel_oscillation       |v_xy_base - mean(v_xy_base)|^2 [m^2/s^2], mean over the trailing
                          ``oscillation_window_s`` (one gait cycle): a limp or surge at the gait
                          frequency, without the command transients the error terms also hold
yaw_rate_oscillation      (wz_base - mean(wz_base))^2 [rad^2/s^2], the same for the yaw rate
lin_vel_z                 v_z^2 (base frame)
ang_vel_xy                |w_xy|^2 (base frame)
orientation               |g_xy|^2 of the projected gravity (0 when level)
base_height               (z_base - target)^2 [m^2]
torques                   sum tau^2, averaged over the physics substeps [N^2 m^2]
action_rate               |a - a_prev|^2
residual                  |residual|^2 [rad^2] (hybrid only; 0 in the other modes)
foot_slip                 sum over contact points in contact of |v_xy|^2 [m^2/s^2]
termination               1 on a fall (not on a time-out)
========================  =========================================================================
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rl_residual.config import REWARD_TERMS, RewardCfg
from robots.sim import RobotState

__all__ = ["RewardContext", "compute_reward"]


@dataclass
class RewardContext:
    """What the reward terms read after one policy step.

    Attributes:
        state: true robot state at the end of the step (``state.command`` is the command).
        action, last_action: (nj,) this and the previous action.
        residual: (nj,) joint-target offset actually added to the classical target [rad] (zeros
            outside hybrid).
        torque_sq: mean over the substeps of ``sum(tau^2)`` [N^2 m^2].
        contact_slip_sq: (nc,) squared horizontal speed of each contact point [m^2/s^2].
        point_contact: (nc,) bool, contact point touching the floor.
        terminated: the episode ended by a fall.
        base_height_target: [m]. tracking_sigma: exp kernel width.
        velocity_window_mean: (3,) mean of (vx, vy, wz) of the base, base frame, over the trailing
            oscillation window (this step included); None = no history (oscillation terms 0).
    """

    state: RobotState
    action: np.ndarray
    last_action: np.ndarray
    residual: np.ndarray
    torque_sq: float
    contact_slip_sq: np.ndarray
    point_contact: np.ndarray
    terminated: bool
    base_height_target: float
    tracking_sigma: float
    velocity_window_mean: np.ndarray | None = None


def _track_lin_vel(c: RewardContext) -> float:
    err = c.state.command[:2] - c.state.v_base_body[:2]
    return float(np.exp(-err @ err / c.tracking_sigma))


def _track_ang_vel(c: RewardContext) -> float:
    err = c.state.command[2] - c.state.w_base_body[2]
    return float(np.exp(-err * err / c.tracking_sigma))


def _lin_vel_oscillation(c: RewardContext) -> float:
    if c.velocity_window_mean is None:
        return 0.0
    return float(np.sum((c.state.v_base_body[:2] - c.velocity_window_mean[:2]) ** 2))


def _yaw_rate_oscillation(c: RewardContext) -> float:
    if c.velocity_window_mean is None:
        return 0.0
    return float((c.state.w_base_body[2] - c.velocity_window_mean[2]) ** 2)


_TERMS: dict[str, Callable[[RewardContext], float]] = {
    "track_lin_vel": _track_lin_vel,
    "track_ang_vel": _track_ang_vel,
    "lin_vel_error": lambda c: float(np.sum((c.state.command[:2] - c.state.v_base_body[:2]) ** 2)),
    "yaw_rate_error": lambda c: float((c.state.command[2] - c.state.w_base_body[2]) ** 2),
    "lin_vel_oscillation": _lin_vel_oscillation,
    "yaw_rate_oscillation": _yaw_rate_oscillation,
    "lin_vel_z": lambda c: float(c.state.v_base_body[2] ** 2),
    "ang_vel_xy": lambda c: float(c.state.w_base_body[:2] @ c.state.w_base_body[:2]),
    "orientation": lambda c: float(c.state.gravity_body[:2] @ c.state.gravity_body[:2]),
    "base_height": lambda c: float((c.state.p_base_world[2] - c.base_height_target) ** 2),
    "torques": lambda c: float(c.torque_sq),
    "action_rate": lambda c: float(np.sum((c.action - c.last_action) ** 2)),
    "residual": lambda c: float(c.residual @ c.residual),
    "foot_slip": lambda c: float(np.sum(c.contact_slip_sq[c.point_contact])),
    "termination": lambda c: float(c.terminated),
}
assert set(_TERMS) == set(REWARD_TERMS), "rewards._TERMS and config.REWARD_TERMS must list the same terms"


def compute_reward(ctx: RewardContext, cfg: RewardCfg, dt: float) -> tuple[float, dict[str, float]]:
    """Reward of one policy step and its per-term contributions ``weight * raw * dt``.

    Returns:
        (reward, terms) with ``reward == sum(terms.values())``.
    """
    terms = {name: weight * _TERMS[name](ctx) * dt for name, weight in cfg.weights}
    return float(sum(terms.values())), terms
