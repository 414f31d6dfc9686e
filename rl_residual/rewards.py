"""Reward as a weighted sum of named terms, each declared once in :data:`REWARD_TERMS`.

Each term is a function of a :class:`RewardContext` returning a raw, unweighted float; the logged
contribution of a term is ``weight * raw * policy_dt`` and the reward is the sum of the
contributions (tested against terms recomputed by hand). The registry gives each term its default
weight (:class:`rl_residual.config.RewardCfg` derives its defaults and name checks from it); this
table is generated from it (:func:`reward_table`, checked by a test):

======================  ========  =================================================================
term                     default  raw value
======================  ========  =================================================================
track_lin_vel                  1  exp(-|v_xy_cmd - v_xy_base|^2 / sigma) (base frame)
track_ang_vel                0.5  exp(-(wz_cmd - wz_base)^2 / sigma)
lin_vel_error                  0  |v_xy_cmd - v_xy_base|^2 [m^2/s^2]: quadratic, unlike the kernel
                                  it does not flatten out near zero error (small gait-frequency
                                  oscillations count)
yaw_rate_error                 0  (wz_cmd - wz_base)^2 [rad^2/s^2], the same for the yaw rate
lin_vel_oscillation            0  |v_xy_base - mean(v_xy_base)|^2 [m^2/s^2], mean over the trailing
                                  ``oscillation_window_s`` (one gait cycle): a limp or surge at the
                                  gait frequency, without the command transients the error terms
                                  also hold
yaw_rate_oscillation           0  (wz_base - mean(wz_base))^2 [rad^2/s^2], the same for the yaw
                                  rate
lin_vel_z                     -2  v_z^2 (base frame)
ang_vel_xy                 -0.05  |w_xy|^2 (base frame)
orientation                   -1  |g_xy|^2 of the projected gravity (0 when level)
base_height                  -10  (z_base - target)^2 [m^2]
torques                  -0.0002  sum tau^2, averaged over the physics substeps [N^2 m^2]
action_rate                -0.01  |a - a_prev|^2
residual                    -0.1  |residual|^2 [rad^2] (hybrid only; 0 in the other modes)
foot_slip                  -0.25  sum over contact points in contact of |v_xy|^2 [m^2/s^2]
termination                 -200  1 on a fall (not on a time-out)
dof_acc                        0  sum ((qd - qd_prev) / policy_dt)^2 [rad^2/s^4], over one policy
                                  step (legged_gym -2.5e-7; not in the defaults)
dof_vel                        0  sum qd^2 [rad^2/s^2] (unitree_rl_gym G1 -1e-3; not in the
                                  defaults)
feet_air_time                  0  sum over feet touching down this step of (air time - target) [s];
                                  0 when |v_xy_cmd| <= air_time_min_command (legged_gym 1.0, target
                                  0.5 s; not in the defaults)
dof_pos_limits                 0  sum of the joint angles' excursions beyond the soft limits [rad]
                                  (legged_gym Go2 -10, soft limit 0.9 of the range; not in the
                                  defaults)
collision                      0  number of ``collision_bodies`` (Go2: thighs, calves) touching the
                                  floor (legged_gym -1; not in the defaults)
======================  ========  =================================================================
"""

from __future__ import annotations

import textwrap
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from robots.sim import RobotState

if TYPE_CHECKING:
    from rl_residual.config import RewardCfg

__all__ = ["REWARD_TERMS", "RewardContext", "RewardTerm", "compute_reward", "compute_reward_diverged", "reward_table"]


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

        The fields below feed the legged_gym terms (``dof_acc`` ... ``collision``, outside the default
        weights; used by the pure-RL stage configs); None = not tracked (those terms are 0):

        qd_prev: (nj,) joint velocities at the end of the previous policy step [rad/s].
        policy_dt: policy period [s] (the joint acceleration is ``(qd - qd_prev) / policy_dt``).
        feet_touchdown_air_time: (n_feet,) for each foot that touched down this step (first contact
            after a swing), the time it was in the air [s]; 0 for the others.
        feet_air_time_target: swing time the ``feet_air_time`` term rewards beyond [s] (legged_gym 0.5).
        air_time_min_command: ``|v_xy_cmd|`` [m/s] below which ``feet_air_time`` is 0 (standing).
        q_soft_min, q_soft_max: (nj,) soft joint limits [rad] of ``dof_pos_limits``.
        collision_count: number of penalised bodies (``RewardCfg.collision_bodies``) touching the floor.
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
    qd_prev: np.ndarray | None = None
    policy_dt: float = 0.02
    feet_touchdown_air_time: np.ndarray | None = None
    feet_air_time_target: float = 0.5
    air_time_min_command: float = 0.1
    q_soft_min: np.ndarray | None = None
    q_soft_max: np.ndarray | None = None
    collision_count: int | None = None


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


def _dof_acc(c: RewardContext) -> float:
    if c.qd_prev is None:
        return 0.0
    acc = (c.state.qd_joints - c.qd_prev) / c.policy_dt
    return float(acc @ acc)


def _feet_air_time(c: RewardContext) -> float:
    # legged_gym's _reward_feet_air_time: at each touchdown, the swing time beyond the target (negative
    # for short steps), and nothing while the command asks to stand.
    if c.feet_touchdown_air_time is None or np.linalg.norm(c.state.command[:2]) <= c.air_time_min_command:
        return 0.0
    touchdown = c.feet_touchdown_air_time > 0.0
    return float(np.sum((c.feet_touchdown_air_time - c.feet_air_time_target) * touchdown))


def _dof_pos_limits(c: RewardContext) -> float:
    if c.q_soft_min is None or c.q_soft_max is None:
        return 0.0
    q = c.state.q_joints
    return float(np.sum(np.clip(c.q_soft_min - q, 0.0, None) + np.clip(q - c.q_soft_max, 0.0, None)))


@dataclass(frozen=True)
class RewardTerm:
    """One reward term, declared once in :data:`REWARD_TERMS`.

    Attributes:
        name: the term's name (logged as ``/reward/<name>``). fn: ``RewardContext -> float`` raw value.
        weight: default weight (:class:`rl_residual.config.RewardCfg`). doc: the raw value's formula and unit.
        value_if_diverged: the raw value on a step whose physics diverged (no state to read): 1 for
            ``termination``, 0 for the others.
        in_defaults: listed in :class:`RewardCfg`'s default weights (the legged_gym terms added for the
            pure-RL policy are not, so that the default and the hybrid configs stay as they were).
    """

    name: str
    fn: Callable[[RewardContext], float]
    weight: float
    doc: str
    value_if_diverged: float = 0.0
    in_defaults: bool = True


def _register(*terms: RewardTerm) -> dict[str, RewardTerm]:
    out: dict[str, RewardTerm] = {}
    for t in terms:
        if t.name in out:
            raise ValueError(f"reward term {t.name!r} registered twice")
        out[t.name] = t
    return out


#: Every reward term with its default weight, in the order of :class:`RewardCfg`'s default weights.
REWARD_TERMS: dict[str, RewardTerm] = _register(
    RewardTerm("track_lin_vel", _track_lin_vel, 1.0, "exp(-|v_xy_cmd - v_xy_base|^2 / sigma) (base frame)"),
    RewardTerm("track_ang_vel", _track_ang_vel, 0.5, "exp(-(wz_cmd - wz_base)^2 / sigma)"),
    RewardTerm(
        "lin_vel_error",
        lambda c: float(np.sum((c.state.command[:2] - c.state.v_base_body[:2]) ** 2)),
        0.0,
        "|v_xy_cmd - v_xy_base|^2 [m^2/s^2]: quadratic, unlike the kernel it does not flatten out near zero "
        "error (small gait-frequency oscillations count)",
    ),
    RewardTerm(
        "yaw_rate_error",
        lambda c: float((c.state.command[2] - c.state.w_base_body[2]) ** 2),
        0.0,
        "(wz_cmd - wz_base)^2 [rad^2/s^2], the same for the yaw rate",
    ),
    RewardTerm(
        "lin_vel_oscillation",
        _lin_vel_oscillation,
        0.0,
        "|v_xy_base - mean(v_xy_base)|^2 [m^2/s^2], mean over the trailing ``oscillation_window_s`` (one gait "
        "cycle): a limp or surge at the gait frequency, without the command transients the error terms also hold",
    ),
    RewardTerm(
        "yaw_rate_oscillation",
        _yaw_rate_oscillation,
        0.0,
        "(wz_base - mean(wz_base))^2 [rad^2/s^2], the same for the yaw rate",
    ),
    RewardTerm("lin_vel_z", lambda c: float(c.state.v_base_body[2] ** 2), -2.0, "v_z^2 (base frame)"),
    RewardTerm(
        "ang_vel_xy",
        lambda c: float(c.state.w_base_body[:2] @ c.state.w_base_body[:2]),
        -0.05,
        "|w_xy|^2 (base frame)",
    ),
    RewardTerm(
        "orientation",
        lambda c: float(c.state.gravity_body[:2] @ c.state.gravity_body[:2]),
        -1.0,
        "|g_xy|^2 of the projected gravity (0 when level)",
    ),
    RewardTerm(
        "base_height",
        lambda c: float((c.state.p_base_world[2] - c.base_height_target) ** 2),
        -10.0,
        "(z_base - target)^2 [m^2]",
    ),
    RewardTerm(
        "torques", lambda c: float(c.torque_sq), -2e-4, "sum tau^2, averaged over the physics substeps [N^2 m^2]"
    ),
    RewardTerm("action_rate", lambda c: float(np.sum((c.action - c.last_action) ** 2)), -0.01, "|a - a_prev|^2"),
    RewardTerm(
        "residual",
        lambda c: float(c.residual @ c.residual),
        -0.1,
        "|residual|^2 [rad^2] (hybrid only; 0 in the other modes)",
    ),
    RewardTerm(
        "foot_slip",
        lambda c: float(np.sum(c.contact_slip_sq[c.point_contact])),
        -0.25,
        "sum over contact points in contact of |v_xy|^2 [m^2/s^2]",
    ),
    RewardTerm(
        "termination",
        lambda c: float(c.terminated),
        -200.0,
        "1 on a fall (not on a time-out)",
        value_if_diverged=1.0,
    ),
    # legged_gym / unitree_rl_gym terms for the pure-RL policy (its stage configs weight them; their
    # legged_gym Go2 weights are in the comments), not in the defaults.
    RewardTerm(
        "dof_acc",
        _dof_acc,
        0.0,
        "sum ((qd - qd_prev) / policy_dt)^2 [rad^2/s^4], over one policy step (legged_gym -2.5e-7; not in "
        "the defaults)",
        in_defaults=False,
    ),
    RewardTerm(
        "dof_vel",
        lambda c: float(c.state.qd_joints @ c.state.qd_joints),
        0.0,
        "sum qd^2 [rad^2/s^2] (unitree_rl_gym G1 -1e-3; not in the defaults)",
        in_defaults=False,
    ),
    RewardTerm(
        "feet_air_time",
        _feet_air_time,
        0.0,
        "sum over feet touching down this step of (air time - target) [s]; 0 when |v_xy_cmd| <= "
        "air_time_min_command (legged_gym 1.0, target 0.5 s; not in the defaults)",
        in_defaults=False,
    ),
    RewardTerm(
        "dof_pos_limits",
        _dof_pos_limits,
        0.0,
        "sum of the joint angles' excursions beyond the soft limits [rad] (legged_gym Go2 -10, soft limit 0.9 "
        "of the range; not in the defaults)",
        in_defaults=False,
    ),
    RewardTerm(
        "collision",
        lambda c: 0.0 if c.collision_count is None else float(c.collision_count),
        0.0,
        "number of ``collision_bodies`` (Go2: thighs, calves) touching the floor (legged_gym -1; not in the defaults)",
        in_defaults=False,
    ),
)


def reward_table() -> str:
    """The reward table of the module docstring, generated from :data:`REWARD_TERMS` (checked by a test)."""
    w0, w1, w2 = max(len(n) for n in REWARD_TERMS) + 2, 8, 65
    rule = f"{'=' * w0}  {'=' * w1}  {'=' * w2}"
    lines = [rule, f"{'term'.ljust(w0)}  {'default':>{w1}}  raw value", rule]
    for t in REWARD_TERMS.values():
        body = textwrap.wrap(t.doc, w2)
        lines.append(f"{t.name.ljust(w0)}  {t.weight:>{w1}g}  {body[0]}")
        lines += [f"{'':{w0}}  {'':{w1}}  {b}" for b in body[1:]]
    lines.append(rule)
    return "\n".join(lines)


def compute_reward(ctx: RewardContext, cfg: RewardCfg, dt: float) -> tuple[float, dict[str, float]]:
    """Reward of one policy step and its per-term contributions ``weight * raw * dt``.

    Returns:
        (reward, terms) with ``reward == sum(terms.values())``, or, with ``cfg.only_positive_rewards``,
        the sum of every term but ``termination`` clipped at 0, plus ``termination``.
    """
    # A zero weight contributes 0 without its raw value being computed (every raw value is finite, so
    # 0 * raw * dt is 0 too).
    registry = REWARD_TERMS
    terms = {name: weight * registry[name].fn(ctx) * dt if weight != 0.0 else 0.0 for name, weight in cfg.weights}
    if cfg.only_positive_rewards:
        return _clipped_positive(terms), terms
    return float(sum(terms.values())), terms


def _clipped_positive(terms: dict[str, float]) -> float:
    """legged_gym's ``only_positive_rewards``: the sum of every term but ``termination`` clipped at 0,
    then ``termination`` added (early in training the penalties would otherwise outweigh the tracking
    rewards, and ending an episode early would pay)."""
    rest = sum(v for k, v in terms.items() if k != "termination")
    return float(max(rest, 0.0) + terms.get("termination", 0.0))


def compute_reward_diverged(cfg: RewardCfg, dt: float) -> tuple[float, dict[str, float]]:
    """Reward of a step whose physics diverged (no state to read): every term at its
    :attr:`RewardTerm.value_if_diverged` (only ``termination`` is not 0)."""
    terms = {name: weight * REWARD_TERMS[name].value_if_diverged * dt for name, weight in cfg.weights}
    if cfg.only_positive_rewards:
        return _clipped_positive(terms), terms
    return float(sum(terms.values())), terms
