"""Simulation harness: one MuJoCo scene, one controller, perturbations, a run log.

The harness owns the physics (MjData) and applies the shared actuator law at physics rate; a
controller is called at its own rate (``controller.control_dt``) and returns a :class:`JointCommand`.
"""

from __future__ import annotations

import copy
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import mujoco
import numpy as np

from robots.actuator import JointCommand, apply_actuator_law
from robots.dataclass_io import to_dict
from robots.model import Robot, quat_wxyz_to_xyzw

__all__ = [
    "CommandSchedule",
    "Controller",
    "Perturbations",
    "Push",
    "RobotState",
    "RunLog",
    "Simulator",
    "add_observation_noise",
    "base_yaw",
    "constant_command",
    "contact_point_of_geom",
    "observe_state",
]


@dataclass(frozen=True)
class Push:
    """A constant force on the base over ``[start_s, start_s + duration_s)``.

    ``force`` is (3,) [N] in the heading (yaw-aligned base) frame: x forward, y left, z up.
    """

    start_s: float
    duration_s: float
    force: tuple[float, float, float]

    def __post_init__(self) -> None:
        if self.duration_s < 0.0:
            raise ValueError(f"push duration must be >= 0, got {self.duration_s}")

    @property
    def impulse(self) -> float:
        """Magnitude of the impulse [N s]."""
        return float(np.linalg.norm(self.force) * self.duration_s)


@dataclass(frozen=True)
class Perturbations:
    """Everything that makes a run harder than nominal; the defaults change nothing.

    Attributes:
        pushes: forces on the base during the run.
        payload_kg: mass added to the base body [kg] (negative removes mass).
        payload_com_body: (3,) where the payload sits in the base frame [m].
        friction_scale: multiplies the floor and foot friction.
        latency_s: delay between a controller's command and the actuators [s] (rounded to steps).
        obs_noise: scale of the noise on what the controller observes (1 = the default levels of
            :data:`OBS_NOISE_STD`).
        motor_strength: multiplies every actuator torque before clipping.
        kp_scale, kd_scale: multiply the commanded PD gains (actuator-gain error).
    """

    pushes: tuple[Push, ...] = ()
    payload_kg: float = 0.0
    payload_com_body: tuple[float, float, float] = (0.0, 0.0, 0.0)
    friction_scale: float = 1.0
    latency_s: float = 0.0
    obs_noise: float = 0.0
    motor_strength: float = 1.0
    kp_scale: float = 1.0
    kd_scale: float = 1.0

    def __post_init__(self) -> None:
        if self.friction_scale <= 0.0:
            raise ValueError(f"friction scale must be positive, got {self.friction_scale}")
        if self.latency_s < 0.0 or self.obs_noise < 0.0:
            raise ValueError("latency and observation noise must be >= 0")
        if self.motor_strength <= 0.0 or self.kp_scale < 0.0 or self.kd_scale < 0.0:
            raise ValueError("motor strength must be > 0 and gain scales >= 0")

    def to_dict(self) -> dict:
        """Plain-JSON form (every field, pushes as ``{start_s, duration_s, force}``)."""
        return to_dict(self)


#: Standard deviation of observation noise at ``obs_noise = 1`` (unitree_rl_gym's levels).
OBS_NOISE_STD = {"q_joints": 0.01, "qd_joints": 1.5, "w_base_body": 0.2, "gravity_body": 0.05, "v_base_body": 0.1}

CommandSchedule = Callable[[float], np.ndarray]


def constant_command(vx: float = 0.0, vy: float = 0.0, yaw_rate: float = 0.0) -> CommandSchedule:
    """A schedule that always returns ``(vx [m/s], vy [m/s], yaw_rate [rad/s])`` in the heading frame."""
    cmd = np.array([vx, vy, yaw_rate], dtype=float)
    return lambda t: cmd


@dataclass
class RobotState:
    """What a controller sees, at time ``t`` [s]. Joint arrays in joint (Pinocchio) order.

    Attributes:
        p_base_world: (3,) base origin [m]. quat_base_wxyz: (4,) base orientation (world_R_base).
        R_world_base: (3, 3) rotation base -> world. v_base_world / w_base_world: (3,) [m/s], [rad/s].
        v_base_body / w_base_body: (3,) the same in the base frame. gravity_body: (3,) unit gravity
            direction in the base frame (projected gravity). q_joints / qd_joints: (nj,).
        foot_contact: (n_feet,) bool, a foot touching the floor. point_contact: (nc,) bool per contact
            point. f_contact_world: (nc, 3) floor force on each contact point [N].
        command: (3,) commanded (vx, vy, yaw_rate) in the heading frame.
    """

    t: float
    p_base_world: np.ndarray
    quat_base_wxyz: np.ndarray
    R_world_base: np.ndarray
    v_base_world: np.ndarray
    w_base_world: np.ndarray
    v_base_body: np.ndarray
    w_base_body: np.ndarray
    gravity_body: np.ndarray
    q_joints: np.ndarray
    qd_joints: np.ndarray
    foot_contact: np.ndarray
    point_contact: np.ndarray
    f_contact_world: np.ndarray
    command: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def q_pin(self) -> np.ndarray:
        """(nq,) Pinocchio configuration."""
        return np.concatenate([self.p_base_world, quat_wxyz_to_xyzw(self.quat_base_wxyz), self.q_joints])

    def v_pin(self) -> np.ndarray:
        """(nv,) Pinocchio velocity (base twist in the base frame)."""
        return np.concatenate([self.v_base_body, self.w_base_body, self.qd_joints])

    @property
    def yaw(self) -> float:
        R = self.R_world_base
        return float(np.arctan2(R[1, 0], R[0, 0]))

    @property
    def tilt(self) -> float:
        """Angle between the base z axis and the world z axis [rad]."""
        return float(np.arccos(np.clip(self.R_world_base[2, 2], -1.0, 1.0)))

    def is_finite(self) -> bool:
        return all(
            np.all(np.isfinite(x))
            for x in (
                self.p_base_world,
                self.quat_base_wxyz,
                self.v_base_world,
                self.w_base_body,
                self.q_joints,
                self.qd_joints,
            )
        )


def add_observation_noise(state: RobotState, level: float, rng: np.random.Generator) -> RobotState:
    """Gaussian noise of ``level * OBS_NOISE_STD`` on what a controller observes (in place; returned).

    Joint positions and velocities, base angular and linear velocity (body frame; the world-frame
    copies follow) and projected gravity get noise; the base pose does not.
    """
    if level <= 0.0:
        return state
    n = rng.normal
    state.q_joints = state.q_joints + n(0.0, level * OBS_NOISE_STD["q_joints"], state.q_joints.shape)
    state.qd_joints = state.qd_joints + n(0.0, level * OBS_NOISE_STD["qd_joints"], state.qd_joints.shape)
    state.w_base_body = state.w_base_body + n(0.0, level * OBS_NOISE_STD["w_base_body"], 3)
    state.v_base_body = state.v_base_body + n(0.0, level * OBS_NOISE_STD["v_base_body"], 3)
    state.gravity_body = state.gravity_body + n(0.0, level * OBS_NOISE_STD["gravity_body"], 3)
    state.w_base_world = state.R_world_base @ state.w_base_body
    state.v_base_world = state.R_world_base @ state.v_base_body
    return state


@runtime_checkable
class Controller(Protocol):
    """What the harness drives. ``compute`` is called every ``control_dt`` seconds."""

    name: str
    control_dt: float

    def reset(self, state: RobotState) -> None: ...

    def compute(self, state: RobotState, t: float) -> JointCommand: ...

    def info(self) -> dict: ...


def contact_point_of_geom(robot: Robot) -> dict[int, int]:
    """MuJoCo geom id of each contact sphere -> contact point index."""
    return {int(g): i for i, g in enumerate(robot.mj_contact_geom)}


def observe_state(
    robot: Robot,
    model: mujoco.MjModel,
    data: mujoco.MjData,
    command: np.ndarray,
    geom_to_point: dict[int, int] | None = None,
) -> RobotState:
    """True :class:`RobotState` of ``data`` (what :meth:`Simulator.observe` returns, for any MjData).

    ``geom_to_point`` is :func:`contact_point_of_geom` (computed if not given; pass it when calling often).
    """
    qpos, qvel = data.qpos, data.qvel
    quat = qpos[_BASE_QUAT].copy()
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, quat)
    R = R.reshape(3, 3)
    v_world = qvel[_BASE_LIN].copy()
    w_body = qvel[_BASE_ANG].copy()
    nc = len(robot.contact_names)
    point_contact = np.zeros(nc, dtype=bool)
    f_world = np.zeros((nc, 3))
    wrench = np.zeros(6)
    geom_to_point = contact_point_of_geom(robot) if geom_to_point is None else geom_to_point
    floor = robot.mj_floor_geom
    for i in range(data.ncon):
        con = data.contact[i]
        g1, g2 = int(con.geom1), int(con.geom2)
        if g1 == floor and g2 in geom_to_point:
            k, sign = geom_to_point[g2], 1.0
        elif g2 == floor and g1 in geom_to_point:
            k, sign = geom_to_point[g1], -1.0
        else:
            continue
        mujoco.mj_contactForce(model, data, i, wrench)
        f_world[k] += sign * con.frame.reshape(3, 3).T @ wrench[:3]
        point_contact[k] = True
    foot_contact = np.zeros(len(robot.config.feet), dtype=bool)
    np.logical_or.at(foot_contact, robot.contact_foot_index, point_contact)
    return RobotState(
        t=float(data.time),
        p_base_world=qpos[_BASE_POS].copy(),
        quat_base_wxyz=quat,
        R_world_base=R,
        v_base_world=v_world,
        w_base_world=R @ w_body,
        v_base_body=R.T @ v_world,
        w_base_body=w_body,
        gravity_body=-R[2, :].copy(),
        q_joints=qpos[robot.mj_qpos_idx].copy(),
        qd_joints=qvel[robot.mj_qvel_idx].copy(),
        foot_contact=foot_contact,
        point_contact=point_contact,
        f_contact_world=f_world,
        command=np.asarray(command, dtype=float).copy(),
    )


# The free joint is the scene's first joint (robots.model adds it to the base); its qpos is
# [p_world (3), quat wxyz (4)] and its qvel [v_world (3), w_body (3)] (robots.model conventions).
_BASE_POS = slice(0, 3)
_BASE_QUAT = slice(3, 7)
_BASE_LIN = slice(0, 3)
_BASE_ANG = slice(3, 6)


class RunLog:
    """Per-physics-step arrays of one run (see :meth:`as_arrays`), plus per-control-step compute times."""

    def __init__(self, robot: Robot, capacity: int) -> None:
        nj, nc = robot.nj, len(robot.contact_names)
        self.robot_name = robot.config.name
        self.mass = robot.mass
        self.dt = robot.dt
        self.n = 0
        self.t = np.zeros(capacity)
        self.p_base_world = np.zeros((capacity, 3))
        self.v_base_world = np.zeros((capacity, 3))
        self.w_base_world = np.zeros((capacity, 3))
        self.yaw = np.zeros(capacity)
        self.tilt = np.zeros(capacity)
        self.command = np.zeros((capacity, 3))
        self.tau = np.zeros((capacity, nj))
        self.qd_joints = np.zeros((capacity, nj))
        self.q_joints = np.zeros((capacity, nj))
        self.p_contact_world = np.zeros((capacity, nc, 3))
        self.point_contact = np.zeros((capacity, nc), dtype=bool)
        self.q_des = np.zeros((capacity, nj))
        self.control_time_s: list[float] = []
        self.actions: list[np.ndarray] = []

    def trim(self) -> RunLog:
        for k, v in list(vars(self).items()):
            if isinstance(v, np.ndarray) and v.shape and v.shape[0] >= self.n and k != "n":
                setattr(self, k, v[: self.n])
        return self


class Simulator:
    """Steps one robot under one controller with perturbations.

    Args:
        robot: the robot (its ``dt`` is the physics timestep).
        controller: any :class:`Controller`.
        perturbations: see :class:`Perturbations`.
        command: velocity command schedule ``t -> (vx, vy, yaw_rate)``.
        seed: seeds the observation noise.
        q0: initial Pinocchio configuration (default: the nominal pose).
    """

    def __init__(
        self,
        robot: Robot,
        controller: Controller,
        perturbations: Perturbations | None = None,
        command: CommandSchedule | None = None,
        seed: int = 0,
        q0: np.ndarray | None = None,
    ) -> None:
        self.robot = robot
        self.controller = controller
        self.perturbations = perturbations or Perturbations()
        self.command = command or constant_command()
        self.rng = np.random.default_rng(seed)
        self.model = _perturbed_model(robot, self.perturbations)
        self.data = mujoco.MjData(self.model)
        q0 = robot.q_nominal if q0 is None else q0
        self.data.qpos[:], self.data.qvel[:] = robot.pin_to_mj(q0)
        mujoco.mj_forward(self.model, self.data)
        if controller.control_dt < robot.dt - 1e-12:
            raise ValueError(f"control_dt {controller.control_dt} is shorter than the physics dt {robot.dt}")
        self.decimation = max(1, int(round(controller.control_dt / robot.dt)))
        self.latency_steps = int(round(self.perturbations.latency_s / robot.dt))
        self._contact_geom_to_point = {int(g): i for i, g in enumerate(robot.mj_contact_geom)}
        self._floor = robot.mj_floor_geom
        # geom id -> contact point index (-1: not a foot geom), for vectorised contact lookups.
        self._point_of_geom = -np.ones(self.model.ngeom, dtype=int)
        self._point_of_geom[robot.mj_contact_geom] = np.arange(len(robot.mj_contact_geom))
        self.invalid_commands = 0
        self.fell = False
        self.fall_time_s: float | None = None

    # ------------------------------------------------------------------ observation
    def observe(self) -> RobotState:
        """True state of the simulation (no noise)."""
        d = self.data
        return observe_state(self.robot, self.model, d, self.command(float(d.time)), self._contact_geom_to_point)

    def _noisy(self, state: RobotState) -> RobotState:
        return add_observation_noise(state, self.perturbations.obs_noise, self.rng)

    # ------------------------------------------------------------------ stepping
    def run(
        self,
        duration_s: float,
        on_frame: Callable[[mujoco.MjData], None] | None = None,
        frame_every: int = 0,
        stop_on_fall: bool = True,
    ) -> RunLog:
        """Simulate ``duration_s`` seconds (stops at a fall unless told not to) and return the log.

        ``on_frame(data)`` is called every ``frame_every`` physics steps (video rendering).
        """
        if not duration_s > 0.0:
            raise ValueError(f"duration must be positive, got {duration_s}")
        r, d, m, pert = self.robot, self.data, self.model, self.perturbations
        n_steps = int(round(duration_s / r.dt))
        log = RunLog(r, n_steps)
        state = self.observe()
        self.controller.reset(state)
        cmd = self._safe_compute(state, log)
        buffer: deque[JointCommand] = deque([cmd] * (self.latency_steps + 1), maxlen=self.latency_steps + 1)
        tau_max = r.limits.tau_max
        base = r.mj_base_body
        for step in range(n_steps):
            if step % self.decimation == 0 and step > 0:
                state = self.observe()
                cmd = self._safe_compute(state, log)
            buffer.append(cmd)
            applied = buffer[0]
            if pert.kp_scale != 1.0 or pert.kd_scale != 1.0:
                applied = JointCommand(
                    applied.q_des,
                    applied.qd_des,
                    applied.tau_ff,
                    applied.kp * pert.kp_scale,
                    applied.kd * pert.kd_scale,
                )
            q = d.qpos[r.mj_qpos_idx]
            qd = d.qvel[r.mj_qvel_idx]
            tau = apply_actuator_law(applied, q, qd, tau_max, pert.motor_strength)
            d.ctrl[r.mj_ctrl_idx] = tau
            d.xfrc_applied[base, :] = 0.0
            t = float(d.time)
            for push in pert.pushes:
                if push.start_s <= t < push.start_s + push.duration_s:
                    yaw = _yaw_of(d.qpos[3:7])
                    c, s = np.cos(yaw), np.sin(yaw)
                    fx, fy, fz = push.force
                    d.xfrc_applied[base, :3] += (c * fx - s * fy, s * fx + c * fy, fz)
            self._record(log, tau, applied)
            mujoco.mj_step(m, d)
            if not np.all(np.isfinite(d.qpos)):
                self._mark_fall(t)
                break
            if self._fallen():
                self._mark_fall(float(d.time))
                if stop_on_fall:
                    break
            if on_frame is not None and frame_every > 0 and step % frame_every == 0:
                on_frame(d)
        return log.trim()

    def _safe_compute(self, state: RobotState, log: RunLog) -> JointCommand:
        noisy = self._noisy(state)
        t0 = time.perf_counter()
        cmd = self.controller.compute(noisy, noisy.t)
        log.control_time_s.append(time.perf_counter() - t0)
        try:
            cmd.validate(self.robot.nj)
        except ValueError:
            # A controller bug must not reach the motors: hold the nominal pose instead, and count it.
            self.invalid_commands += 1
            cmd = JointCommand.pd(self.robot.q_joints_nominal, self.robot.kp_default, self.robot.kd_default)
        return cmd

    def _record(self, log: RunLog, tau: np.ndarray, cmd: JointCommand) -> None:
        r, d, i = self.robot, self.data, log.n
        log.t[i] = d.time
        log.p_base_world[i] = d.qpos[:3]
        log.v_base_world[i] = d.qvel[:3]
        quat = d.qpos[3:7]
        log.yaw[i] = _yaw_of(quat)
        log.tilt[i] = np.arccos(np.clip(1.0 - 2.0 * (quat[1] ** 2 + quat[2] ** 2), -1.0, 1.0))
        R = d.xmat[r.mj_base_body].reshape(3, 3)
        log.w_base_world[i] = R @ d.qvel[3:6]
        log.command[i] = self.command(float(d.time))
        log.tau[i] = tau
        log.q_joints[i] = d.qpos[r.mj_qpos_idx]
        log.qd_joints[i] = d.qvel[r.mj_qvel_idx]
        log.q_des[i] = cmd.q_des
        log.p_contact_world[i] = d.site_xpos[r.mj_contact_site]
        pc = self._floor_contacts()
        if pc is not None:
            log.point_contact[i, pc] = True
        log.n += 1

    def _floor_contacts(self) -> np.ndarray | None:
        """Indices of the contact points touching the floor now (None if no contact at all)."""
        n = self.data.ncon
        if n == 0:
            return None
        geom = self.data.contact.geom[:n]
        p1, p2 = self._point_of_geom[geom[:, 0]], self._point_of_geom[geom[:, 1]]
        on_floor = (geom[:, 0] == self._floor) | (geom[:, 1] == self._floor)
        pts = np.where(p1 >= 0, p1, p2)
        return pts[on_floor & (pts >= 0)]

    def _fallen(self) -> bool:
        cfg = self.robot.config
        quat = self.data.qpos[3:7]
        cos_tilt = 1.0 - 2.0 * (quat[1] ** 2 + quat[2] ** 2)
        return bool(self.data.qpos[2] < cfg.fall_height or cos_tilt < np.cos(cfg.fall_tilt))

    def _mark_fall(self, t: float) -> None:
        if not self.fell:
            self.fell = True
            self.fall_time_s = t


def base_yaw(qpos: np.ndarray) -> float:
    """Yaw [rad] of the base from a MuJoCo ``qpos`` (free joint first)."""
    return _yaw_of(qpos[_BASE_QUAT])


def _yaw_of(quat_wxyz: np.ndarray) -> float:
    w, x, y, z = quat_wxyz
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def _perturbed_model(robot: Robot, pert: Perturbations) -> mujoco.MjModel:
    """A copy of the robot's MjModel with payload and friction applied (the robot's own stays nominal)."""
    m = copy.copy(robot.mj_model)
    if pert.payload_kg != 0.0:
        b = robot.mj_base_body
        m0 = m.body_mass[b]
        new_mass = m0 + pert.payload_kg
        if new_mass <= 0.0:
            raise ValueError(f"payload {pert.payload_kg} kg would make the base mass non-positive ({m0:.2f} kg)")
        # Shift the base CoM toward the payload (a point mass at payload_com_body).
        p = np.asarray(pert.payload_com_body, float)
        m.body_ipos[b] = (m0 * m.body_ipos[b] + pert.payload_kg * p) / new_mass
        m.body_mass[b] = new_mass
    if pert.friction_scale != 1.0:
        m.geom_friction[:, 0] *= pert.friction_scale
    return m
