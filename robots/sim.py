"""Simulation harness: one MuJoCo scene, one controller, perturbations, a run log.

The harness calls a controller at its own rate (``controller.control_dt``) on what it observes and
steps a :class:`robots.plant.Plant` (latency, gain scales, the shared actuator law, pushes, payload,
friction) at physics rate. :class:`Perturbations`, :class:`Push`, :class:`RobotState` and
:func:`observe_state` live in :mod:`robots.plant` and are re-exported here.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable

import mujoco
import numpy as np

from robots.actuator import JointCommand
from robots.model import Robot
from robots.plant import (
    Perturbations,
    Plant,
    PlantModel,
    Push,
    RobotState,
    base_yaw,
    contact_point_of_geom,
    observe_state,
)

__all__ = [
    "CommandSchedule",
    "Controller",
    "Perturbations",
    "Plant",
    "Push",
    "RobotState",
    "RunLog",
    "Simulator",
    "StateSource",
    "add_observation_noise",
    "base_yaw",
    "constant_command",
    "contact_point_of_geom",
    "fallback_command",
    "observe_state",
]


#: Standard deviation of observation noise at ``obs_noise = 1`` (unitree_rl_gym's levels).
OBS_NOISE_STD = {"q_joints": 0.01, "qd_joints": 1.5, "w_base_body": 0.2, "gravity_body": 0.05, "v_base_body": 0.1}

CommandSchedule = Callable[[float], np.ndarray]


def constant_command(vx: float = 0.0, vy: float = 0.0, yaw_rate: float = 0.0) -> CommandSchedule:
    """A schedule that always returns ``(vx [m/s], vy [m/s], yaw_rate [rad/s])`` in the heading frame."""
    cmd = np.array([vx, vy, yaw_rate], dtype=float)
    return lambda t: cmd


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


@runtime_checkable
class StateSource(Protocol):
    """What the controller reads instead of the true state (e.g. ``estimation.EstimatedStateSource``: a
    state estimator on the robot's sensors). ``step`` runs after every physics step. A source with a true
    ``noise_in_sensors`` attribute applies the perturbations' ``obs_noise`` itself (to its raw sensors,
    as on a robot): the simulator then adds no noise to the state it returns."""

    def reset(self, plant: Plant) -> None: ...

    def step(self, plant: Plant) -> None: ...

    def state(self, truth: RobotState) -> RobotState: ...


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

    def window(self, t_start: float, t_end: float | None = None) -> RunLog:
        """A copy of the samples with ``t_start <= t < t_end`` [s] (control times: the calls in that span)."""
        out = copy.copy(self)
        keep = (self.t[: self.n] >= t_start - 1e-9) & (self.t[: self.n] < (np.inf if t_end is None else t_end - 1e-9))
        idx = np.flatnonzero(keep)
        for k, v in vars(self).items():
            if isinstance(v, np.ndarray) and v.shape and v.shape[0] >= self.n:
                setattr(out, k, v[idx].copy())
        out.n = len(idx)
        per_call = self.n / max(1, len(self.control_time_s))  # physics steps per control call
        lo, hi = (int(round(idx[0] / per_call)), int(round((idx[-1] + 1) / per_call))) if len(idx) else (0, 0)
        out.control_time_s = list(self.control_time_s[lo:hi])
        out.actions = list(self.actions[lo:hi])
        return out

    def trim(self) -> RunLog:
        for k, v in list(vars(self).items()):
            if isinstance(v, np.ndarray) and v.shape and v.shape[0] >= self.n and k != "n":
                setattr(self, k, v[: self.n])
        return self


def fallback_command(robot: Robot) -> JointCommand:
    """The damped stand used when a controller cannot be trusted: PD to the nominal joint pose with the
    robot's default gains, zero velocity and feed-forward."""
    return JointCommand.pd(robot.q_joints_nominal, robot.kp_default, robot.kd_default)


class Simulator:
    """Steps one robot under one controller with perturbations.

    Args:
        robot: the robot (its ``dt`` is the physics timestep).
        controller: any :class:`Controller`.
        perturbations: see :class:`Perturbations`.
        command: velocity command schedule ``t -> (vx, vy, yaw_rate)``.
        seed: seeds the observation noise.
        q0: initial Pinocchio configuration (default: the nominal pose).
        plant_model: the MuJoCo model the plant steps and its name maps (default: the robot's own scene;
            :meth:`robots.plant_model.PlantModel.from_mjcf` for another model of the robot).
        state_source: what the controller reads (default ``None``: the true state), see :class:`StateSource`.

    Attributes:
        plant: the :class:`~robots.plant.Plant` (``model`` and ``data`` are its MjModel and MjData).
        invalid_commands: commands replaced by :func:`fallback_command` (wrong shape or not finite).
        nonfinite_states: controller calls skipped, and replaced by :func:`fallback_command`, because
            the observed state was not finite.
    """

    def __init__(
        self,
        robot: Robot,
        controller: Controller,
        perturbations: Perturbations | None = None,
        command: CommandSchedule | None = None,
        seed: int = 0,
        q0: np.ndarray | None = None,
        plant_model: PlantModel | None = None,
        state_source: StateSource | None = None,
    ) -> None:
        self.robot = robot
        self.state_source = state_source
        self.controller = controller
        self.command = command or constant_command()
        self.rng = np.random.default_rng(seed)
        self.plant = Plant(robot, perturbations, q0, plant_model=plant_model)
        pm = self.plant.plant_model
        self.model, self.data = self.plant.model, self.plant.data
        if controller.control_dt < robot.dt - 1e-12:
            raise ValueError(f"control_dt {controller.control_dt} is shorter than the physics dt {robot.dt}")
        self.decimation = max(1, int(round(controller.control_dt / robot.dt)))
        self._floor = pm.floor_geom
        # geom id -> contact point index (-1: not a foot geom), for vectorised contact lookups.
        self._point_of_geom = -np.ones(self.model.ngeom, dtype=int)
        self._point_of_geom[pm.contact_geom] = np.arange(len(pm.contact_geom))
        self.invalid_commands = 0
        self.nonfinite_states = 0
        self.fell = False
        self.fall_time_s: float | None = None

    @property
    def perturbations(self) -> Perturbations:
        """The plant's perturbations (their ``obs_noise`` is applied here, on what the controller reads)."""
        return self.plant.perturbations

    @property
    def latency_steps(self) -> int:
        """Physics steps between a command and the actuators."""
        return self.plant.latency_steps

    # ------------------------------------------------------------------ observation
    def observe(self) -> RobotState:
        """True state of the simulation (no noise)."""
        return self.plant.observe(self.command(self.plant.time))

    def _controller_state(self) -> RobotState:
        """What the controller reads now: the true state, or the state source's."""
        truth = self.observe()
        return truth if self.state_source is None else self.state_source.state(truth)

    def _noisy(self, state: RobotState) -> RobotState:
        if getattr(self.state_source, "noise_in_sensors", False):
            return state  # the noise is in the sensors the state was estimated from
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
        plant, d = self.plant, self.data
        n_steps = int(round(duration_s / self.robot.dt))
        log = RunLog(self.robot, n_steps)
        source = self.state_source
        if source is not None:
            source.reset(plant)
        state = self._controller_state()
        self.controller.reset(state)
        plant.set_command(self._safe_compute(state, log))
        for step in range(n_steps):
            if step % self.decimation == 0 and step > 0:
                plant.set_command(self._safe_compute(self._controller_state(), log))
            tau = plant.actuate()
            self._record(log, tau, plant.applied_command)
            t = plant.time
            plant.integrate()
            if source is not None:
                source.step(plant)
            if plant.diverged():
                self._mark_fall(t)
                break
            # A controller may say the robot is not meant to be upright now (wbc.modes: lying on the floor).
            if plant.fallen() and getattr(self.controller, "upright", True):
                self._mark_fall(plant.time)
                if stop_on_fall:
                    break
            if on_frame is not None and frame_every > 0 and step % frame_every == 0:
                on_frame(d)
        return log.trim()

    def _safe_compute(self, state: RobotState, log: RunLog) -> JointCommand:
        """The controller's command on the (noisy) ``state``; :func:`fallback_command` if the state is
        not finite (the controller is not called) or the command is invalid, counted either way."""
        noisy = self._noisy(state)
        if not noisy.is_finite():
            self.nonfinite_states += 1
            return fallback_command(self.robot)
        t0 = time.perf_counter()
        cmd = self.controller.compute(noisy, noisy.t)
        log.control_time_s.append(time.perf_counter() - t0)
        try:
            cmd.validate(self.robot.nj)
        except ValueError:
            # A controller bug must not reach the motors: hold the nominal pose instead, and count it.
            self.invalid_commands += 1
            cmd = fallback_command(self.robot)
        return cmd

    def _record(self, log: RunLog, tau: np.ndarray, cmd: JointCommand) -> None:
        r, d, i = self.plant.plant_model, self.data, log.n
        log.t[i] = d.time
        log.p_base_world[i] = d.qpos[:3]
        log.v_base_world[i] = d.qvel[:3]
        quat = d.qpos[3:7]
        log.yaw[i] = base_yaw(d.qpos)
        log.tilt[i] = np.arccos(np.clip(1.0 - 2.0 * (quat[1] ** 2 + quat[2] ** 2), -1.0, 1.0))
        R = d.xmat[r.base_body].reshape(3, 3)
        log.w_base_world[i] = R @ d.qvel[3:6]
        log.command[i] = self.command(float(d.time))
        log.tau[i] = tau
        log.q_joints[i] = d.qpos[r.qpos_idx]
        log.qd_joints[i] = d.qvel[r.qvel_idx]
        log.q_des[i] = cmd.q_des
        log.p_contact_world[i] = d.site_xpos[r.contact_site]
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

    def _mark_fall(self, t: float) -> None:
        if not self.fell:
            self.fell = True
            self.fall_time_s = t
