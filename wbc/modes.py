"""Operating modes: damping -> stand up -> stand -> locomotion -> (stop ->) sit down -> damping (or hold).

What every legged robot's own stack has (unitree_guide's finite-state machine): a run starts with the
robot lying (or crouched), its joints damped; it stands up along a joint-space trajectory, holds the
stand briefly, hands over to a locomotion controller (any :class:`robots.sim.Controller`: classical,
hybrid, pure_rl), and may sit down again at a given time.

Joint-space transitions are planned with ruckig (:func:`plan_joint_trajectory`): time-optimal under
velocity, acceleration and jerk limits, every joint synchronised to finish together, rest to rest. The
limits, the poses and the transition gains are robot data: the ``modes`` part of the robot's profile
(:mod:`robots.profiles`), read into :class:`ModesConfig`. This module imports no torch.

Modes and the joint command each sends (``q`` measured, all vectors (nj,) in joint order):

* ``damping``: ``kp = 0``, ``kd = damping_kd``, no feed-forward (the legs yield slowly to gravity);
* ``stand_up`` / ``sit_down``: PD (``kp``, ``kd``) on the ruckig trajectory ``q_ref(t), qd_ref(t)``, plus
  gravity feed-forward (:func:`wbc.stand.gravity_compensation`): from or to a floor pose, the standing
  pose's static torques scaled by how far the trajectory has gone toward standing (0 lying, 1 standing),
  so the body is not pushed off the floor before the feet carry it; otherwise (a crouch, on its feet)
  the static torques at the reference pose;
* ``stand``: :class:`wbc.stand.StandController` (PD + gravity compensation) for ``settle_s``;
* ``locomotion``: the wrapped controller, reset on entry;
* ``stop``: the wrapped controller on a zero command (the gated command is zero from here on) until every
  foot has stood on the floor for ``stop_settle_s`` (``state.foot_contact``), at most ``stop_timeout_s``:
  a walk ends its step in double support before the joint-space sit-down starts (a robot whose profile
  sets ``stop_settle_s`` > 0; a biped switched from mid-step to a crouch falls);
* ``hold``: the stand controller holding the sit pose (a robot that cannot be damped in it: a crouched
  humanoid).

Fall detection: the harness skips the fall test while :attr:`ModeController.upright` is False (moving
from or to, or resting in, a pose listed in ``floor_poses``: a lying Go2's base is below its fall
height by design).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
from ruckig import InputParameter, Result, Ruckig, Trajectory

from robots import JointCommand, Robot
from robots.dataclass_io import from_dict
from robots.poses import configuration_on_floor
from robots.profiles import get_profile
from robots.sim import CommandSchedule, RobotState
from wbc.stand import StandController, gravity_compensation

__all__ = [
    "JointTrajectory",
    "Mode",
    "ModeController",
    "ModesConfig",
    "plan_joint_trajectory",
]


class Mode(StrEnum):
    """Operating modes (values are the names written to result files)."""

    DAMPING = "damping"
    STAND_UP = "stand_up"
    STAND = "stand"
    LOCOMOTION = "locomotion"
    STOP = "stop"
    SIT_DOWN = "sit_down"
    HOLD = "hold"


@dataclass(frozen=True)
class ModesConfig:
    """The operating-mode data of one robot (the profile's ``modes``).

    Attributes:
        poses: pose name -> {joint name: angle [rad]} (missing joints: the nominal pose's angle).
        floor_poses: poses in which the base rests on the floor (fall detection off around them).
        sit_pose: the pose ``sit_down`` goes to (``None``: the robot cannot sit down).
        after_sit: ``damping`` (the pose rests on the floor) or ``hold`` (PD-held, e.g. a crouch).
        max_velocity, max_acceleration, max_jerk: ruckig limits for every joint [rad/s], [rad/s^2],
            [rad/s^3]; the velocity limit is also capped by each joint's URDF limit.
        kp, kd: PD gains of the transitions [N m/rad], [N m s/rad]; ``None``: the robot's defaults.
        damping_kd: joint damping of the ``damping`` mode [N m s/rad].
        damping_s: time damped at the start of a run from a pose, before standing up [s].
        settle_s: time in ``stand`` between standing up and locomotion [s].
        stop_settle_s: before sitting down, the locomotion controller runs on a zero command until
            every foot has touched the floor for this long [s] (the ``stop`` mode); 0: it sits down at once.
        stop_min_s: the ``stop`` mode lasts at least this long [s].
        stop_max_speed: the ``stop`` mode also waits for the base's speed ``|v_base_world|`` to fall below
            this [m/s] (the body at rest over the feet before the crouch moves it).
        stop_timeout_s: the ``stop`` mode ends after this long [s] even if a foot is still up.
        stop_ramp_s: the ``stop`` mode first ramps the command linearly from its value to zero over this
            long [s] (0: zero at once): a walk that slows down step by step ends with its feet side by side
            instead of one step ahead of the other.
    """

    poses: dict[str, dict[str, float]] = field(default_factory=dict)
    floor_poses: tuple[str, ...] = ()
    sit_pose: str | None = None
    after_sit: str = "damping"
    max_velocity: float = 1.0
    max_acceleration: float = 5.0
    max_jerk: float = 50.0
    kp: float | None = None
    kd: float | None = None
    damping_kd: float = 1.0
    damping_s: float = 0.5
    settle_s: float = 0.5
    stop_settle_s: float = 0.0
    stop_min_s: float = 0.0
    stop_max_speed: float = math.inf
    stop_timeout_s: float = 3.0
    stop_ramp_s: float = 0.0

    def __post_init__(self) -> None:
        if not self.stop_max_speed > 0.0:  # inf: no speed condition
            raise ValueError(f"modes.stop_max_speed must be > 0, got {self.stop_max_speed!r}")
        for name in ("max_velocity", "max_acceleration", "max_jerk", "damping_kd"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"modes.{name} must be a positive finite number, got {value!r}")
        for name in ("damping_s", "settle_s", "stop_settle_s", "stop_min_s", "stop_timeout_s", "stop_ramp_s"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0.0):
                raise ValueError(f"modes.{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("kp", "kd"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"modes.{name} must be >= 0, got {value!r}")
        if self.after_sit not in ("damping", "hold"):
            raise ValueError(f"modes.after_sit must be 'damping' or 'hold', got {self.after_sit!r}")
        unknown = [p for p in (*self.floor_poses, self.sit_pose) if p is not None and p not in self.poses]
        if unknown:
            raise ValueError(f"modes: unknown poses {unknown}; poses: {', '.join(sorted(self.poses)) or 'none'}")

    @classmethod
    def for_robot(cls, name: str, **overrides: object) -> ModesConfig:
        """The ``modes`` part of a robot's profile (keys checked), fields overridden by keyword."""
        data = {**get_profile(name).modes, **overrides}
        return from_dict(cls, data, where=f"robot profile {name!r} modes")


# ---------------------------------------------------------------------------------------------- ruckig
@dataclass(frozen=True)
class JointTrajectory:
    """A rest-to-rest joint-space trajectory planned by ruckig.

    Attributes:
        q_start, q_goal: (n,) end points [rad]. duration_s: its length [s].
        max_velocity, max_acceleration, max_jerk: (n,) the limits it was planned under.
    """

    q_start: np.ndarray
    q_goal: np.ndarray
    duration_s: float
    max_velocity: np.ndarray
    max_acceleration: np.ndarray
    max_jerk: np.ndarray
    _trajectory: Trajectory = field(repr=False, compare=False)

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position [rad], velocity [rad/s] and acceleration [rad/s^2], each (n,), at ``t`` [s] from the
        start (clamped to ``[0, duration_s]``: the end points before and after)."""
        tc = min(max(float(t), 0.0), self.duration_s)
        q, qd, qdd = self._trajectory.at_time(tc)
        return np.asarray(q), np.asarray(qd), np.asarray(qdd)


def plan_joint_trajectory(
    q_start: np.ndarray,
    q_goal: np.ndarray,
    max_velocity: float | np.ndarray,
    max_acceleration: float | np.ndarray,
    max_jerk: float | np.ndarray,
) -> JointTrajectory:
    """Time-optimal rest-to-rest trajectory from ``q_start`` to ``q_goal`` (n,) [rad] under per-joint
    (scalar or (n,)) velocity, acceleration and jerk limits; all joints finish together (ruckig's time
    synchronisation).

    Raises:
        ValueError: non-finite end points, non-positive limits, or ruckig cannot plan it.
    """
    q0 = np.asarray(q_start, dtype=float).reshape(-1)
    q1 = np.asarray(q_goal, dtype=float).reshape(-1)
    n = q0.size
    if q1.shape != (n,) or not (np.isfinite(q0).all() and np.isfinite(q1).all()):
        raise ValueError(f"trajectory end points must be finite and of the same size, got {q0.shape}, {q1.shape}")
    limits = [
        np.broadcast_to(np.asarray(x, dtype=float), (n,)).copy() for x in (max_velocity, max_acceleration, max_jerk)
    ]
    if not all(np.isfinite(x).all() and (x > 0.0).all() for x in limits):
        raise ValueError("trajectory velocity, acceleration and jerk limits must be positive and finite")
    inp = InputParameter(n)
    inp.current_position = q0.tolist()
    inp.current_velocity = [0.0] * n
    inp.current_acceleration = [0.0] * n
    inp.target_position = q1.tolist()
    inp.target_velocity = [0.0] * n
    inp.target_acceleration = [0.0] * n
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = (x.tolist() for x in limits)
    trajectory = Trajectory(n)
    result = Ruckig(n).calculate(inp, trajectory)
    if result not in (Result.Working, Result.Finished):
        raise ValueError(f"ruckig could not plan the joint trajectory ({result})")
    return JointTrajectory(q0, q1, float(trajectory.duration), *limits, trajectory)


# ---------------------------------------------------------------------------------------------- modes
class ModeController:
    """The operating-mode state machine around a locomotion controller (a :class:`robots.sim.Controller`).

    Args:
        robot: the robot. locomotion: the controller of the ``locomotion`` mode.
        config: the robot's :class:`ModesConfig` (default: its profile's).
        start: the pose the run starts in (a ``config.poses`` name: damping, stand up, stand, locomotion);
            ``None``: it starts standing, in locomotion.
        sit_down_at_s: simulated time [s] at which locomotion ends and the robot sits down
            (``config.sit_pose``); ``None``: never.

    Attributes:
        mode: the current :class:`Mode`. timeline: ``[(mode, t_start [s]), ...]`` so far.
        q_start: (nq,) the initial configuration (the start pose on the floor, or the nominal stand).
        locomotion_start_s, locomotion_end_s: when locomotion began / ended (``None``: not yet).
    """

    def __init__(
        self,
        robot: Robot,
        locomotion: object,
        config: ModesConfig | None = None,
        start: str | None = None,
        sit_down_at_s: float | None = None,
    ) -> None:
        self.robot = robot
        self.locomotion = locomotion
        self.config = config or ModesConfig.for_robot(robot.config.name)
        cfg = self.config
        if start is not None and start not in cfg.poses:
            names = ", ".join(sorted(cfg.poses)) or "none"
            raise ValueError(f"{robot.config.name} has no start pose {start!r}; its poses: {names}")
        if sit_down_at_s is not None:
            if cfg.sit_pose is None:
                raise ValueError(f"{robot.config.name} has no sit pose (profile modes.sit_pose)")
            if not (math.isfinite(sit_down_at_s) and sit_down_at_s >= 0.0):
                raise ValueError(f"sit-down time must be >= 0, got {sit_down_at_s}")
        self.start = start
        self.sit_down_at_s = sit_down_at_s
        self.name = getattr(locomotion, "name", type(locomotion).__name__)
        self.control_dt = float(locomotion.control_dt)
        self.stand = StandController(robot, control_dt=self.control_dt)
        self._data = robot.model.createData()
        self.kp = np.full(robot.nj, cfg.kp) if cfg.kp is not None else robot.kp_default.copy()
        self.kd = np.full(robot.nj, cfg.kd) if cfg.kd is not None else robot.kd_default.copy()
        #: (nj,) ruckig velocity limit: the configured one, capped by each joint's URDF limit.
        self.max_velocity = np.minimum(cfg.max_velocity, robot.limits.qd_max)
        self.q_start = robot.q_nominal.copy() if start is None else configuration_on_floor(robot, self.pose(start))
        self._tau_stand = gravity_compensation(robot, robot.q_nominal, self._data)[0]
        self.mode = Mode.LOCOMOTION
        self.timeline: list[tuple[Mode, float]] = []
        self.trajectory: JointTrajectory | None = None
        self._t_mode = 0.0
        self.locomotion_start_s: float | None = None
        self.locomotion_end_s: float | None = None
        self._all_down_since = math.inf  # the stop mode: since when every foot has been down [s]

    # ------------------------------------------------------------------ data
    def pose(self, name: str) -> np.ndarray:
        """(nj,) joint angles of a named pose (joints it omits: nominal), checked against the joint limits."""
        values = self.config.poses[name]
        q = self.robot.q_joints_nominal
        given = self.robot.joint_vector(values)
        mask = np.array([j in values for j in self.robot.joint_names])
        q[mask] = given[mask]
        lim = self.robot.limits
        if np.any(q < lim.q_min) or np.any(q > lim.q_max):
            bad = [j for j, x, lo, hi in zip(self.robot.joint_names, q, lim.q_min, lim.q_max) if not lo <= x <= hi]
            raise ValueError(f"{self.robot.config.name} pose {name!r} is beyond the joint limits of {bad}")
        return q

    def plan(self, q_from: np.ndarray, q_to: np.ndarray) -> JointTrajectory:
        """The ruckig transition between two joint vectors (nj,) under this robot's limits."""
        cfg = self.config
        return plan_joint_trajectory(q_from, q_to, self.max_velocity, cfg.max_acceleration, cfg.max_jerk)

    @property
    def upright(self) -> bool:
        """Whether the robot is meant to be upright now (the harness's fall test applies)."""
        floor = set(self.config.floor_poses)
        if self.mode in (Mode.DAMPING, Mode.STAND_UP):
            return self.start not in floor if self.start is not None else self.config.sit_pose not in floor
        if self.mode == Mode.SIT_DOWN:
            return self.config.sit_pose not in floor
        return True

    def gate(self, command: CommandSchedule) -> CommandSchedule:
        """``command`` during locomotion, zero before it starts and after it ends (what the harness logs and
        the controllers read); in the ``stop`` mode, ramped down to zero over ``config.stop_ramp_s``."""
        zero = np.zeros(3)
        ramp = self.config.stop_ramp_s

        def gated(t: float) -> np.ndarray:
            t0, t1 = self.locomotion_start_s, self.locomotion_end_s
            if t0 is None or t < t0 - 1e-9:
                return zero
            if t1 is not None and t >= t1 - 1e-9:
                if ramp > 0.0 and t < t1 + ramp:
                    return (1.0 - (t - t1) / ramp) * np.asarray(command(t1), dtype=float)
                return zero
            return command(t)

        return gated

    # ------------------------------------------------------------------ controller protocol
    def reset(self, state: RobotState) -> None:
        self.timeline = []
        self.locomotion_start_s = self.locomotion_end_s = None
        self.trajectory = None
        if self.start is None:
            self._enter(Mode.LOCOMOTION, state)
        else:
            self._enter(Mode.DAMPING, state)

    def _enter(self, mode: Mode, state: RobotState) -> None:
        t = float(state.t)
        self.mode, self._t_mode = mode, t
        self.timeline.append((mode, t))
        if mode == Mode.STAND_UP:
            self.trajectory = self.plan(state.q_joints, self.robot.q_joints_nominal)
        elif mode == Mode.SIT_DOWN:
            self.trajectory = self.plan(state.q_joints, self.pose(self.config.sit_pose))
        elif mode == Mode.STAND:
            self.stand.reset(state)
        elif mode == Mode.HOLD:
            self.stand.reset(state)
            self.stand.q_target = self.pose(self.config.sit_pose)
        elif mode == Mode.LOCOMOTION:
            self.locomotion_start_s = t
            # What the locomotion controller reads from its first call: the (gated) command now applies.
            self.locomotion.reset(state)
        elif mode == Mode.STOP:
            self._all_down_since = math.inf
        if mode in (Mode.STOP, Mode.SIT_DOWN) and self.locomotion_start_s is not None and self.locomotion_end_s is None:
            self.locomotion_end_s = t  # the gated command is zero from here on

    def _stopped(self, state: RobotState, elapsed: float) -> bool:
        """Whether the ``stop`` mode is over at ``state.t``: every foot down for ``stop_settle_s``, the base
        slower than ``stop_max_speed``, the command ramp over and ``stop_min_s`` spent in it; or
        ``stop_timeout_s`` reached."""
        cfg, t = self.config, float(state.t)
        if elapsed >= cfg.stop_timeout_s - 1e-9:
            return True
        if not np.all(state.foot_contact):
            self._all_down_since = math.inf
        elif self._all_down_since == math.inf:
            self._all_down_since = t
        settled = t - self._all_down_since >= cfg.stop_settle_s - 1e-9
        at_rest = float(np.linalg.norm(state.v_base_world)) < cfg.stop_max_speed
        return settled and at_rest and elapsed >= max(cfg.stop_min_s, cfg.stop_ramp_s) - 1e-9

    def _next(self, state: RobotState) -> None:
        """Mode changes due at ``state.t`` (several in one call when a phase has zero length)."""
        cfg = self.config
        for _ in range(len(Mode)):
            t, elapsed = float(state.t), float(state.t) - self._t_mode
            sit_due = self.sit_down_at_s is not None and t >= self.sit_down_at_s - 1e-9
            if self.mode == Mode.DAMPING and self.locomotion_end_s is None and elapsed >= cfg.damping_s - 1e-9:
                self._enter(Mode.STAND_UP, state)
            elif self.mode == Mode.STAND_UP and elapsed >= self.trajectory.duration_s:
                self._enter(Mode.STAND, state)
            elif self.mode == Mode.STAND and elapsed >= cfg.settle_s - 1e-9:
                self._enter(Mode.SIT_DOWN if sit_due else Mode.LOCOMOTION, state)
            elif self.mode == Mode.LOCOMOTION and sit_due:
                self._enter(Mode.STOP if cfg.stop_settle_s > 0.0 else Mode.SIT_DOWN, state)
            elif self.mode == Mode.STOP and self._stopped(state, elapsed):
                self._enter(Mode.SIT_DOWN, state)
            elif self.mode == Mode.SIT_DOWN and elapsed >= self.trajectory.duration_s:
                self._enter(Mode.DAMPING if cfg.after_sit == "damping" else Mode.HOLD, state)
            else:
                return

    def compute(self, state: RobotState, t: float) -> JointCommand:
        self._next(state)
        nj = self.robot.nj
        if self.mode in (Mode.LOCOMOTION, Mode.STOP):
            return self.locomotion.compute(state, t)
        if self.mode in (Mode.STAND, Mode.HOLD):
            return self.stand.compute(state, t)
        if self.mode == Mode.DAMPING:
            q = np.asarray(state.q_joints, dtype=float)
            return JointCommand(q.copy(), np.zeros(nj), np.zeros(nj), np.zeros(nj), np.full(nj, self.config.damping_kd))
        traj = self.trajectory
        q_ref, qd_ref, _ = traj.at(float(state.t) - self._t_mode)
        if self.upright:
            # On its feet (a crouch): the static gravity torques at the reference pose, as the stand does.
            q = state.q_pin()
            q[7:] = q_ref
            tau_ff = gravity_compensation(self.robot, q, self._data)[0]
        else:
            # From or to the floor: the standing gravity torques scaled by the progress toward standing
            # (0 at the floor pose, 1 standing), so the body is not pushed off before the feet carry it.
            span = self.robot.q_joints_nominal - (traj.q_start if self.mode == Mode.STAND_UP else traj.q_goal)
            far = float(np.max(np.abs(span)))
            share = 1.0 - float(np.max(np.abs(self.robot.q_joints_nominal - q_ref))) / far if far > 1e-9 else 1.0
            tau_ff = np.clip(share, 0.0, 1.0) * self._tau_stand
        tau_ff = np.clip(tau_ff, -self.robot.limits.tau_max, self.robot.limits.tau_max)
        return JointCommand(q_ref, qd_ref, tau_ff, self.kp.copy(), self.kd.copy())

    def info(self) -> dict:
        """The locomotion controller's counters and the mode reached."""
        info = dict(self.locomotion.info()) if hasattr(self.locomotion, "info") else {}
        info["mode"] = self.mode.value
        return info

    def summary(self) -> dict:
        """The mode timeline (for result files): start pose, ``[{mode, start_s}]``, locomotion window."""
        return {
            "start": self.start,
            "sit_down_at_s": self.sit_down_at_s,
            "timeline": [{"mode": m.value, "start_s": round(t, 6)} for m, t in self.timeline],
            "locomotion_start_s": self.locomotion_start_s,
            "locomotion_end_s": self.locomotion_end_s,
            "limits": {
                "max_velocity_rad_s": float(self.max_velocity.max()),
                "max_acceleration_rad_s2": self.config.max_acceleration,
                "max_jerk_rad_s3": self.config.max_jerk,
            },
        }
