"""The classical controller: gait scheduler + footsteps + swing trajectories + convex MPC + QP WBC.

Rates: the MPC is solved every ``mpc_every`` WBC periods (Go2: 25 ms, 40 Hz); the WBC, footsteps and
swing references run every ``control_dt`` (Go2: 4 ms, 250 Hz). The state comes from the simulator.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal, NamedTuple

import numpy as np
import pinocchio as pin

from mpc import (
    ConvexMPC,
    FootstepConfig,
    Gait,
    GaitScheduler,
    MPCConfig,
    SRBModel,
    SwingConfig,
    SwingTrajectory,
    base_twist_com_velocity,
    contact_offsets_foot,
    dcm_step_adjustment,
    dcm_step_offset,
    foot_offsets_base,
    foothold_height,
    footholds_to_contacts,
    get_gait,
    hip_positions_world,
    lever_arm_positions,
    periodic_step,
    raibert_footholds,
    reference_trajectory,
    srb_state_from_com,
)
from robots import JointCommand, Robot
from robots.dataclass_io import from_dict, to_dict
from robots.plant import joint_table
from robots.profiles import get_profile, merge_dicts
from robots.rotations import rot_z
from robots.sim import RobotState
from wbc.friction import FrictionObserverConfig, JointFrictionObserver
from wbc.stand import gravity_compensation
from wbc.whole_body import WBCConfig, WBCReference, WholeBodyController

__all__ = [
    "ClassicalConfig",
    "ClassicalController",
    "FastWalkConfig",
    "JointFrictionModel",
    "default_classical_config",
]


@dataclass(frozen=True)
class JointFrictionModel:
    """Joint friction the classical controller compensates: ``tau_f(qd) = D qd + F tanh(qd / eps)``
    per joint, added to the WBC torques (the rigid-body model the WBC solves has no joint friction).

    Attributes:
        damping: viscous coefficient D per joint [N m s/rad], a ``((joint regex, D), ...)`` table or a
            ``{regex: D}`` mapping (first full match wins; unmatched joints 0), or one number for all.
        coulomb: dry friction F per joint [N m], same forms.
        eps: velocity scale of the smooth sign [rad/s] (``tanh(qd / eps)``: no chattering at rest).

    The defaults (empty tables) compensate nothing and leave the command unchanged. With the friction
    observer on (``ClassicalConfig.friction_observer``) the model is its starting estimate.
    """

    damping: float | dict[str, float] | tuple[tuple[str, float], ...] = ()
    coulomb: float | dict[str, float] | tuple[tuple[str, float], ...] = ()
    eps: float = 0.05

    def __post_init__(self) -> None:
        object.__setattr__(self, "damping", joint_table(self.damping, "friction model damping"))
        object.__setattr__(self, "coulomb", joint_table(self.coulomb, "friction model coulomb"))
        if not (np.isfinite(self.eps) and self.eps > 0.0):
            raise ValueError(f"friction model eps must be a positive number [rad/s], got {self.eps}")

    def to_dict(self) -> dict:
        """Plain-JSON form (what ``hwbc run --friction-model`` reads)."""
        return to_dict(self)

    def per_joint(self, robot: Robot) -> tuple[np.ndarray, np.ndarray]:
        """(D, F), each (nj,) in joint order."""
        gain = robot.config.gain_for
        return (
            np.array([gain(self.damping, j, default=0.0) for j in robot.joint_names]),
            np.array([gain(self.coulomb, j, default=0.0) for j in robot.joint_names]),
        )


def friction_feedforward(
    qd: np.ndarray, damping: np.ndarray, coulomb: np.ndarray, eps: float, tau_max: np.ndarray
) -> np.ndarray:
    """(nj,) torque [N m] that cancels the joint friction ``D qd + F sign(qd)`` at joint velocity ``qd``
    (nj,) [rad/s], with ``tanh(qd / eps)`` for the sign, clipped to the effort limits ``tau_max``."""
    return np.clip(damping * qd + coulomb * np.tanh(qd / eps), -tau_max, tau_max)


@dataclass(frozen=True)
class SideStepConfig:
    """Settings that replace the walk's own while a lateral velocity is commanded (biped side-stepping).

    They let the base sway with the capture-point footholds, which forward walking and pushes do not
    want: as the default for every command they cost the G1 its -y 150 N push, a payload seed and yaw
    tracking (README "The humanoid with the same controller").

    Attributes:
        enabled: off: the walk's settings at every command.
        min_lateral_speed: they apply while the rate-limited lateral command ``|vy|`` is at least this [m/s].
        max_position_error: replaces ``ClassicalConfig.max_position_error`` [m] (G1: 0.02; the WBC's base
            task otherwise pulls the CoM back to a straight reference line in double support, against the
            sway the footholds plan for, and the trailing foot crosses over).
        dcm_switch_fraction: replaces ``ClassicalConfig.dcm_switch_fraction`` (G1: 0.3).
    """

    enabled: bool = False
    min_lateral_speed: float = 0.05
    max_position_error: float = 0.02
    dcm_switch_fraction: float = 0.3

    def __post_init__(self) -> None:
        if not (math.isfinite(self.min_lateral_speed) and self.min_lateral_speed > 0.0):
            raise ValueError(
                f"side_step.min_lateral_speed must be a finite number > 0 [m/s], got {self.min_lateral_speed}"
            )
        if not self.max_position_error > 0.0:
            raise ValueError(f"side_step.max_position_error must be > 0 [m], got {self.max_position_error}")
        if not 0.0 <= self.dcm_switch_fraction <= 1.0:
            raise ValueError(f"side_step.dcm_switch_fraction must be in [0, 1], got {self.dcm_switch_fraction}")


@dataclass(frozen=True)
class TurnConfig:
    """A stiffer base yaw while a yaw rate is commanded: extra PD gains on the WBC's base-orientation task
    about the world z axis, given to it as an angular-acceleration reference
    ``dw_z = extra_kp_yaw e_yaw + extra_kd_yaw (yaw_rate_cmd - w_z)`` (``e_yaw``: the z component of
    ``log3(R_ref R^T)``, as the task's own error), so that the task's gains about z become
    ``kp_base_rot + extra_kp_yaw`` and ``kd_base_rot + extra_kd_yaw`` and those about x, y stay.

    The G1's yaw rate oscillates with every stride (the swing leg's reaction about z). A stiffer yaw at every
    command costs it the walk on friction x0.5 (the stance foot slips in yaw); only while turning it
    tracks 0.5 rad/s within 0.1 rad/s (README "The humanoid with the same controller").

    Attributes:
        enabled: off: the WBC's gains at every command.
        min_yaw_rate: the extra gains apply while the rate-limited ``|yaw rate|`` command is at least this [rad/s].
        extra_kp_yaw [1/s^2], extra_kd_yaw [1/s]: the gains added about z.
    """

    enabled: bool = False
    min_yaw_rate: float = 0.05
    extra_kp_yaw: float = 0.0
    extra_kd_yaw: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.min_yaw_rate) and self.min_yaw_rate > 0.0):
            raise ValueError(f"turn.min_yaw_rate must be a finite number > 0 [rad/s], got {self.min_yaw_rate}")
        for name in ("extra_kp_yaw", "extra_kd_yaw"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"turn.{name} must be a finite number >= 0, got {value}")


@dataclass(frozen=True)
class FastWalkConfig:
    """Settings that replace the walk's own while a fast forward walk is commanded (biped at speed).

    At speed the WBC's weighted tasks trade the base height for the swing foot's reach: with the base
    position task at the weight of the slower walk, the G1's pelvis rose 4.5 cm above its reference at
    0.8 m/s until the stance knee straightened onto its joint limit, whose impulse stopped the body (README
    "The humanoid with the same controller"). A heavier base task holds the height; at every command it
    would change the walk that the acceptance figures at 0.3-0.5 m/s were measured on.

    Attributes:
        enabled: off: the walk's settings at every command.
        min_forward_speed: they apply while the rate-limited forward command ``|vx|`` is at least this [m/s].
        w_base: replaces ``WBCConfig.w_base``, the weight of the WBC's base (or CoM) position task.
        dcm_switch_fraction: replaces ``ClassicalConfig.dcm_switch_fraction`` (None: kept). At speed the
            CoM travels further in the double support, and the DCM predicted only to touchdown lags it.
    """

    enabled: bool = False
    min_forward_speed: float = 0.6
    w_base: float = 1.0
    dcm_switch_fraction: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.min_forward_speed) and self.min_forward_speed > 0.0):
            raise ValueError(
                f"fast_walk.min_forward_speed must be a finite number > 0 [m/s], got {self.min_forward_speed}"
            )
        if not (math.isfinite(self.w_base) and self.w_base >= 0.0):
            raise ValueError(f"fast_walk.w_base must be a finite number >= 0, got {self.w_base}")
        if self.dcm_switch_fraction is not None and not 0.0 <= self.dcm_switch_fraction <= 1.0:
            raise ValueError(f"fast_walk.dcm_switch_fraction must be in [0, 1] or None, got {self.dcm_switch_fraction}")


@dataclass(frozen=True)
class PushRecoveryConfig:
    """A stepping strategy for large pushes (bipeds, capture-point footholds), switched on by a DCM error.

    The switch: the DCM's distance from the one of the commanded motion, ``|v_com - v_cmd| / w`` (w =
    sqrt(g / h)), is at least ``min_dcm_error`` [m]; it stays on ``hold_s`` [s] after that was last the
    case. Below it nothing changes, bit for bit (every run without a large DCM error). While on:

    - the step location and time from the DCM error, :func:`mpc.dcm_step_adjustment` (``step_gain`` of
      the error corrected, within the bounds below): when the nominal touchdown's step would lie outside
      the bounds the swing foot lands earlier, as early as ``min_swing_time_left`` [s] from now, the gait
      clock running faster for it, at most ``max_clock_rate`` times real time (1: no timing change), and
      at ``double_support_clock_rate`` through the double supports (the next step sooner);
    - the WBC's base position weight ``w_base`` (None: kept): the swing foot's reach after a push otherwise
      lifts the pelvis until the stance knee straightens and the body vaults over it (README "Walk
      robustness, issue 15"), as in :class:`FastWalkConfig`;
    - ``max_position_error``, ``dcm_switch_fraction`` and the step bounds ``max_step_length``,
      ``max_step_width``, ``min_step_width`` replace ``ClassicalConfig``'s (None: kept).
    """

    enabled: bool = False
    min_dcm_error: float = 0.13
    hold_s: float = 1.5
    step_gain: float = 1.0
    max_clock_rate: float = 1.0
    double_support_clock_rate: float = 1.0
    min_swing_time_left: float = 0.08
    w_base: float | None = None
    max_position_error: float | None = None
    dcm_switch_fraction: float | None = None
    max_step_length: float | None = None
    max_step_width: float | None = None
    min_step_width: float | None = None

    def __post_init__(self) -> None:
        for name, low in (("min_dcm_error", 0.0), ("hold_s", 0.0), ("min_swing_time_left", 0.0)):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > low):
                raise ValueError(f"push_recovery.{name} must be a finite number > {low:g}, got {value}")
        if not 0.0 < self.step_gain <= 1.0:
            raise ValueError(f"push_recovery.step_gain must be in (0, 1], got {self.step_gain}")
        for name in ("max_clock_rate", "double_support_clock_rate"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 1.0):
                raise ValueError(f"push_recovery.{name} must be a finite number >= 1, got {value}")
        if self.w_base is not None and not (math.isfinite(self.w_base) and self.w_base >= 0.0):
            raise ValueError(f"push_recovery.w_base must be a finite number >= 0 or None, got {self.w_base}")
        if self.dcm_switch_fraction is not None and not 0.0 <= self.dcm_switch_fraction <= 1.0:
            raise ValueError(
                f"push_recovery.dcm_switch_fraction must be in [0, 1] or None, got {self.dcm_switch_fraction}"
            )
        for name in ("max_position_error", "max_step_length", "max_step_width"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"push_recovery.{name} must be a finite number > 0 or None, got {value}")
        if self.min_step_width is not None and not math.isfinite(self.min_step_width):
            raise ValueError(f"push_recovery.min_step_width must be finite or None, got {self.min_step_width}")


@dataclass(frozen=True)
class StartShiftConfig:
    """A weight shift over the first stance foot before a biped's first step.

    A gait that starts from a stand with the CoM between the feet lifts its first swing foot with the CoM
    a half stance width from the stance foot (the G1's walk: 0.07 s after the start): the body falls
    toward the lifted foot, and the lateral forces and swing-leg reaction that catch it spin the stance
    foot about the floor normal on a slippery floor (friction x0.5: -5 rad/s at 0.12 s, README "Walk
    robustness, issue 15"). With it on, a gait that starts from a stand (reset, or the end of an idle
    stand) holds every foot down for ``duration_s`` [s] while the base reference moves ``shift_fraction``
    of the way from the feet's midpoint toward the first stance foot (the foot whose lift-off comes last;
    a cosine ramp), then the gait starts its cycle; the offset then returns to zero, linearly over
    ``release_s`` [s]. Off (the default), nothing changes, bit for bit.
    """

    enabled: bool = False
    duration_s: float = 0.4
    shift_fraction: float = 0.5
    release_s: float = 0.35

    def __post_init__(self) -> None:
        for name in ("duration_s", "release_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"start_shift.{name} must be a finite number > 0 [s], got {value}")
        if not 0.0 <= self.shift_fraction <= 1.5:
            raise ValueError(f"start_shift.shift_fraction must be in [0, 1.5], got {self.shift_fraction}")


@dataclass(frozen=True)
class SlipFrictionConfig:
    """A lower friction coefficient in both QPs after a stance foot is seen slipping.

    The MPC's and WBC's pyramids assume ``contact_mu`` (the G1: 0.4); on a floor whose friction is lower
    (friction x0.4 of the scenes' 0.8: 0.32) the forces they plan at the pyramid's edge slide the feet,
    and a foot that slides at touchdown topples the walk. A fixed lower coefficient walks there but costs
    the faster walks on ordinary floors (the G1 at 0.3: falls at 0.5 m/s). With it on, a foot counts as
    slipping when, having stood for ``min_stance_s`` [s] (planned and measured contact), it turns about
    the vertical faster than ``min_yaw_rate`` [rad/s] for ``min_samples`` control periods in a row: a flat
    sole that stands does not turn, and its angular velocity (gyro plus leg joints) does not depend on
    the leg odometry, so the estimated state sees it as the true one does; not while ``push_recovery`` is on
    (after a push a sole may turn on any floor: counted, the lower friction made the G1's -y 150 N push fall
    on the estimated state, 2 of 3 seeds). From then on, for ``hold_s``
    [s] after the last slip, both QPs' friction coefficients are scaled by ``mu / mpc.mu`` (the MPC's to
    ``mu``; the WBC keeps its ratio to it). Off (the default) or never triggered, nothing changes, bit for
    bit. A trigger is not proof of a slip: gyro and joint noise, or a robot already toppling, turn a sole
    that holds (README "Walk robustness", session 13). The friction settings are the initial gait's, like
    the WBC's: every gait's MPC is scaled alike. Needs flat soles (a point foot turns as it rolls).
    """

    enabled: bool = False
    mu: float = 0.3
    min_yaw_rate: float = 1.0
    min_samples: int = 3
    min_stance_s: float = 0.1
    hold_s: float = 5.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mu) and self.mu > 0.0):
            raise ValueError(f"slip_friction.mu must be a finite number > 0, got {self.mu}")
        if not (math.isfinite(self.min_yaw_rate) and self.min_yaw_rate >= 0.0):
            raise ValueError(f"slip_friction.min_yaw_rate must be a finite number >= 0, got {self.min_yaw_rate}")
        # > 0: a swinging foot has stood 0 s, and its turning is the swing's, not a slip.
        for name in ("min_stance_s", "hold_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"slip_friction.{name} must be a finite number > 0 [s], got {value}")
        if self.min_samples < 1:
            raise ValueError(f"slip_friction.min_samples must be >= 1, got {self.min_samples}")


@dataclass(frozen=True)
class ClassicalConfig:
    """Parameters of :class:`ClassicalController` (per robot: :func:`default_classical_config`).

    Attributes:
        gait: gait name (see ``mpc.GAITS``). gait_period_s: the gait's period [s] (None: the gait's own).
        control_dt: WBC period [s]. mpc_every: WBC periods between MPC solves.
        base_height: commanded base height [m] (None: nominal).
        kp_stance, kd_stance / kp_swing, kd_swing: joint PD gains of legs in stance / in swing
            around the WBC's consistent (q_des, qd_des); ``None`` means the robot's defaults.
        max_position_error: the integrated xy reference never leads the base by more [m].
        max_yaw_error: same for the yaw reference [rad].
        stand_when_idle: with a zero command, feet that touch down stay down (all-feet stance).
        foothold: ``"raibert"`` (``mpc.raibert_footholds``, every robot) or ``"capture_point"`` (bipeds: the
            swing foot lands at an offset from the predicted divergent component of motion (DCM) of a
            linear inverted pendulum pivoting on the stance foot, the offset that makes the gait with
            step width ``2 |hip y|`` and step length ``v_cmd T_step`` periodic; deadbeat on the LIPM).
        max_step_width, min_step_width, max_step_length: bounds of a capture-point step relative to the
            stance foot, heading frame [m]. A 100 N lateral push needs a step in line with the stance foot
            (min 0) and then a wide one; wider than ~0.45 m the G1's ankle roll (+-0.26 rad) cannot keep
            the sole flat.
        dcm_switch_fraction: capture-point footholds: the LIPM's pivot moves from the stance foot to the new
            foot this fraction of the way through the double support that follows the touchdown (0: at
            touchdown). While both feet carry weight the CoP lies between them, not on the new foot, and
            the DCM keeps diverging from the old one: predicting it only to touchdown left a lateral error
            that grew step to step when side-stepping (the trailing foot then closed in on the stance foot).
        min_trailing_step_width: capture-point footholds, side-stepping: the nominal width the trailing foot
            closes the stance to is at least this [m] (:func:`mpc.dcm_step_offset`); 0: the symmetric
            widths ``2 d -+ |v_y| T``.
        max_command_accel: rate limits of the (vx, vy, yaw_rate) command [m/s^2, m/s^2, rad/s^2]
            (None: the command is used as given).
        contact_detection: use the measured foot contacts around the scheduled touchdown: a swing foot that
            touches the ground in the last ``1 - early_contact_fraction`` of its swing is held as a
            stance foot at once (early touchdown), and a foot scheduled in stance that has not touched
            down yet keeps swinging down at ``late_contact_speed`` for up to ``late_contact_window`` s.
            Without it the swing task drags a foot that already stands on the ground (and the QP
            trades the stance forces for it), or the contact task holds a foot in the air.
        velocity_filter_hz: cutoff [Hz] of a first-order low-pass on the measured joint velocities before
            the MPC and WBC use them (a minimal state estimator: white velocity noise enters the
            task-space feedback of a 29-DoF chain otherwise); ``None`` = no filter.
        base_velocity_filter_hz: the same for the measured base twist (body frame) [Hz].
        velocity_filter_predict: the filters predict the velocities with the WBC's accelerations of the
            previous period before they correct them with the measurement (a steady-state Kalman
            filter on ``v_dot = a``): the estimate follows the commanded motion without the lag of a
            plain low-pass, so the cutoff can be much lower.
        com_joint_velocity_filter_hz: the CoM velocity that the MPC's initial state and the footholds
            (Raibert and capture point) read is the base twist's rigid-body velocity at the CoM,
            ``v_base + w x (p_com - p_base)`` [m/s, world], plus the joints' share of Pinocchio's CoM
            velocity ``J_com v`` low-passed (first order) at this cutoff [Hz]; 0 drops the joints' share,
            ``None`` = ``J_com v`` as it is. The joints' share carries the joint-velocity noise (on a
            29-DoF humanoid it topples the walk through the footholds), but also the CoM's motion
            relative to the pelvis (the lateral sway the capture-point footholds plan for). The WBC's
            own CoM task (if any) keeps the full velocity.
        orientation_filter_hz: the controller reads the base orientation from a complementary filter:
            propagated with the measured body angular velocity (gyro) every period, then pulled
            toward the measured orientation with this first-order cutoff [Hz] (on SO(3): ``R <- R
            exp(alpha log(R^T R_meas))``); ``None`` = the measured orientation as it comes. White
            IMU tilt noise otherwise enters the base orientation task's feedback and the MPC state.
        wbc_feedforward: the WBC's base acceleration references are the single-rigid-body accelerations
            that the MPC's forces give (``sum f / m - g``, ``I^-1 sum r x f``) instead of zero. Without them
            the WBC's base tasks ask for no acceleration, which a gait whose stance feet do not stand on
            a line through the CoM (pace: one side; bound: one end) can meet only by dropping the
            contact forces (w_force is small): it falls in 0.2 s. Off for the trot (its diagonal lines
            pass through the CoM).
        stance_width_scale: the footholds' lateral distance from the CoM, as a fraction of the nominal
            stance's (a pace on narrower feet: the one-side support's roll moment is ``m g`` times it).
        lead_in_gait, lead_in_s: the gait starts (from a stand, or switched to) behind ``lead_in_s`` [s]
            of the lead-in gait's timing with its own config otherwise (a pace behind a trot that brings
            the feet under the body first: from the wide stand its first one-side support falls).
        switch_settle_s: a switch away from this gait holds all feet down this long [s] once they all
            stand, before the next gait starts (a bound leaves with a pitch rate of ~3 rad/s that a
            trot's first diagonal support cannot take; the Go2 profile's bound: 0.08 s).
        gait_period_scale_by_speed: ``((speed [m/s], scale), ...)``, speeds increasing: the gait period
            (``gait_period_s`` or the gait's own) times the scale interpolated (held beyond the ends) at the
            commanded speed ``|(vx, vy)|``, the cycle's phase kept where it is when it changes; empty: the
            period at every speed. A shorter period at speed shortens the stance, and with it the sway
            its diagonal support line makes (``benchmarks/go2_gaits.py --sway``).
        gait_duty_by_speed: ``((speed [m/s], duty factor), ...)``, speeds increasing: the gait's duty factor
            interpolated (held beyond the ends) at the commanded speed, the cycle's phase kept (a foot whose
            phase crosses the new stance/swing boundary changes its contact flag); empty: the gait's own.
            A duty below 0.5 makes a trot a flying trot: a shorter stance keeps the stance stride within the
            legs' reach at speed, and a longer swing slows the swing joints (``v d / (1 - d)`` relative to
            the hip).
        side_step: :class:`SideStepConfig`, the settings that replace ``max_position_error`` and
            ``dcm_switch_fraction`` while a lateral velocity is commanded (off by default).
        turn: :class:`TurnConfig`, extra yaw gains of the WBC's base orientation while a yaw rate is
            commanded (off by default).
        fast_walk: :class:`FastWalkConfig`, the WBC's base position weight and the pivot switch while a fast
            forward walk is commanded (off by default).
        push_recovery: :class:`PushRecoveryConfig`, step location and timing from the DCM error after a large
            push (capture-point footholds; off by default).
        start_shift: :class:`StartShiftConfig`, a weight shift over the first stance foot before the first
            step of a gait started from a stand (off by default).
        slip_friction: :class:`SlipFrictionConfig`, a lower friction coefficient in both QPs after a stance
            foot slips (off by default).
        friction_compensation: joint friction added to the WBC torques as feed-forward (at the WBC's
            ``qd_des``); the default compensates nothing.
        friction_observer: online estimate of the joint friction (:mod:`wbc.friction`) fed forward in
            place of ``friction_compensation`` (which becomes its prior); off by default.
        mpc, wbc, footstep, swing: component configs.
        speed_schedule: ``((speed [m/s], config), ...)``, speeds increasing (gain scheduling): while the
            rate-limited commanded speed ``|(vx, vy)|`` is at or above a speed, and the gait is this
            config's, the controller runs that config's scheduled settings (:data:`SCHEDULED_FIELDS`:
            the MPC's weights, the WBC's gains, weights and pyramid, the joint PD, the swing height, the
            Raibert gain, the gait period); below the first speed, this config's own. An entry's other
            settings are not used (this config's stand, :meth:`with_scheduled_settings`). Empty: no
            schedule. Why: a config tuned on commands up to some
            speed is only validated there (``wbc/tuned/<robot>.json``'s ``speed_schedule_mps``,
            :func:`wbc.search_space.classical_config`).
    """

    gait: str = "trot"
    gait_period_s: float | None = None
    control_dt: float = 0.004
    mpc_every: int = 6
    base_height: float | None = None
    kp_stance: float | None = 5.0
    kd_stance: float | None = 1.0
    kp_swing: float | None = 30.0
    kd_swing: float | None = 1.0
    max_position_error: float = 0.1
    max_yaw_error: float = 0.2
    stand_when_idle: bool = True
    idle_command_eps: float = 1e-3
    contact_detection: bool = False
    early_contact_fraction: float = 0.5
    late_contact_window: float = 0.1
    late_contact_speed: float = 0.3
    foothold: Literal["raibert", "capture_point"] = "raibert"
    min_step_width: float = 0.0
    max_step_width: float = 0.45
    max_command_accel: tuple[float, float, float] | None = None
    max_step_length: float = 0.35
    dcm_switch_fraction: float = 0.0
    min_trailing_step_width: float = 0.0
    velocity_filter_hz: float | None = None
    base_velocity_filter_hz: float | None = None
    velocity_filter_predict: bool = False
    com_joint_velocity_filter_hz: float | None = None
    orientation_filter_hz: float | None = None
    wbc_feedforward: bool = False
    stance_width_scale: float = 1.0
    lead_in_gait: str | None = None
    lead_in_s: float = 0.0
    switch_settle_s: float = 0.0
    gait_period_scale_by_speed: tuple[tuple[float, float], ...] = ()
    gait_duty_by_speed: tuple[tuple[float, float], ...] = ()
    side_step: SideStepConfig = field(default_factory=SideStepConfig)
    turn: TurnConfig = field(default_factory=TurnConfig)
    fast_walk: FastWalkConfig = field(default_factory=FastWalkConfig)
    push_recovery: PushRecoveryConfig = field(default_factory=PushRecoveryConfig)
    start_shift: StartShiftConfig = field(default_factory=StartShiftConfig)
    slip_friction: SlipFrictionConfig = field(default_factory=SlipFrictionConfig)
    friction_compensation: JointFrictionModel = field(default_factory=JointFrictionModel)
    friction_observer: FrictionObserverConfig = field(default_factory=FrictionObserverConfig)
    mpc: MPCConfig = field(default_factory=MPCConfig)
    wbc: WBCConfig = field(default_factory=WBCConfig)
    footstep: FootstepConfig = field(default_factory=FootstepConfig)
    swing: SwingConfig = field(default_factory=SwingConfig)
    speed_schedule: tuple[tuple[float, ClassicalConfig], ...] = ()

    def __post_init__(self) -> None:
        self._check_speed_schedule()
        if self.slip_friction.enabled and not self.slip_friction.mu < self.mpc.mu:
            raise ValueError(
                f"slip_friction.mu ({self.slip_friction.mu}) must be below the MPC's mu ({self.mpc.mu}): it lowers it"
            )
        if not self.control_dt > 0.0:
            raise ValueError(f"control_dt must be positive, got {self.control_dt}")
        if self.mpc_every < 1:
            raise ValueError(f"mpc_every must be >= 1, got {self.mpc_every}")
        for name, k_max in (("gait_period_scale_by_speed", math.inf), ("gait_duty_by_speed", 1.0)):
            table = getattr(self, name)
            if any(not (math.isfinite(v) and math.isfinite(k) and v >= 0.0 and 0.0 < k <= k_max) for v, k in table):
                raise ValueError(f"{name} needs (speed >= 0, value in (0, {k_max}]) pairs, got {table}")
            if any(b <= a for a, b in itertools.pairwise(v for v, _ in table)):
                raise ValueError(f"{name} speeds must increase, got {table}")
        for name in ("lead_in_s", "switch_settle_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0 [s], got {value}")
        if not 0.0 < self.stance_width_scale <= 2.0:
            raise ValueError(f"stance_width_scale must be in (0, 2], got {self.stance_width_scale}")
        if self.gait_period_s is not None and not self.gait_period_s > 0.0:
            raise ValueError(f"gait_period_s must be positive (or None), got {self.gait_period_s}")
        for name in ("velocity_filter_hz", "base_velocity_filter_hz", "orientation_filter_hz"):
            hz = getattr(self, name)
            if hz is not None and not hz > 0.0:
                raise ValueError(f"{name} must be positive (or None), got {hz}")
        hz = self.com_joint_velocity_filter_hz
        if hz is not None and not (math.isfinite(hz) and hz >= 0.0):
            raise ValueError(f"com_joint_velocity_filter_hz must be >= 0 (or None), got {hz}")

    def with_scheduled_settings(self, other: ClassicalConfig) -> ClassicalConfig:
        """This config with ``other``'s :data:`SCHEDULED_FIELDS` (a level of :attr:`speed_schedule`: only
        those settings of an entry are used, so a config changed after the schedule was built, e.g. its
        friction observer, keeps that change at every level). Without a schedule."""
        return replace(
            self,
            speed_schedule=(),
            **{f: getattr(other, f) for f in SCHEDULED_FIELDS if "." not in f and f != "wbc"},
            mpc=replace(self.mpc, state_weights=other.mpc.state_weights, alpha=other.mpc.alpha),
            wbc=replace(self.wbc, **{f: getattr(other.wbc, f) for f in WholeBodyController.RETUNABLE_FIELDS}),
            swing=replace(self.swing, lift_height=other.swing.lift_height),
            footstep=replace(self.footstep, k_velocity=other.footstep.k_velocity),
        )

    def _check_speed_schedule(self) -> None:
        table = self.speed_schedule
        if not table:
            return
        speeds = [v for v, _ in table]
        if any(not (math.isfinite(v) and v > 0.0) for v in speeds) or any(
            b <= a for a, b in itertools.pairwise(speeds)
        ):
            raise ValueError(f"speed_schedule speeds must be finite, > 0 and increasing [m/s], got {speeds}")
        for v, cfg in table:
            if not isinstance(cfg, ClassicalConfig) or cfg.speed_schedule:
                raise ValueError(f"speed_schedule at {v:g} m/s: expected a ClassicalConfig without its own schedule")


#: The settings :attr:`ClassicalConfig.speed_schedule` may change (``wbc``: the fields
#: :meth:`wbc.WholeBodyController.retune` takes).
SCHEDULED_FIELDS = (
    "mpc.state_weights",
    "mpc.alpha",
    "wbc",
    "kp_stance",
    "kd_stance",
    "kp_swing",
    "kd_swing",
    "swing.lift_height",
    "footstep.k_velocity",
    "gait_period_s",
)


def default_classical_config(robot: Robot, gait: str | None = None, **overrides: object) -> ClassicalConfig:
    """The tuned config of a robot, from the ``classical`` part of its profile (:mod:`robots.profiles`;
    Go2: trot, G1: walk), with fields overridden by keyword.

    The profile holds a partial :class:`ClassicalConfig` as a nested dict, with a small vocabulary for
    values that depend on the model: ``base_height_offset_m`` (base height = nominal + offset [m]),
    ``mpc.f_max_per_weight`` (``f_max`` = this times ``m g``), ``mpc.foot_load_ratio`` (of
    :meth:`mpc.MPCConfig.for_robot`, the base the other ``mpc`` fields override),
    ``wbc.posture_joint_weights`` as a ``((joint regex, weight), ...)`` table (first match wins),
    ``contact_mu`` (the friction coefficient both the MPC's and the WBC's pyramids assume, unless
    ``mpc.mu`` / ``wbc.mu`` set one of them apart), ``contact_pyramid`` (both pyramids' shape, ``"box"`` or
    ``"diamond"``, :func:`mpc.friction_pyramid_faces`; ``mpc.pyramid`` / ``wbc.pyramid`` apart), ``gaits``
    (``{gait name: partial config}``, merged
    over the rest for that gait: per-gait period, MPC weights, swing height, footholds). The WBC runs at
    ``control_dt``.

    Raises:
        ValueError: a profile key or value that does not fit (the message names the key).
    """
    name = robot.config.name
    where = f"robot profile {name!r} classical"
    data = dict(get_profile(name).classical)
    # Per-gait settings (``gaits: {name: partial config}``) merged over the robot's: a gait is data.
    per_gait = data.pop("gaits", {})
    gait_name = gait if gait is not None else data.get("gait", ClassicalConfig.gait)
    if gait_name in per_gait:
        data = merge_dicts(data, per_gait[gait_name])
    height_offset = data.pop("base_height_offset_m", None)
    if height_offset is not None:
        data["base_height"] = float(robot.q_nominal[2]) + float(height_offset)
    mpc = dict(data.pop("mpc", {}))
    wbc = dict(data.pop("wbc", {}))
    # One friction coefficient for both friction pyramids (MPC and WBC): a WBC cone wider than the MPC's
    # would ask the feet for forces the MPC's plan never assumed the ground can give.
    contact_mu = data.pop("contact_mu", None)
    if contact_mu is not None:
        mpc.setdefault("mu", float(contact_mu))
        wbc.setdefault("mu", float(contact_mu))
    contact_pyramid = data.pop("contact_pyramid", None)
    if contact_pyramid is not None:  # the shape of both pyramids, like contact_mu
        mpc.setdefault("pyramid", str(contact_pyramid))
        wbc.setdefault("pyramid", str(contact_pyramid))
    if "f_max_per_weight" in mpc:
        mpc["f_max"] = float(mpc.pop("f_max_per_weight")) * robot.mass * 9.81
    mpc_base = MPCConfig.for_robot(robot, foot_load_ratio=mpc.pop("foot_load_ratio", None))
    data["mpc"] = from_dict(MPCConfig, mpc, where=f"{where}.mpc", base=mpc_base)
    if "posture_joint_weights" in wbc:
        table = from_dict(_JointTable, {"table": wbc["posture_joint_weights"]}, where=f"{where}.wbc").table
        wbc["posture_joint_weights"] = tuple(robot.config.gain_for(table, j) for j in robot.joint_names)
    control_dt = data.get("control_dt", ClassicalConfig.control_dt)
    data["wbc"] = from_dict(WBCConfig, wbc, where=f"{where}.wbc", base=WBCConfig(dt=control_dt))
    if gait is not None:
        data["gait"] = gait
    cfg = from_dict(ClassicalConfig, data, where=where)
    return replace(cfg, **overrides) if overrides else cfg


@dataclass(frozen=True)
class _JointTable:
    """A ``((joint regex, value), ...)`` table of a profile (typed by the loader)."""

    table: tuple[tuple[str, float], ...]


class ClassicalController:
    """Convex MPC + QP whole-body controller for any registered robot.

    Implements the harness' Controller protocol (``reset``, ``compute``, ``info``). The velocity
    command is read from ``state.command`` = (vx, vy, yaw_rate) in the heading frame.

    Args:
        robot: the robot. gait: gait name (default: the robot's walking gait). config: overrides the
            robot's default config entirely.
    """

    name = "classical"

    def __init__(
        self,
        robot: Robot,
        gait: str | None = None,
        config: ClassicalConfig | None = None,
        gait_schedule: Sequence[tuple[float, str]] = (),
        gait_configs: Mapping[str, ClassicalConfig] | None = None,
    ) -> None:
        self.robot = robot
        self.config = cfg = config or default_classical_config(robot, gait)
        self.control_dt = cfg.control_dt
        self.srb = SRBModel.from_robot(robot)
        self.wbc = WholeBodyController(robot, cfg.wbc)
        if cfg.slip_friction.enabled and not self.wbc.sole_feet.all():
            # A point foot rolls as it stands: its frame turns without the contact slipping.
            raise ValueError(f"slip_friction needs flat soles; {robot.config.name}'s feet touch at points")
        self._gait_configs = dict(gait_configs or {})
        self._gait_configs.setdefault(cfg.gait, cfg)
        self.gait_schedule = _check_gait_schedule(gait_schedule, len(robot.config.feet))
        self._modes: dict[str, _GaitMode] = {}
        self._initial_gait = cfg.gait
        self._data = robot.model.createData()
        self._idx = np.asarray(robot.contact_foot_index)
        pin.centerOfMass(robot.model, self._data, robot.q_nominal)
        com_base = self._data.com[0] - robot.q_nominal[:3]
        # Nominal footholds (hips) centred on the CoM: a diagonal pair placed off the CoM cannot
        # balance gravity's moment about its own line, and the trot drifts.
        self._p_foot_base = foot_offsets_base(robot)  # (n_feet, 3)
        self._p_foot_base[:, :2] += com_base[:2] - self._p_foot_base[:, :2].mean(axis=0)
        self._com_base_y = float(com_base[1])
        self._p_contact_foot = contact_offsets_foot(robot)  # (nc, 3)
        self._z_foothold = foothold_height(robot)
        # The swing task tracks a frame per foot (contact point for ball feet, foot frame for soles):
        # its offset from the foot reference point, in the yaw frame at the nominal pose.
        pin.framesForwardKinematics(robot.model, self._data, robot.q_nominal)
        p_swing_nominal = np.array([self._data.oMf[f].translation for f in self.wbc.swing_frame_ids])
        self._swing_offset = p_swing_nominal - (self._p_foot_base + robot.q_nominal[:3])
        self._p_foot_nominal = self._p_foot_base.copy()
        # config.speed_schedule's levels: 0 = the config itself, k = it with the k-th entry's scheduled
        # settings (built once: a level swap allocates no config). Each keeps the schedule, which
        # _stage_contacts reads to adapt the gait period.
        self._level_configs = (
            cfg,
            *(
                replace(cfg.with_scheduled_settings(c), speed_schedule=cfg.speed_schedule)
                for _, c in cfg.speed_schedule
            ),
        )
        self._level_speeds = np.array([v for v, _ in cfg.speed_schedule])
        self._level = 0
        self._mu_scale = 1.0  # config.slip_friction's scale of both QPs' friction coefficients (1: off)
        self._use_gait(cfg.gait)
        pin.centerOfMass(robot.model, self._data, robot.q_nominal)
        self._com_offset_z = float(self._data.com[0][2] - robot.q_nominal[2])
        self.base_height = cfg.base_height if cfg.base_height is not None else float(robot.q_nominal[2])
        nj = robot.nj
        is_leg = np.zeros(nj, dtype=bool)
        self._leg_joint_foot = -np.ones(nj, dtype=int)
        for foot, link in enumerate(robot.config.foot_links):
            for j in _joints_supporting(robot, link):
                is_leg[j] = True
                self._leg_joint_foot[j] = foot
        self._is_leg = is_leg
        self._joint_off_leg = self._leg_joint_foot < 0  # (nj,) the friction observer's sample mask parts
        self._joint_leg_foot = np.maximum(self._leg_joint_foot, 0)
        # (nv,) gains of the velocity filters (1: unfiltered): base twist, then joints.
        self._v_alpha = np.ones(robot.model.nv)
        for sl, hz in ((slice(0, 6), cfg.base_velocity_filter_hz), (slice(6, None), cfg.velocity_filter_hz)):
            if hz is not None:
                self._v_alpha[sl] = cfg.control_dt / (cfg.control_dt + 1.0 / (2.0 * np.pi * hz))
        self._com_alpha = 0.0  # the CoM velocity's joint-share low-pass gain per period (0: dropped)
        if cfg.com_joint_velocity_filter_hz:
            hz = cfg.com_joint_velocity_filter_hz
            self._com_alpha = cfg.control_dt / (cfg.control_dt + 1.0 / (2.0 * np.pi * hz))
        self._R_alpha = 1.0  # the orientation filter's correction gain per period (1: unfiltered)
        if cfg.orientation_filter_hz is not None:
            self._R_alpha = cfg.control_dt / (cfg.control_dt + 1.0 / (2.0 * np.pi * cfg.orientation_filter_hz))
        self._gain_cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
        self._filtered = cfg.velocity_filter_hz is not None or cfg.base_velocity_filter_hz is not None
        # Frames whose positions the state stage reads (contact points and swing frames, each once).
        ids = list(dict.fromkeys((*robot.contact_frame_ids, *self.wbc.swing_frame_ids)))
        self._state_frame_ids = tuple(ids)
        self._contact_rows = np.array([ids.index(f) for f in robot.contact_frame_ids])
        self._swing_rows = np.array([ids.index(f) for f in self.wbc.swing_frame_ids])
        fc = cfg.friction_compensation
        self._friction = (*fc.per_joint(robot), fc.eps) if fc.damping or fc.coulomb else None
        self._observer = None
        if cfg.friction_observer.enabled:
            self._observer = JointFrictionObserver(robot, cfg.friction_observer, *fc.per_joint(robot))
        self._recovery_ticks, self._recovering, self._clock_rate = 0, False, 1.0  # config.push_recovery (reset)
        self.push_recoveries, self.dcm_error_max = 0, 0.0
        self.reset_counters()

    # ------------------------------------------------------------------ protocol
    def reset_counters(self) -> None:
        self.wbc_failures = 0  # WBC steps answered by the previous/static torques or the damped stand
        self.wbc_relaxed = 0  # WBC QP failures answered by the relaxed QP (WBCConfig.relaxed_fallback)
        self.mpc_failures = 0
        self.nonfinite_inputs = 0  # calls with a NaN/inf (or degenerate) state, command or time
        self.n_calls = 0
        self.mpc_solves = 0

    def reset(self, state: RobotState) -> None:
        self._pending_gait: str | None = None
        self._pending_after = -np.inf
        self._all_down_at = np.inf
        self._schedule_next = 0
        self.gait_switches = 0
        # Level 0 before the gait begins: _use_gait then reads its config and period, also when the
        # episode starts in a lead-in gait (where the schedule does not run).
        self._use_speed_level(0)
        self._begin_gait(self._initial_gait, state.t)
        self.reset_counters()
        for mode in self._modes.values():
            mode.mpc.reset()
        self.wbc.reset()
        self.wbc.set_base_position_weight(self.wbc.config.w_base)  # config.fast_walk's may be set
        self._fast_now = False
        self._recovery_ticks = 0  # control periods config.push_recovery stays on (0: off)
        self._recovering = False
        self._clock_rate = 1.0  # the gait clock's rate (config.push_recovery's step timing; 1: real time)
        self.push_recoveries = 0  # times config.push_recovery switched on
        self.dcm_error_max = 0.0  # [m] largest DCM error seen (config.push_recovery enabled)
        self._t0 = state.t
        self._gait_t0 = state.t
        self._p_ref_xy = state.p_base_world[:2].copy()
        self._yaw_ref = state.yaw
        n_feet = len(self.robot.config.feet)
        self._swing: list[SwingTrajectory | None] = [None] * n_feet
        self._holding = np.zeros(n_feet, dtype=bool)
        self._prev_contact = np.ones(n_feet, dtype=bool)
        self._contact_eff = np.ones(n_feet, dtype=bool)
        self._early = np.zeros(n_feet, dtype=bool)
        self._late = np.zeros(n_feet, dtype=bool)
        self._cmd_filtered = np.zeros(3)
        self._v_filtered: np.ndarray | None = None  # (nv,) filtered base twist (body) and joint velocities
        self._R_filtered: np.ndarray | None = None  # (3, 3) filtered base orientation (world <- base)
        self._v_com_joints: np.ndarray | None = None  # (3,) low-passed joints' share of the CoM velocity [m/s]
        self._a_wbc = np.zeros(self.robot.model.nv)  # (nv,) WBC accelerations of the last period
        self._f_mpc = None
        self._a_ff, self._dw_ff = _ZERO3, _ZERO3  # the WBC's base acceleration references (wbc_feedforward)
        self._dw_turn: np.ndarray | None = None  # (3,) the turn's extra yaw acceleration reference (config.turn)
        # config.start_shift: armed until a gait starts from a stand; the ramp's start and end times [s], its
        # target offset of the base reference (2,) [m, world] and the offset now (None: no shift running).
        self._shift_armed = self.config.start_shift.enabled
        # config.slip_friction: per foot, the time it has stood [s] and the periods in a row it turned; the
        # time the lowered friction ends [s] (-inf: off) and the scale of both QPs' mu in use now.
        n_feet = len(self.robot.config.feet)
        self._stood_s = np.zeros(n_feet)
        self._turning = np.zeros(n_feet, dtype=int)
        self._slip_until = -np.inf
        self.slip_events = 0  # times config.slip_friction switched the lower friction on
        if self._mu_scale != 1.0:
            self._mu_scale = 1.0
            self._apply_friction()
        self._shift_t0 = self._shift_end = -np.inf
        self._shift_target = np.zeros(2)
        self._shift_offset: np.ndarray | None = None
        self._last_cmd: JointCommand | None = None
        self._k = 0
        if self._observer is not None:
            self._observer.reset()

    def info(self) -> dict:
        """Counters since the last reset.

        ``qp_failures = wbc_failures + mpc_failures``: control steps without a QP solution (previous
        torques, static torques or the damped stand; an MPC that kept its previous forces).
        ``wbc_relaxed``: WBC QP failures answered by the relaxed QP instead (not in ``qp_failures``).
        ``nonfinite_inputs``: calls whose state, command or time held NaN/inf (damped stand; also
        counted in ``wbc_failures``). ``gait``, ``gait_period_s``: the gait in use now and its period [s];
        ``gait_switches``: gait switches done (``request_gait``, the gait schedule). ``push_recoveries``:
        times ``config.push_recovery`` switched on (a large DCM error). ``slip_events``: times
        ``config.slip_friction`` lowered the friction (a standing sole slipped). With the friction
        observer: ``friction_damping_est_mean``,
        ``friction_coulomb_est_mean``, its current (D, F) averaged over the joints [N m s/rad, N m],
        and its gate's ``friction_gate_*`` (:meth:`wbc.friction.JointFrictionObserver.info`).
        """
        return {
            "qp_failures": self.wbc_failures + self.mpc_failures,
            "wbc_failures": self.wbc_failures,
            "wbc_relaxed": self.wbc_relaxed,
            "mpc_failures": self.mpc_failures,
            "nonfinite_inputs": self.nonfinite_inputs,
            "mpc_solves": self.mpc_solves,
            "control_calls": self.n_calls,
            "gait": self.gait.name,
            "gait_period_s": self.gait.period_s,
            "gait_switches": self.gait_switches,
            "push_recoveries": self.push_recoveries,
            "slip_events": self.slip_events,
            **({} if self._observer is None else self._observer.info()),
        }

    def gait_features(self, t: float) -> dict[str, np.ndarray]:
        """Per-foot gait phase (sin, cos) and the planned contact flags at time t (for RL observations)."""
        tg = t - self._gait_t0
        phase = self.scheduler.phase(tg)
        return {
            "phase_sin": np.sin(2 * np.pi * phase),
            "phase_cos": np.cos(2 * np.pi * phase),
            "contact_plan": self._contact_now(tg).astype(float),
        }

    # ------------------------------------------------------------------ gaits
    def request_gait(self, name: str) -> None:
        """Switch to the gait ``name`` at the next instant all feet stand: the feet in stance stay down,
        the swinging ones finish their swing, then the new gait starts its cycle (with its own config:
        period, MPC, footholds, swing, gains; the WBC, filters and friction settings stay the first
        gait's). ``name`` must be a gait of this robot (ValueError otherwise)."""
        get_gait(name, len(self.robot.config.feet))
        self._pending_gait = None if name == self.gait.name and name == self.config.gait else name
        self._pending_after = -np.inf

    def _gait_mode(self, name: str) -> _GaitMode:
        """The per-gait parts (built once per gait): config, gait, scheduler, MPC, footholds' stance."""
        mode = self._modes.get(name)
        if mode is None:
            cfg = self._gait_configs.get(name)
            if cfg is None:
                cfg = replace(default_classical_config(self.robot, name), wbc=self.config.wbc)
            if self.wbc.fixed_fields_changed(cfg.wbc) or cfg.control_dt != self.control_dt:
                raise ValueError(f"gait {name!r}: a gait switch keeps the WBC and its rate (wbc, control_dt)")
            # The WBC's gains may differ by the schedule's level only (the initial gait's
            # config.speed_schedule): the switch keeps the ones in use; another gait is not scheduled.
            if name != self._initial_gait:
                cfg = replace(cfg, wbc=self.wbc.config, speed_schedule=())
            gait = get_gait(cfg.gait, len(self.robot.config.feet))
            if cfg.gait_period_s is not None:
                gait = replace(gait, period_s=float(cfg.gait_period_s))
            p_foot = self._p_foot_nominal.copy()
            p_foot[:, 1] = self._com_base_y + cfg.stance_width_scale * (p_foot[:, 1] - self._com_base_y)
            mpc = ConvexMPC(self.srb, cfg.mpc, len(self.robot.contact_names))
            if self._mu_scale != 1.0:  # built while config.slip_friction lowers the friction
                mpc.config = replace(cfg.mpc, mu=cfg.mpc.mu * self._mu_scale)
            mode = self._modes[name] = _GaitMode(cfg, gait, GaitScheduler(gait), mpc, p_foot)
        return mode

    def _use_gait(self, name: str) -> None:
        mode = self._gait_mode(name)
        self.config, self.gait, self.scheduler, self.mpc = mode.config, mode.gait, mode.scheduler, mode.mpc
        self._p_foot_base = mode.p_foot_base
        self._gain_cache = {}
        # gait_period_scale_by_speed scales it; the speed schedule's level sets it for the initial gait.
        scheduled = name == self._initial_gait and len(self._level_configs) > 1
        self._base_period = self._level_period() if scheduled else self.gait.period_s
        self._base_duty = self.gait.duty_factor  # gait_duty_by_speed replaces it

    def _begin_gait(self, name: str, t: float, lead_in: bool = True) -> None:
        """Start the gait ``name`` at time ``t`` [s], behind its lead-in (``config.lead_in_gait``) if it
        has one: the lead-in gait's timing with this gait's config for ``lead_in_s``, then this gait."""
        self._use_gait(name)
        cfg = self.config
        if not lead_in or cfg.lead_in_gait is None or not cfg.lead_in_s > 0.0:
            return
        lead = get_gait(cfg.lead_in_gait, len(self.robot.config.feet))
        if cfg.gait_period_s is not None:
            lead = replace(lead, period_s=float(cfg.gait_period_s))
        self.gait, self.scheduler = lead, GaitScheduler(lead)
        self._pending_gait, self._pending_after = name, t + cfg.lead_in_s

    def _level_period(self) -> float:
        """The gait period [s] of the current speed level's config, before ``gait_period_scale_by_speed``."""
        c = self._level_configs[self._level]
        return float(c.gait_period_s or get_gait(c.gait, len(self.robot.config.feet)).period_s)

    def _use_speed_level(self, level: int) -> None:
        """Run level ``level`` of ``config.speed_schedule`` (0: the config itself) from this step on: its MPC
        weights, WBC gains, weights and pyramid (:meth:`WholeBodyController.retune`), joint PD, swing
        height, Raibert gain and gait period (adopted by :meth:`_adapt_timing`, the cycle phase kept).
        Only the initial gait's settings are scheduled (another gait keeps its own)."""
        if level == self._level:
            return
        cfg = self._level_configs[level]
        mode = self._modes[self._initial_gait]
        self._modes[self._initial_gait] = mode._replace(config=cfg)
        self._level = level
        self._apply_friction()
        if self.gait.name == self._initial_gait:
            self.config = cfg
            self._gain_cache = {}
            self._base_period = self._level_period()

    def _apply_friction(self) -> None:
        """The initial gait's MPC and the WBC on the current speed level's config, their friction coefficients
        times ``config.slip_friction``'s scale now (1: the config's own, the objects it built unchanged)."""
        cfg = self._level_configs[self._level]
        mpc_cfg, wbc_cfg = cfg.mpc, cfg.wbc
        if self._mu_scale != 1.0:
            mpc_cfg = replace(mpc_cfg, mu=mpc_cfg.mu * self._mu_scale)
            wbc_cfg = replace(wbc_cfg, mu=wbc_cfg.mu * self._mu_scale)
        self._modes[self._initial_gait].mpc.config = mpc_cfg  # read at each solve
        for name, mode in self._modes.items():  # another gait's MPC plans with its own config's mu
            if name != self._initial_gait:
                own = mode.config.mpc
                mode.mpc.config = replace(own, mu=own.mu * self._mu_scale) if self._mu_scale != 1.0 else own
        weight = self.wbc.position_task.weight  # config.fast_walk / push_recovery's, set this period
        self.wbc.retune(wbc_cfg)
        if self.config.fast_walk.enabled or self.config.push_recovery.enabled:
            self.wbc.set_base_position_weight(weight)

    def _update_slip_friction(self, state: RobotState, contact: np.ndarray, t: float) -> None:
        """``config.slip_friction``: count the standing feet that turn about the vertical (the WBC state's
        foot-frame angular velocity, world z [rad/s]) and lower both QPs' friction while one slips."""
        sf = self._level_configs[0].slip_friction  # the initial gait's, as the WBC's friction settings
        standing = contact & np.asarray(state.foot_contact, dtype=bool)
        self._stood_s = np.where(standing, self._stood_s + self.control_dt, 0.0)
        model, data = self.robot.model, self.wbc.state.data
        for f, fid in enumerate(self.wbc.swing_frame_ids):
            # While config.push_recovery is on, a turning sole tells of the push, not of the floor.
            if self._stood_s[f] < sf.min_stance_s or self._recovering:
                self._turning[f] = 0
                continue
            w_z = float(pin.getFrameVelocity(model, data, fid, pin.LOCAL_WORLD_ALIGNED).angular[2])
            self._turning[f] = self._turning[f] + 1 if abs(w_z) > sf.min_yaw_rate else 0
        if (self._turning >= sf.min_samples).any():
            if t >= self._slip_until:
                self.slip_events += 1
            self._slip_until = t + sf.hold_s
        scale = sf.mu / self._level_configs[0].mpc.mu if t < self._slip_until else 1.0
        if scale != self._mu_scale:
            self._mu_scale = scale
            self._apply_friction()

    def _adapt_timing(self, speed: float, t: float) -> None:
        """The period of ``config.gait_period_scale_by_speed`` and the duty factor of
        ``config.gait_duty_by_speed`` at ``speed`` [m/s]; the cycle phase at ``t`` [s] is kept (the gait
        clock's origin moves), so a period change flips no foot's contact flag."""
        cfg = self.config
        period, duty = self._base_period, self._base_duty
        if cfg.gait_period_scale_by_speed:
            table = cfg.gait_period_scale_by_speed
            period *= float(np.interp(speed, [v for v, _ in table], [k for _, k in table]))
        if cfg.gait_duty_by_speed:
            table = cfg.gait_duty_by_speed
            duty = float(np.interp(speed, [v for v, _ in table], [d for _, d in table]))
        old = self.gait.period_s
        # A ramped command changes them every step: in steps of 1 ms and 0.005 of the cycle.
        if abs(period - old) < 1e-3 and abs(duty - self.gait.duty_factor) < 5e-3:
            return
        self.gait = replace(self.gait, period_s=period, duty_factor=duty)
        self.scheduler = GaitScheduler(self.gait)
        self._gait_t0 = t - (t - self._gait_t0) * period / old

    def _switch_gait_if_due(self, t: float) -> None:
        """Request the gait schedule's next gait once its time (from reset) has come."""
        sched = self.gait_schedule
        while self._schedule_next < len(sched) and t - self._t0 >= sched[self._schedule_next][0] - 1e-9:
            self.request_gait(sched[self._schedule_next][1])
            self._schedule_next += 1

    # ------------------------------------------------------------------ control
    def _filter_orientation(self, state: RobotState) -> RobotState:
        """A copy of ``state`` with the base orientation of ``config.orientation_filter_hz``'s complementary
        filter; the world-frame linear velocity and the body-frame angular velocity (gyro) are kept as
        measured, their other-frame copies and the projected gravity follow the filtered orientation."""
        R_meas = state.R_world_base
        if self._R_filtered is None:
            self._R_filtered = R_meas.copy()
        else:
            R_pred = self._R_filtered @ pin.exp3(state.w_base_body * self.control_dt)
            R = R_pred @ pin.exp3(self._R_alpha * pin.log3(R_pred.T @ R_meas))
            # Re-orthonormalise (a quaternion round trip): rounding would otherwise accumulate.
            self._R_filtered = pin.Quaternion(R).normalized().toRotationMatrix()
        R = self._R_filtered
        quat = pin.Quaternion(R).coeffs()  # (x, y, z, w)
        return replace(
            state,
            quat_base_wxyz=np.array([quat[3], quat[0], quat[1], quat[2]]),
            R_world_base=R.copy(),
            v_base_body=R.T @ state.v_base_world,
            w_base_world=R @ state.w_base_body,
            gravity_body=-R[2, :].copy(),
        )

    def _filter_velocities(self, state: RobotState) -> RobotState:
        """A copy of ``state`` with low-passed joint velocities and/or base twist (predicted with the WBC's
        accelerations first when ``config.velocity_filter_predict``)."""
        cfg, dt = self.config, self.control_dt
        v_meas = np.concatenate([state.v_base_body, state.w_base_body, state.qd_joints])
        if self._v_filtered is None:
            self._v_filtered = v_meas
        else:
            # Pinocchio's free-flyer a is the time derivative of the body-frame twist: v_dot = a.
            v_pred = self._v_filtered + self._a_wbc * dt if cfg.velocity_filter_predict else self._v_filtered
            self._v_filtered = v_pred + self._v_alpha * (v_meas - v_pred)
        v = self._v_filtered
        if cfg.base_velocity_filter_hz is None:
            return replace(state, qd_joints=v[6:].copy())
        R = state.R_world_base
        return replace(
            state,
            v_base_body=v[:3].copy(),
            w_base_body=v[3:6].copy(),
            v_base_world=R @ v[:3],
            w_base_world=R @ v[3:6],
            qd_joints=v[6:].copy(),
        )

    def _contact_now(self, tg: float) -> np.ndarray:
        return self.scheduler.contact_state(tg) | self._holding

    def compute(self, state: RobotState, t: float) -> JointCommand:
        """One control step: the joint command for ``state`` at time ``t`` [s].

        The stages run in this order, each a private method (``benchmarks/profile_control.py`` times
        them): state (velocity filters, kinematics), command filter, contact logic, reference
        integrator, footholds, MPC (every ``mpc_every`` steps), swing references, WBC, output.
        """
        begun = self._compute_begin(state, t)
        if isinstance(begun, JointCommand):
            return begun
        measured, q, v, cmd, v_cmd_world, contact, p_sw, v_sw, a_sw = begun
        sol = self._stage_wbc(q, v, cmd, v_cmd_world, contact, p_sw, v_sw, a_sw)
        return self._stage_output(sol, contact, measured, t)

    def _compute_begin(self, state: RobotState, t: float) -> JointCommand | tuple:
        """The stages before the WBC (state through swing references, the MPC at its rate).

        Returns the damped stand's command for an unusable state, else ``(measured state, q, v, cmd,
        v_cmd_world, contact, p_sw, v_sw, a_sw)``: what the WBC and output stages take
        (:class:`wbc.batched.BatchedClassicalController` runs the WBC stage of many robots together)."""
        self.n_calls += 1
        # Before anything reads the state: NaN/inf would otherwise enter the velocity filters (for good)
        # and the MPC/WBC problems.
        if _check_state(state, t):
            self.nonfinite_inputs += 1
            self.wbc_failures += 1
            if self._observer is not None:
                self._observer.skip()  # the damped stand is not the command the observer would model
            return self._fallback(state)
        measured = state  # the friction observer differentiates the unfiltered velocities
        state, q, v, x0, p_contact_now, p_swing_now = self._stage_state(state)
        cmd = self._stage_command(state)
        if self._level_configs[1:] and self.gait.name == self._initial_gait:
            self._use_speed_level(int(np.searchsorted(self._level_speeds, np.hypot(cmd[0], cmd[1]), side="right")))
        self._fast_now = self._fast_walking(cmd)
        self._recovering = self._recovery_ticks > 0
        self._recovery_ticks = max(self._recovery_ticks - 1, 0)
        if not self._recovering:
            self._clock_rate = 1.0
        if self.config.fast_walk.enabled or self.config.push_recovery.enabled:
            fast, rec = self.config.fast_walk, self.config.push_recovery
            w_base = fast.w_base if self._fast_now else self.wbc.config.w_base
            if self._recovering and rec.w_base is not None:
                w_base = rec.w_base
            self.wbc.set_base_position_weight(w_base)
        tg, contact, late = self._stage_contacts(state, t, cmd)
        if self._level_configs[0].slip_friction.enabled:
            self._update_slip_friction(state, contact, t)
        v_cmd_world = self._stage_reference(state, cmd)
        if self._shift_offset is not None:
            self._shift_offset = self._start_shift_offset(t)
        footholds = self._stage_footholds(state, x0, cmd, v_cmd_world, tg, contact, p_contact_now)
        # MPC at its own rate.
        if self._k % self.config.mpc_every == 0 or self._f_mpc is None:
            xy_error = self._p_ref_now() - state.p_base_world[:2]
            self._solve_mpc(x0, cmd, state.yaw, tg, contact, footholds, p_contact_now, xy_error)
        self._k += 1
        if self.config.wbc_feedforward:
            self._a_ff, self._dw_ff = self._srb_accelerations(x0, state.yaw, contact, p_contact_now)
        self._dw_turn = self._turn_yaw_acceleration(state, cmd)
        p_sw, v_sw, a_sw = self._stage_swing(state, tg, contact, late, footholds, p_swing_now)
        return measured, q, v, cmd, v_cmd_world, contact, p_sw, v_sw, a_sw

    def _stage_state(self, state: RobotState):
        """Filtered state, Pinocchio (q, v), the MPC state x0 (13,) and the contact and swing-frame
        positions (nc, 3), (nfeet, 3) [m, world].

        The control step's one Pinocchio pass: the WBC's ``computeAllTerms`` at (q, v)
        (:meth:`WholeBodyController.update_state`), whose CoM and frame placements the MPC state,
        footholds and swing references read here and the WBC reuses (``solve(state_ready=True)``)."""
        if self.config.orientation_filter_hz is not None:
            state = self._filter_orientation(state)
        if self._filtered:
            state = self._filter_velocities(state)
        q, v = state.q_pin(), state.v_pin()
        self.wbc.update_state(q, v)
        data = self.wbc.state.data
        x0 = srb_state_from_com(q, v, data)
        if self.config.com_joint_velocity_filter_hz is not None:
            v_rigid = base_twist_com_velocity(q, v, x0[3:6])
            share = x0[9:12] - v_rigid  # the joints' share J_com[:, 6:] qd
            if self._v_com_joints is None or self._com_alpha == 0.0:
                self._v_com_joints = share if self._com_alpha > 0.0 else np.zeros(3)
            else:
                pred = self._v_com_joints
                if self.config.velocity_filter_predict:
                    # Predicted with the WBC's joint accelerations (J_com's joint columns; the Jdot qd term
                    # left out), as the velocity filters: the commanded sway passes without lag.
                    J_joints = self.wbc.state.com()[2][:, 6:]
                    pred = pred + (J_joints @ self._a_wbc[6:]) * self.control_dt
                self._v_com_joints = pred + self._com_alpha * (share - pred)
            x0[9:12] = v_rigid + self._v_com_joints
        oMf = data.oMf
        p_frames = np.array([oMf[f].translation for f in self._state_frame_ids])
        return state, q, v, x0, p_frames[self._contact_rows], p_frames[self._swing_rows]

    def _stage_command(self, state: RobotState) -> np.ndarray:
        """The (vx, vy, yaw_rate) command, rate-limited when ``config.max_command_accel`` is set."""
        cfg = self.config
        cmd = np.asarray(state.command, dtype=float)
        if cfg.max_command_accel is not None:
            # Rate-limited command (a biped cannot take a step change of velocity in one step).
            step = np.asarray(cfg.max_command_accel, dtype=float) * self.control_dt
            self._cmd_filtered = self._cmd_filtered + np.clip(cmd - self._cmd_filtered, -step, step)
            if float(np.abs(cmd).max()) >= cfg.idle_command_eps:
                cmd = self._cmd_filtered
            else:
                self._cmd_filtered = cmd.copy()
        if state.t < self._shift_end:  # config.start_shift: the robot stands while its weight shifts
            self._cmd_filtered = np.zeros(3)
            return np.zeros(3)
        return cmd

    def _stage_contacts(self, state: RobotState, t: float, cmd: np.ndarray):
        """Gait time tg [s], effective contact flags (nfeet,) and late-touchdown flags (nfeet,)."""
        cfg = self.config
        # config.start_shift's stand is not an idle one (its command is held at zero).
        idle = cfg.stand_when_idle and float(np.abs(cmd).max()) < cfg.idle_command_eps and t >= self._shift_end
        if self.gait_schedule:
            self._switch_gait_if_due(t)
        if cfg.gait_period_scale_by_speed or cfg.gait_duty_by_speed or cfg.speed_schedule:
            self._adapt_timing(float(np.hypot(cmd[0], cmd[1])), t)
        if self._clock_rate != 1.0:
            # config.push_recovery's step timing: the gait clock runs faster (an earlier touchdown).
            self._gait_t0 -= (self._clock_rate - 1.0) * self.control_dt
        tg = t - self._gait_t0
        contact = self.scheduler.contact_state(tg)
        if self._pending_gait is not None and t >= self._pending_after:
            # A gait switch: feet that are down stay down; once all are, the new gait starts its cycle.
            self._holding |= contact
            if not self._holding.all():
                self._all_down_at = np.inf
            elif self._all_down_at == np.inf:
                self._all_down_at = t
            if t - self._all_down_at >= cfg.switch_settle_s - 1e-9:
                name, self._pending_gait = self._pending_gait, None
                after_lead_in = name == self.config.gait
                self._begin_gait(name, t, lead_in=not after_lead_in)
                cfg = self.config
                self.gait_switches += 0 if after_lead_in else 1
                self._holding[:] = False
                self._all_down_at = np.inf
                self._gait_t0 = t
                tg = 0.0
                contact = self.scheduler.contact_state(tg)
                self._swing = [None] * len(contact)
        if idle:
            # Feet that are down stay down; a foot in swing finishes its swing first.
            self._holding |= contact
        elif self._holding.any() and (self._pending_gait is None or t < self._pending_after):
            self._shift_armed |= cfg.start_shift.enabled and bool(self._holding.all())  # a start from a stand
            self._holding[:] = False
            self._gait_t0 = t  # restart the gait cycle from its start
            tg = 0.0
            contact = self.scheduler.contact_state(tg)
        if self._shift_armed and not idle:
            tg, contact = self._begin_start_shift(t)
        if t < self._shift_end:  # config.start_shift: every foot down while the weight shifts
            contact = np.ones_like(contact)
        contact = contact | self._holding
        late = np.zeros_like(contact)
        if cfg.contact_detection and not idle:
            touching = np.asarray(state.foot_contact, dtype=bool)
            t_lift = self.scheduler.time_since_liftoff(tg)
            early = ~contact & touching & (t_lift > cfg.early_contact_fraction * self.gait.swing_duration)
            self._early |= early
            self._early &= ~contact  # until the scheduled touchdown
            t_since_td = self.scheduler.stance_phase(tg) * self.gait.stance_duration
            late = contact & ~touching & ~self._prev_contact & (t_since_td < cfg.late_contact_window)
            self._late = (self._late | late) & contact & ~touching & (t_since_td < cfg.late_contact_window)
            late = self._late.copy()
            contact = (contact | self._early) & ~late
        self._contact_eff = contact
        return tg, contact, late

    def _begin_start_shift(self, t: float) -> tuple[float, np.ndarray]:
        """Start ``config.start_shift``'s weight shift at ``t`` [s]: the gait clock starts ``duration_s`` later,
        and the base reference's offset ramps toward the support that the gait's first lift-off leaves (the
        feet whose lift-off comes later than the first one's), ``shift_fraction`` of the way from the
        midpoint of the contact points (the state stage's placements). Returns the gait time [s] and the
        contact flags (nfeet,) now (every foot down)."""
        sh = self.config.start_shift
        oMf = self.wbc.state.data.oMf
        p_contact_now = np.array([oMf[f].translation for f in self.robot.contact_frame_ids])  # (nc, 3)
        self._shift_armed = False
        self._shift_t0, self._shift_end = t, t + sh.duration_s
        self._gait_t0 = self._shift_end
        phase = self.scheduler.phase(0.0)
        duty = self.gait.duty_factor
        # (nfeet,) each foot's first lift-off [s of gait time]
        t_lift = np.where(phase < duty, duty - phase, 1.0 + duty - phase) * self.gait.period_s
        support = t_lift > t_lift.min() + 1e-9  # the feet that still stand after the first lift-off
        if not support.any() or support.all():
            self._shift_target = np.zeros(2)
        else:
            p_support = p_contact_now[support[self._idx]].mean(axis=0)[:2]
            self._shift_target = sh.shift_fraction * (p_support - p_contact_now.mean(axis=0)[:2])
        self._shift_offset = np.zeros(2)
        return t - self._gait_t0, np.ones(len(t_lift), dtype=bool)

    def _start_shift_offset(self, t: float) -> np.ndarray | None:
        """(2,) ``config.start_shift``'s offset of the base reference [m, world] at ``t`` [s] (a cosine ramp up
        to the target through the stand, then linearly back to zero over ``release_s``); None once over."""
        sh = self.config.start_shift
        if t < self._shift_end:
            s = 0.5 * (1.0 - math.cos(math.pi * (t - self._shift_t0) / sh.duration_s))
        elif t < self._shift_end + sh.release_s:
            s = 1.0 - (t - self._shift_end) / sh.release_s
        else:
            return None
        return s * self._shift_target

    def _p_ref_now(self) -> np.ndarray:
        """(2,) the base's xy reference [m, world]: the integrated one plus ``config.start_shift``'s offset."""
        return self._p_ref_xy if self._shift_offset is None else self._p_ref_xy + self._shift_offset

    def _stage_reference(self, state: RobotState, cmd: np.ndarray) -> np.ndarray:
        """Integrate the reference pose from the command; returns the commanded velocity (3,) [m/s, world]."""
        cfg = self.config
        yaw = state.yaw
        c, s = np.cos(yaw), np.sin(yaw)
        v_cmd_world = np.array([c * cmd[0] - s * cmd[1], s * cmd[0] + c * cmd[1], 0.0])
        # Reference pose integrated from the command, kept within a bound of the measured pose.
        self._p_ref_xy += v_cmd_world[:2] * self.control_dt
        err = self._p_ref_xy - state.p_base_world[:2]
        n = np.linalg.norm(err)
        max_err = cfg.side_step.max_position_error if self._side_stepping(cmd) else cfg.max_position_error
        if self._recovering and cfg.push_recovery.max_position_error is not None:
            max_err = cfg.push_recovery.max_position_error
        if n > max_err:
            self._p_ref_xy = state.p_base_world[:2] + err * (max_err / n)
        self._yaw_ref += cmd[2] * self.control_dt
        dyaw = (self._yaw_ref - yaw + np.pi) % (2 * np.pi) - np.pi
        # min/max of Python scalars: np.clip's value (NaN included) without its ~4 us call.
        self._yaw_ref = yaw + float(min(max(dyaw, -cfg.max_yaw_error), cfg.max_yaw_error))
        return v_cmd_world

    def _fast_walking(self, cmd: np.ndarray) -> bool:
        """Whether ``config.fast_walk``'s settings apply to the (rate-limited) command (3,)."""
        fast = self.config.fast_walk
        return fast.enabled and abs(float(cmd[0])) >= fast.min_forward_speed

    def _side_stepping(self, cmd: np.ndarray) -> bool:
        """Whether ``config.side_step``'s settings apply to the (rate-limited) command (3,)."""
        side = self.config.side_step
        return side.enabled and abs(float(cmd[1])) >= side.min_lateral_speed

    def _turn_yaw_acceleration(self, state: RobotState, cmd: np.ndarray) -> np.ndarray | None:
        """(3,) world angular-acceleration reference [rad/s^2] of ``config.turn``'s extra yaw gains (only z
        non-zero), or None while no yaw rate is commanded (or the turn settings are off)."""
        turn = self.config.turn
        if not (turn.enabled and abs(float(cmd[2])) >= turn.min_yaw_rate):
            return None
        R_ref = pin.rpy.rpyToMatrix(0.0, 0.0, self._yaw_ref)
        e_z = float(pin.log3(R_ref @ state.R_world_base.T)[2])  # the orientation task's error about z
        dw_z = turn.extra_kp_yaw * e_z + turn.extra_kd_yaw * (float(cmd[2]) - float(state.w_base_world[2]))
        return np.array([0.0, 0.0, dw_z])

    def _stage_footholds(self, state, x0, cmd, v_cmd_world, tg, contact, p_contact_now) -> np.ndarray:
        """(nfeet, 3) footholds [m, world] of every foot for its next touchdown."""
        cfg = self.config
        yaw = state.yaw
        p_com, v_com = x0[3:6], x0[9:12]
        t_td = self.scheduler.time_to_touchdown(tg)
        p_hip = hip_positions_world(state.p_base_world, yaw, self._p_foot_base)
        footholds = raibert_footholds(
            p_hip, p_com, v_com, v_cmd_world, cmd[2], self.gait.stance_duration, t_td, self._z_foothold, cfg.footstep
        )
        if cfg.foothold == "capture_point":
            if cfg.push_recovery.enabled:
                self._update_recovery_gate(p_com, v_com, v_cmd_world)
            fraction = cfg.dcm_switch_fraction
            if self._side_stepping(cmd):
                fraction = cfg.side_step.dcm_switch_fraction
            elif self._fast_now and cfg.fast_walk.dcm_switch_fraction is not None:
                fraction = cfg.fast_walk.dcm_switch_fraction
            if self._recovering and cfg.push_recovery.dcm_switch_fraction is not None:
                fraction = cfg.push_recovery.dcm_switch_fraction
            footholds = self._capture_point_footholds(
                footholds, p_com, v_com, v_cmd_world, yaw, float(cmd[2]), t_td, contact, p_contact_now, fraction
            )
        return footholds

    def _stage_swing(self, state, tg, contact, late, footholds, p_swing_now):
        """Swing references (p, v, a) (nfeet, 3) each [m, m/s, m/s^2, world]: a trajectory starts at
        lift-off and is re-targeted to the latest foothold."""
        cfg = self.config
        n_feet = len(contact)
        p_sw = p_swing_now.copy()
        v_sw = np.zeros((n_feet, 3))
        a_sw = np.zeros((n_feet, 3))
        swinging = [i for i in range(n_feet) if not contact[i] or late[i]]
        if swinging:
            target_swing = footholds + self._swing_offset @ rot_z(state.yaw).T
            t_lift = self.scheduler.time_since_liftoff(tg)
        for i in range(n_feet):
            if late[i] and self._swing[i] is not None:
                # Late touchdown: keep going down from the foothold until the foot touches.
                traj = self._swing[i]
                end = traj.evaluate(traj.duration_s)
                t_late = float(self.scheduler.stance_phase(tg)[i] * self.gait.stance_duration)
                p_sw[i] = end.p_world - np.array([0.0, 0.0, cfg.late_contact_speed * t_late])
                v_sw[i] = np.array([0.0, 0.0, -cfg.late_contact_speed])
                continue
            if contact[i]:
                self._swing[i] = None
                continue
            if self._swing[i] is None:
                self._swing[i] = SwingTrajectory(p_swing_now[i], target_swing[i], self.gait.swing_duration, cfg.swing)
            _, (p_sw[i], v_sw[i], a_sw[i]) = self._swing[i].retarget_evaluate(float(t_lift[i]), target_swing[i])
        self._prev_contact = contact
        return p_sw, v_sw, a_sw

    def _stage_wbc(self, q, v, cmd, v_cmd_world, contact, p_sw, v_sw, a_sw):
        """The WBC reference from the MPC forces and the swing references, and the WBC's solution."""
        ref = self._wbc_reference(cmd, v_cmd_world, contact, p_sw, v_sw, a_sw)
        sol = self.wbc.solve(q, v, ref, state_ready=True)  # the state stage ran update_state(q, v)
        self._wbc_record(sol)
        return sol

    def _wbc_reference(self, cmd, v_cmd_world, contact, p_sw, v_sw, a_sw) -> WBCReference:
        """The WBC's reference: the integrated base pose, the MPC forces on the stance points, the swing
        references."""
        robot = self.robot
        stance_pts = contact[self._idx]
        f_ref = self._f_mpc * stance_pts[:, None]
        R_ref = pin.rpy.rpyToMatrix(0.0, 0.0, self._yaw_ref)
        return WBCReference(
            stance=stance_pts,
            p_base_world=np.array([*self._p_ref_now(), self.base_height]),
            v_base_world=v_cmd_world,
            R_base_world=R_ref,
            w_base_world=np.array([0.0, 0.0, cmd[2]]),
            a_base_world=self._a_ff,
            dw_base_world=self._dw_ff if self._dw_turn is None else self._dw_ff + self._dw_turn,
            q_joints=robot.q_joints_nominal,
            p_swing_world=p_sw,
            v_swing_world=v_sw,
            a_swing_world=a_sw,
            f_world=f_ref,
        )

    def _srb_accelerations(self, x0, yaw, contact, p_contact_now) -> tuple[np.ndarray, np.ndarray]:
        """(3,) linear [m/s^2] and (3,) angular [rad/s^2] accelerations (world) of the single rigid body
        under the MPC's forces on the stance points (``config.wbc_feedforward``)."""
        f = self._f_mpc * contact[self._idx][:, None]  # (nc, 3)
        a = f.sum(axis=0) / self.srb.mass - np.array([0.0, 0.0, self.srb.gravity])
        torque = np.cross(p_contact_now - x0[3:6], f).sum(axis=0)
        Rz = rot_z(yaw)
        return a, np.linalg.solve(Rz @ self.srb.I_body @ Rz.T, torque)

    def _wbc_record(self, sol) -> None:
        """Count the WBC's fallbacks; keep its accelerations for the velocity filters' prediction."""
        if sol.relaxed:
            self.wbc_relaxed += 1
        elif not sol.success:
            self.wbc_failures += 1
        self._a_wbc = sol.a

    def _stage_output(self, sol, contact: np.ndarray, measured: RobotState, t: float) -> JointCommand:
        """The joint command: the WBC's set-points and torques (plus the friction feed-forward: the given
        model's, or the observer's estimate from the ``measured`` (unfiltered) state at ``t`` [s]) with
        the stance/swing PD gains."""
        kp, kd = self._gains(contact)
        obs = self._observer
        if obs is None:
            out = JointCommand(sol.q_des, sol.qd_des, self._with_friction_feedforward(sol.tau, sol.qd_des), kp, kd)
        else:  # the observer's update, the command, the command stored (wbc.batched: the same, for all robots)
            q, v, free = self._observer_sample(measured, contact)
            obs.update(q, v, t, free)
            out = self._observed_command(sol, kp, kd)
            obs.command(q, v, t, out, free)
        self._last_cmd = out
        return out

    def _with_friction_feedforward(self, tau: np.ndarray, qd_des: np.ndarray) -> np.ndarray:
        """The WBC torques plus the friction model's at the commanded velocity (unchanged without one)."""
        if self._friction is None:
            return tau
        damping, coulomb, eps = self._friction
        tau_max = self.robot.limits.tau_max
        return np.clip(tau + friction_feedforward(qd_des, damping, coulomb, eps, tau_max), -tau_max, tau_max)

    def _observer_sample(self, measured: RobotState, contact: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The friction observer's sample: Pinocchio q (nq,), v (nv,) of the ``measured`` (unfiltered) state
        and the joints free of contact (nj,) bool. Joints on the chain of a foot that is (scheduled or
        measured) in contact are not sampled: the contact force enters their rows of the dynamics."""
        loaded = contact | np.asarray(measured.foot_contact, dtype=bool)
        free = self._joint_off_leg | ~loaded[self._joint_leg_foot]
        return measured.q_pin(), measured.v_pin(), free

    def _observed_command(self, sol, kp: np.ndarray, kd: np.ndarray) -> JointCommand:
        """The command with the observer's friction estimate fed forward (``config.friction_observer``)
        while its gate is open; shut, the command without the observer (bit for bit)."""
        obs = self._observer
        if obs.gate_is_open:
            tau_max = self.robot.limits.tau_max
            ff = friction_feedforward(sol.qd_des, obs.damping, obs.coulomb, obs.config.eps, tau_max)
            tau = np.clip(sol.tau + ff, -tau_max, tau_max)
        else:
            tau = self._with_friction_feedforward(sol.tau, sol.qd_des)
        return JointCommand(sol.q_des, sol.qd_des, tau, kp, kd)

    def _solve_mpc(self, x0, cmd, yaw, tg, contact, footholds, p_contact_now, xy_error) -> None:
        robot, cfg = self.robot, self.config
        N, dt = cfg.mpc.horizon, cfg.mpc.dt
        x_ref = reference_trajectory(x0, cmd[:2], float(cmd[2]), self.base_height + self._com_offset_z, N, dt)
        # The reference path starts at the integrated reference position, not at the measured one.
        x_ref[:, 3:5] += xy_error
        # The plan in gait time: a faster gait clock (config.push_recovery) covers more of it per MPC step.
        dt_gait = dt if self._clock_rate == 1.0 else dt * self._clock_rate
        plan_feet = self.scheduler.contact_plan(tg, dt_gait, N) | self._holding[None, :]
        if tg < 0.0:  # config.start_shift: every foot down until the gait clock starts
            plan_feet[tg + dt_gait * np.arange(N) < 0.0] = True
        plan_feet[0] = self._contact_eff
        plan = plan_feet[:, self._idx]  # (N, nc)
        # Lever arms: a point in stance now stays where it is until it lifts off; afterwards (and for
        # points in swing now) it is at its foot's next foothold.
        p_next = footholds_to_contacts(footholds, yaw, self._idx, self._p_contact_foot)  # (nc, 3)
        p_plan = lever_arm_positions(p_contact_now, p_next, plan)
        sol = self.mpc.solve(x0, x_ref, plan, p_plan)
        self.mpc_solves += 1
        if sol.success:
            self._f_mpc = sol.f_world_now
        else:
            self.mpc_failures += 1
            if self._f_mpc is None or not np.all(np.isfinite(sol.f_world_now)):
                _, f = gravity_compensation(robot, robot.q_nominal)
                self._f_mpc = f
            elif np.any(sol.f_world_now != 0.0):
                self._f_mpc = sol.f_world_now

    def _capture_point_footholds(
        self, footholds, p_com, v_com, v_cmd_world, yaw, yaw_rate, t_td, contact, p_contact_now, switch_fraction=None
    ):
        """Biped footholds of the swing feet from the LIPM's divergent component of motion (DCM).

        With the stance foot at u_s, the DCM ``xi = c + c_dot / w`` (w = sqrt(g / h)) evolves as
        ``xi(t) = u_s + (xi_0 - u_s) e^(w t)``; the swing foot lands at ``xi(t_touchdown) - b`` with the
        offset ``b`` of the periodic gait (:func:`mpc.dcm_step_offset`: step length ``v_x T``, step widths
        per side from ``2 d`` and ``v_y``), in the heading frame the base will have at touchdown (turning).
        ``switch_fraction``: the pivot's switch into the double support (None: ``config.dcm_switch_fraction``).
        """
        cfg = self.config
        if self._recovering:
            self._clock_rate = 1.0  # real time unless a swing foot's step time asks for less (below)
        n_feet = len(contact)
        if n_feet != 2:
            return footholds
        h = max(float(p_com[2]) - self._z_foothold, 0.1)
        w = np.sqrt(self.srb.gravity / h)
        if contact.all():
            if self._recovering:  # the next step sooner
                self._clock_rate = cfg.push_recovery.double_support_clock_rate
            return footholds
        out = footholds.copy()
        T = 0.5 * self.gait.period_s
        # When the pivot switches: the same time after every touchdown, so the step-to-step time stays T.
        fraction = cfg.dcm_switch_fraction if switch_fraction is None else switch_fraction
        t_switch = fraction * max(0.0, self.gait.stance_duration - T)
        c, s = np.cos(yaw), np.sin(yaw)
        R = np.array([[c, -s], [s, c]])
        v_cmd_h = R.T @ v_cmd_world[:2]
        xi = p_com[:2] + v_com[:2] / w
        for i in range(n_feet):
            st = 1 - i
            if contact[i] or not contact[st]:
                continue
            side = 1.0 if self._p_foot_base[i, 1] > self._p_foot_base[st, 1] else -1.0
            d = 0.5 * abs(self._p_foot_base[i, 1] - self._p_foot_base[st, 1])
            u_st = p_contact_now[self._idx == st].mean(axis=0)[:2]
            t_i = float(min(t_td[i], T)) + t_switch
            xi_td = u_st + (xi - u_st) * np.exp(w * t_i)
            c, s = np.cos(yaw + yaw_rate * t_i), np.sin(yaw + yaw_rate * t_i)
            R = np.array([[c, -s], [s, c]])
            b = dcm_step_offset(v_cmd_h, side, d, T, w, cfg.min_trailing_step_width)  # widths per side
            rel = R.T @ (xi_td - u_st) - b  # step from the stance foot, heading frame
            if self._recovering:
                r_nom = periodic_step(v_cmd_h, side, d, T, cfg.min_trailing_step_width)
                out[i, :2] = u_st + R @ self._recovery_step(xi - u_st, R, b, r_nom, side, w, t_i, t_switch)
                continue
            rel[0] = np.clip(rel[0], -cfg.max_step_length, cfg.max_step_length)
            rel[1] = side * np.clip(side * rel[1], cfg.min_step_width, cfg.max_step_width)
            out[i, :2] = u_st + R @ rel
        return out

    def _update_recovery_gate(self, p_com: np.ndarray, v_com: np.ndarray, v_cmd_world: np.ndarray) -> None:
        """Switch ``config.push_recovery`` on (for ``hold_s`` from now) while the DCM error is large.

        The DCM error is the DCM's distance from the one the commanded motion has at the same CoM position,
        ``|v_com - v_cmd| / w`` [m] (horizontal, w = sqrt(g / h)): unlike the capture-point step's distance
        from the nominal step (0.12-0.37 m in the G1's steady walks, 0.35-0.42 m after a 150 N push), it stays
        small through a walk's own sway and start-up (G1, 10 s, true state, seed 1, the issue-15 acceptance
        cases without a push or sensor noise: ``|v_com - v_cmd|`` <= 0.37 m/s; 150 N x 0.2 s pushes: 0.5 m/s
        within 0.12-0.17 s of their start)."""
        rec = self.config.push_recovery
        h = max(float(p_com[2]) - self._z_foothold, 0.1)
        error = math.hypot(float(v_com[0] - v_cmd_world[0]), float(v_com[1] - v_cmd_world[1])) / math.sqrt(
            self.srb.gravity / h
        )
        self.dcm_error_max = max(self.dcm_error_max, error)
        if error >= rec.min_dcm_error:
            if not (self._recovering or self._recovery_ticks):
                self.push_recoveries += 1
            self._recovery_ticks = max(1, round(rec.hold_s / self.control_dt))

    def _recovery_step(self, xi_rel_world, R, b, r_nom, side, w, t_td, t_switch) -> np.ndarray:
        """(2,) step [m, heading frame ``R``] from the stance foot while ``config.push_recovery`` is on: location
        and time from the DCM error (:func:`mpc.dcm_step_adjustment`) within the recovery's step bounds;
        the gait clock's rate follows the chosen touchdown time (``t_td`` [s], the nominal time to the
        pivot switch: touchdown plus ``t_switch``)."""
        cfg, rec = self.config, self.config.push_recovery
        length = cfg.max_step_length if rec.max_step_length is None else rec.max_step_length
        w_max = cfg.max_step_width if rec.max_step_width is None else rec.max_step_width
        w_min = cfg.min_step_width if rec.min_step_width is None else rec.min_step_width
        lower_y, upper_y = (w_min, w_max) if side > 0 else (-w_max, -w_min)
        t_left = t_td - t_switch  # to the scheduled touchdown
        # The earliest touchdown the clock can reach: min_swing_time_left from now, at most max_clock_rate x.
        t_min = max(min(t_left, rec.min_swing_time_left), t_left / rec.max_clock_rate)
        rel, t = dcm_step_adjustment(
            R.T @ xi_rel_world,
            b,
            r_nom,
            np.array([-length, lower_y]),
            np.array([length, upper_y]),
            w,
            t_td,
            t_min + t_switch,
            rec.step_gain,
        )
        t_new = t - t_switch
        if t_left > 1e-6 and t_new < t_left:
            self._clock_rate = min(t_left / max(t_new, 1e-6), rec.max_clock_rate)
        return rel

    def _gains(self, contact: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joint PD gains (nj,) each for the contact flags (nfeet,): cached per contact state (a few
        recur every step), returned as copies (the command owns its arrays)."""
        key = contact.tobytes()
        hit = self._gain_cache.get(key)
        if hit is None:
            hit = self._gain_cache[key] = self._gains_uncached(contact)
        return hit[0].copy(), hit[1].copy()

    def _gains_uncached(self, contact: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        robot, cfg = self.robot, self.config
        kp, kd = robot.kp_default.copy(), robot.kd_default.copy()
        legs = self._is_leg
        foot = self._leg_joint_foot
        in_stance = np.zeros(robot.nj, dtype=bool)
        in_stance[legs] = contact[foot[legs]]
        for mask, p, d in (
            (legs & in_stance, cfg.kp_stance, cfg.kd_stance),
            (legs & ~in_stance, cfg.kp_swing, cfg.kd_swing),
        ):
            if p is not None:
                kp[mask] = p
            if d is not None:
                kd[mask] = d
        return kp, kd

    def _fallback(self, state: RobotState) -> JointCommand:
        """Damped stand, the command for a state that cannot be used (NaN/inf anywhere).

        PD to the nominal joint pose with the robot's default gains (kp_default, twice kd_default for
        damping) and, as feed-forward, the static gravity-compensation torques of the nominal pose
        clipped to the torque limits. It reads nothing from ``state``, so it is finite whatever the
        state holds; the harness' actuator law clips the PD torques to the limits as for any command.
        """
        robot = self.robot
        tau, _ = gravity_compensation(robot, robot.q_nominal, self._data)
        tau_max = robot.limits.tau_max
        tau = np.clip(tau, -tau_max, tau_max)
        return JointCommand(robot.q_joints_nominal, np.zeros(robot.nj), tau, robot.kp_default, 2.0 * robot.kd_default)


#: (3,) read-only zeros: the reference's feed-forward base accelerations (no per-step allocation).
_ZERO3 = np.zeros(3)
_ZERO3.setflags(write=False)

#: Every RobotState field the controller reads (foot_contact is a bool array).
_STATE_FIELDS = (
    "p_base_world",
    "quat_base_wxyz",
    "R_world_base",
    "v_base_world",
    "w_base_world",
    "v_base_body",
    "w_base_body",
    "q_joints",
    "qd_joints",
    "command",
)


def _check_state(state: RobotState, t: float) -> str:
    """Empty when ``state`` and ``t`` [s] are usable, else the offending fields.

    Every field the controller reads must be finite (one sum per array: NaN/inf anywhere, or overflow,
    makes it non-finite), and the base quaternion must be a rotation (norm within 0.1 of 1).
    """
    arrays = [np.asarray(getattr(state, name), dtype=float) for name in _STATE_FIELDS]
    # Fast path, one sum in all (this runs every control step); the names only when something is off.
    if math.isfinite(t) and math.isfinite(np.concatenate([a.ravel() for a in arrays]).sum()):
        bad = []
    else:
        bad = [name for name, a in zip(_STATE_FIELDS, arrays, strict=True) if not math.isfinite(a.sum())]
    if not math.isfinite(t):
        bad.append("t")
    if "quat_base_wxyz" not in bad and abs(float(np.linalg.norm(state.quat_base_wxyz)) - 1.0) > 0.1:
        bad.append("quat_base_wxyz (not a unit quaternion)")
    return ", ".join(bad)


class _GaitMode(NamedTuple):
    """The parts of :class:`ClassicalController` that change with the gait."""

    config: ClassicalConfig
    gait: Gait
    scheduler: GaitScheduler
    mpc: ConvexMPC
    p_foot_base: np.ndarray  # (n_feet, 3) nominal stance points [m, base frame], stance width applied


def _check_gait_schedule(schedule: Sequence[tuple[float, str]], n_feet: int) -> tuple[tuple[float, str], ...]:
    """``((t_s, gait), ...)`` validated: times finite, >= 0 and increasing; gaits registered."""
    out = tuple((float(t), str(g)) for t, g in schedule)
    for i, (t, g) in enumerate(out):
        if not (math.isfinite(t) and t >= 0.0) or (i and t <= out[i - 1][0]):
            raise ValueError(f"gait schedule times must be finite, >= 0 and increasing, got {[x[0] for x in out]}")
        get_gait(g, n_feet)
    return out


def _joints_supporting(robot: Robot, link: str) -> list[int]:
    """Joint indices (joint order) on the kinematic chain from the base to ``link``."""
    model = robot.model
    j = model.frames[model.getFrameId(link)].parentJoint
    out = []
    while j > 1:
        out.append(j - 2)
        j = model.parents[j]
    return out
