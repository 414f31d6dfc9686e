"""Metrics computed from a :class:`robots.sim.RunLog` — the same code for every controller."""

from __future__ import annotations

import numpy as np

from robots.sim import RunLog

__all__ = ["METRIC_NAMES", "compute_metrics", "moving_average"]

G = 9.81

METRIC_NAMES = (
    "lin_vel_rmse",
    "lin_vel_rmse_raw",
    "vx_rmse",
    "yaw_rate_rmse",
    "base_height_mean",
    "base_height_drift",
    "torque_rms",
    "joint_power_mean",
    "cost_of_transport",
    "foot_slip",
    "action_smoothness",
    "control_ms_median",
    "control_ms_p99",
    "qp_failures",
)


def moving_average(x: np.ndarray, n: int) -> np.ndarray:
    """Trailing moving average over ``n`` samples along axis 0 (the first samples use what exists)."""
    if n <= 1:
        return x
    c = np.cumsum(np.concatenate([np.zeros((1,) + x.shape[1:]), x]), axis=0)
    idx = np.arange(1, len(x) + 1)
    lo = np.maximum(0, idx - n)
    return (c[idx] - c[lo]) / (idx - lo).reshape((-1,) + (1,) * (x.ndim - 1))


def heading_velocity(log: RunLog) -> np.ndarray:
    """(T, 2) base linear velocity in the heading (yaw-aligned) frame [m/s]."""
    c, s = np.cos(log.yaw), np.sin(log.yaw)
    vx = c * log.v_base_world[:, 0] + s * log.v_base_world[:, 1]
    vy = -s * log.v_base_world[:, 0] + c * log.v_base_world[:, 1]
    return np.stack([vx, vy], axis=1)


def compute_metrics(
    log: RunLog,
    skip_s: float = 2.0,
    vel_window_s: float = 0.2,
    qp_failures: int | None = None,
    min_distance_m: float = 0.2,
) -> dict[str, float | None]:
    """Metrics of one run (see README "Result file" for definitions).

    Args:
        log: a trimmed run log (physics-rate samples).
        skip_s: the first ``skip_s`` seconds are left out of tracking metrics (start-up transient);
            capped at half the run.
        vel_window_s: window of the moving average applied to the base velocity before the tracking
            RMSE (gait-cycle oscillation is not a tracking error); ``lin_vel_rmse_raw`` uses none.
        qp_failures: failed QP solves reported by the controller (None if it solves no QP).
        min_distance_m: below this travelled distance the cost of transport is None.
    """
    n = log.n
    if n == 0:
        return {k: None for k in METRIC_NAMES}
    dt = log.dt
    t = log.t
    skip = min(skip_s, 0.5 * (t[-1] - t[0]))
    mask = t >= t[0] + skip
    v_head = heading_velocity(log)
    v_avg = moving_average(v_head, int(round(vel_window_s / dt)))
    cmd = log.command
    err = v_avg[mask] - cmd[mask, :2]
    err_raw = v_head[mask] - cmd[mask, :2]
    wz = moving_average(log.w_base_world[:, 2], int(round(vel_window_s / dt)))
    yaw_err = wz[mask] - cmd[mask, 2]

    power = np.sum(np.maximum(log.tau * log.qd_joints, 0.0), axis=1)  # (T,) positive mechanical power [W]
    step_xy = np.linalg.norm(np.diff(log.p_base_world[:, :2], axis=0), axis=1)
    distance = float(step_xy.sum())
    cot = float(power.sum() * dt / (log.mass * G * distance)) if distance >= min_distance_m else None

    # Foot slip: mean horizontal speed of contact points that touch the floor at both ends of a step.
    both = log.point_contact[1:] & log.point_contact[:-1]
    dp = np.linalg.norm(np.diff(log.p_contact_world[:, :, :2], axis=0), axis=2) / dt
    slip = float(dp[both].mean()) if both.any() else 0.0

    dq_des = np.diff(log.q_des, axis=0) / dt
    ctrl_ms = np.asarray(log.control_time_s) * 1e3
    return {
        "lin_vel_rmse": float(np.sqrt(np.mean(np.sum(err**2, axis=1)))),
        "lin_vel_rmse_raw": float(np.sqrt(np.mean(np.sum(err_raw**2, axis=1)))),
        "vx_rmse": float(np.sqrt(np.mean(err[:, 0] ** 2))),
        "yaw_rate_rmse": float(np.sqrt(np.mean(yaw_err**2))),
        "base_height_mean": float(np.mean(log.p_base_world[mask, 2])),
        "base_height_drift": float(np.max(np.abs(log.p_base_world[:, 2] - log.p_base_world[0, 2]))),
        "torque_rms": float(np.sqrt(np.mean(log.tau**2))),
        "joint_power_mean": float(power.mean()),
        "cost_of_transport": cot,
        "foot_slip": slip,
        "action_smoothness": float(np.sqrt(np.mean(dq_des**2))) if len(dq_des) else 0.0,
        "control_ms_median": float(np.median(ctrl_ms)) if len(ctrl_ms) else None,
        "control_ms_p99": float(np.percentile(ctrl_ms, 99)) if len(ctrl_ms) else None,
        "qp_failures": None if qp_failures is None else int(qp_failures),
    }
