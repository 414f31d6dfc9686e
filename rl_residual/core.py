"""One residual-RL environment: a MuJoCo scene, a classical controller, domain randomisation.

This is the numpy core shared by the vectorised rsl_rl environment (:mod:`rl_residual.vec_env`,
one core per simulated robot, stepped in worker processes) and the Gymnasium environment
(:mod:`rl_residual.gym_env`). It does not auto-reset: the callers decide.

Stepping is the simulation harness's (:class:`robots.sim.Simulator`): the classical controller is
called every ``control_dt`` on a (noisy) :class:`RobotState`, and the same :class:`robots.plant.Plant`
steps the physics (latency buffer, gain scales, the shared actuator law, pushes in the heading frame,
payload and friction). An episode's randomisation is one :class:`robots.plant.Perturbations`; with the
same perturbations, ``hybrid`` with a zero action reproduces a harness run exactly (tested).

Where the state comes from (``EnvCfg.state``): by default the policy and the classical base read what
the robot measures, :meth:`ResidualEnvCore.measured_state` (the harness's
``estimation.EstimatedStateSource`` on :class:`robots.sensors.Sensors`, stepped after every physics
step); the critic and the reward read the true state. In a vec-env worker the estimators of all its
environments are one :class:`estimation.batched.BatchedStateEstimator`: :meth:`ResidualEnvCore.step_iter`
then yields :data:`ESTIMATOR_DUE` after each physics step with a sensor reading, and the worker updates
every environment's filter together (the same estimates to rounding).
"""

from __future__ import annotations

import re
import time
import warnings
from collections.abc import Callable, Generator
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from rl_residual.config import EnvCfg, validate_mode
from rl_residual.observations import (
    GaitFeatures,
    ObsContext,
    ObservationGroup,
    PrivilegedInfo,
    compute_sources,
    source_dims,
)
from rl_residual.rewards import RewardContext, compute_reward
from robots import JointCommand, Robot
from robots.dataclass_io import from_dict
from robots.plant import Perturbations, Plant, Push, random_direction
from robots.plant_model import PlantModel
from robots.profiles import get_profile
from robots.sim import Controller, RobotState, add_observation_noise, fallback_command, observe_state

if TYPE_CHECKING:
    from wbc import ClassicalConfig

__all__ = [
    "CLASSICAL_BASES",
    "ESTIMATOR_DUE",
    "ClassicalFactory",
    "EpisodeParams",
    "ResidualEnvCore",
    "StepResult",
    "classical_base",
    "compose_command",
    "default_classical_factory",
    "fast_training_rates",
    "full_rate_classical_factory",
    "observe_state",
    "residual_joint_mask",
    "rl_classical_factory",
    "stand_factory",
]

ClassicalFactory = Callable[[Robot], Controller]


class _EstimatorDue:
    """The type of :data:`ESTIMATOR_DUE`."""

    def __repr__(self) -> str:
        return "ESTIMATOR_DUE"


#: What :meth:`ResidualEnvCore.step_iter` yields when its (shared, deferred) state estimator has a sensor
#: reading to take: the caller updates the estimator batch and sends ``None`` back.
ESTIMATOR_DUE = _EstimatorDue()


def stand_factory(robot: Robot) -> Controller:
    """``wbc.StandController`` at 50 Hz (its command is constant, so a faster rate buys nothing)."""
    from wbc import StandController

    return StandController(robot, control_dt=0.02)


def rl_classical_factory(robot: Robot) -> Controller:
    """``wbc.ClassicalController`` at the faster training rates of the robot's profile
    (``training_base`` in :mod:`robots.profiles`; ``hwbc train --base classical_100hz``; the default of
    :class:`~rl_residual.vec_env.ResidualVecEnv` when no factory is given).

    Go2: WBC 100 Hz, MPC 33 Hz (the MPC step = its period, 0.03 s). The default 250 Hz WBC costs many times
    the physics in the training loop (``benchmarks/env_throughput.py``; README "Throughput"). A profile without training
    rates (G1: at 100 Hz the humanoid walk falls) gets the default rates.
    """
    from dataclasses import replace

    from wbc import ClassicalController, default_classical_config

    base = residual_base_config(default_classical_config(robot))
    rates = fast_training_rates(robot.config.name)
    if rates is None:
        return ClassicalController(robot, config=base)
    control_dt, mpc_every = rates
    config = replace(
        base,
        control_dt=control_dt,
        mpc_every=mpc_every,
        wbc=replace(base.wbc, dt=control_dt),
        mpc=replace(base.mpc, dt=control_dt * mpc_every),
    )
    return ClassicalController(robot, config=config)


@dataclass(frozen=True)
class _TrainingRates:
    """The ``training_base`` part of a robot profile."""

    control_dt: float
    mpc_every: int


def fast_training_rates(robot_name: str) -> tuple[float, int] | None:
    """``(control_dt [s], mpc_every)`` of the robot's faster training base, or None when its profile
    has none (its base is the full-rate controller).

    Raises:
        ValueError: a malformed ``training_base`` in the profile.
    """
    data = get_profile(robot_name).training_base
    if not data:
        return None
    rates = from_dict(_TrainingRates, data, where=f"robot profile {robot_name!r} training_base")
    return rates.control_dt, rates.mpc_every


def full_rate_classical_factory(robot: Robot) -> Controller:
    """``wbc.ClassicalController`` at its default rates (Go2: WBC 250 Hz, MPC 42 Hz) on the profile's
    untuned config (``classical_untuned``; the shipped Go2 residual was trained on it): a policy keeps the
    base its metadata names, so a shipped tuned default (``wbc/tuned/<robot>.json``) does not move it."""
    from wbc import ClassicalController, default_classical_config

    return ClassicalController(robot, config=residual_base_config(default_classical_config(robot)))


def residual_base_config(config: ClassicalConfig) -> ClassicalConfig:
    """``config`` as the shipped residuals were trained on it: without the start-up weight shift
    (``ClassicalConfig.start_shift``) and with the box friction pyramids (``mpc.friction_pyramid_faces``), both
    of the G1's profile since session 12, and without the slip-triggered friction (``ClassicalConfig.slip_friction``,
    session 13). A residual learns its base's dynamics (a base changed under a
    trained policy is another environment), and an episode of the residual environment starts moving (a
    random initial velocity) and rewards tracking from its first step, where the shift stands with the
    command held at zero. Bit for bit the profile's config for a robot without them (the Go2)."""
    return replace(
        config,
        start_shift=replace(config.start_shift, enabled=False),
        slip_friction=replace(config.slip_friction, enabled=False),
        mpc=replace(config.mpc, pyramid="box"),
        wbc=replace(config.wbc, pyramid="box"),
    )


def full_rate_tuned_classical_factory(robot: Robot) -> Controller:
    """``wbc.ClassicalController`` at its default rates on the shipped tuned parameters
    (``wbc/tuned/<robot>.json``, with its speed schedule): the comparison's ``classical_tuned`` row, the
    Go2's ``classical`` default, as the residual's base, so that a zero residual is that row and the
    policy learns only what tuning left. Over :func:`residual_base_config` like the other bases (bit for
    bit ``classical_tuned`` for a robot without a start shift, diamond pyramids or slip-triggered
    friction: the Go2). The base is recorded by name, so a policy trained on it moves with
    ``wbc/tuned/<robot>.json``: a retuned file means retraining the residual on it.

    Raises:
        ValueError: no tuned parameters are shipped for the robot.
    """
    from wbc import ClassicalController, default_classical_config
    from wbc.search_space import load_tuned, scheduled_config

    tuned = load_tuned(robot.config.name)
    if tuned is None:
        raise ValueError(f"no tuned classical parameters shipped for {robot.config.name}: no tuned base")
    base = residual_base_config(default_classical_config(robot))
    config = scheduled_config(robot, base, tuned["params"], tuned.get("speed_schedule_mps"))
    return ClassicalController(robot, config=config)


#: Base controllers a residual can be trained on, by the name stored in the policy metadata.
CLASSICAL_BASES: dict[str, ClassicalFactory] = {
    "rl_classical_factory": rl_classical_factory,
    "full_rate_classical_factory": full_rate_classical_factory,
    "full_rate_tuned_classical_factory": full_rate_tuned_classical_factory,
}


def classical_base(name: str) -> ClassicalFactory:
    """The base-controller factory registered as ``name`` (see :data:`CLASSICAL_BASES`).

    Raises:
        ValueError: unknown name (the message lists the registered ones).
    """
    if name not in CLASSICAL_BASES:
        raise ValueError(f"unknown classical base {name!r}; available: {', '.join(CLASSICAL_BASES)}")
    return CLASSICAL_BASES[name]


def default_classical_factory() -> ClassicalFactory:
    """The classical controller under the residual by default: :func:`rl_classical_factory`."""
    return rl_classical_factory


def factory_name(factory: ClassicalFactory) -> str:
    return getattr(factory, "__qualname__", None) or type(factory).__name__


def residual_joint_mask(cfg: EnvCfg, joint_names: list[str] | tuple[str, ...]) -> np.ndarray:
    """(nj,) 1.0 for the joints ``cfg.residual_joints`` matches (all if None), else 0.0.

    Raises:
        ValueError: the pattern matches no joint.
    """
    if cfg.residual_joints is None:
        return np.ones(len(joint_names))
    pattern = re.compile(cfg.residual_joints)
    mask = np.array([1.0 if pattern.search(j) else 0.0 for j in joint_names])
    if not mask.any():
        raise ValueError(f"residual_joints {cfg.residual_joints!r} matches none of the joints {list(joint_names)}")
    return mask


def compose_command(
    mode: str,
    classical: JointCommand | None,
    action: np.ndarray,
    action_scale: float,
    q_nominal: np.ndarray,
    kp: np.ndarray,
    kd: np.ndarray,
    pure_rl_clip: float,
    residual_kp: float | None = None,
) -> tuple[JointCommand, np.ndarray]:
    """The joint command of one mode and the residual actually added to the classical target.

    * hybrid: ``q_des = classical.q_des + action_scale * clip(a, -1, 1)``, other fields classical;
      with ``residual_kp`` [Nm/rad] the residual acts through that stiffness instead of the classical
      ``kp`` (``tau_ff`` gains ``(residual_kp - kp) * residual``), so that a residual has the same
      authority in stance, where the classical ``kp`` is low, as in swing.
    * pure_rl: ``q_des = q_nominal + action_scale * clip(a, -c, c)``, PD with ``kp``, ``kd``.
    * classical: the classical command unchanged.

    Returns:
        (command, residual (nj,) [rad]; zeros outside hybrid).
    """
    if mode == "hybrid":
        residual = action_scale * np.clip(action, -1.0, 1.0)
        tau_ff = classical.tau_ff if residual_kp is None else classical.tau_ff + (residual_kp - classical.kp) * residual
        return JointCommand(classical.q_des + residual, classical.qd_des, tau_ff, classical.kp, classical.kd), residual
    if mode == "pure_rl":
        q_des = q_nominal + action_scale * np.clip(action, -pure_rl_clip, pure_rl_clip)
        return JointCommand.pd(q_des, kp, kd), np.zeros_like(q_nominal)
    return classical, np.zeros_like(q_nominal)


@dataclass
class EpisodeParams:
    """What one episode's randomisation drew (see :class:`rl_residual.config.DomainRandCfg`).

    Attributes:
        command: (3,) velocity command (vx [m/s], vy [m/s], yaw_rate [rad/s]), heading frame.
        perturbations: the plant's perturbations (friction as a scale of the robot's nominal
            coefficient, payload position in the base frame, pushes in seconds) and the noise level
            on what the classical controller and the policy observe.
    """

    command: np.ndarray
    perturbations: Perturbations


@dataclass
class StepResult:
    """One policy step of one environment.

    Attributes:
        obs_policy, obs_critic: flat float32 group vectors.
        reward: sum of ``terms``. terms: reward contributions by name.
        terminated: fell (or the physics diverged). truncated: reached the time limit, or the
            classical controller failed (raised or returned an invalid command) or the state it
            would read was not finite.
        info: ``qp_failures`` (this episode so far, if the controller reports them),
            ``controller_errors`` and ``nonfinite_states`` (totals, see :class:`ResidualEnvCore`)
            and, at the end of an episode, ``episode`` = {return, length_s, fell}.
    """

    obs_policy: np.ndarray
    obs_critic: np.ndarray
    reward: float
    terms: dict[str, float]
    terminated: bool
    truncated: bool
    info: dict = field(default_factory=dict)


class ResidualEnvCore:
    """One environment.

    Args:
        robot: the robot (its MjModel is copied, the copy is randomised per episode).
        mode: ``hybrid``, ``pure_rl`` or ``classical``.
        cfg: environment config.
        classical_factory: ``robot -> controller`` (not built in ``pure_rl``).
        rng: this environment's random generator (randomisation, commands, noise).
    """

    def __init__(
        self,
        robot: Robot,
        mode: str,
        cfg: EnvCfg,
        classical_factory: ClassicalFactory | None,
        rng: np.random.Generator,
    ) -> None:
        self.robot = robot
        self.mode = validate_mode(mode)
        self.cfg = cfg
        self.rng = rng
        #: The physics, re-perturbed per episode; ``model`` and ``data`` are its MjModel and MjData.
        self.plant = Plant(robot, plant_model=PlantModel.of(robot, cfg.plant_mjcf))
        pm = self.plant.plant_model  # the plant's indices (another MJCF numbers its bodies and sites its own way)
        self.model, self.data = self.plant.model, self.plant.data
        self.decimation = int(round(cfg.policy_dt / robot.dt))
        if self.decimation < 1 or abs(self.decimation * robot.dt - cfg.policy_dt) > 1e-9:
            raise ValueError(f"policy_dt {cfg.policy_dt} s is not a multiple of the physics dt {robot.dt} s")
        self.max_episode_steps = int(round(cfg.episode_length_s / cfg.policy_dt))
        self.controller: Controller | None = None
        self.ctrl_decimation = 1
        if mode != "pure_rl":
            factory = classical_factory or default_classical_factory()
            self.controller = factory(robot)
            if self.controller.control_dt < robot.dt - 1e-12:
                raise ValueError(f"control_dt {self.controller.control_dt} is shorter than the physics dt {robot.dt}")
            self.ctrl_decimation = max(1, int(round(self.controller.control_dt / robot.dt)))
        self.nj = robot.nj
        self.n_feet = len(robot.config.feet)
        self.q_nominal = robot.q_joints_nominal
        self.pd_kp = robot.kp_default if cfg.pure_rl_kp is None else np.full(self.nj, cfg.pure_rl_kp)
        self.pd_kd = robot.kd_default if cfg.pure_rl_kd is None else np.full(self.nj, cfg.pure_rl_kd)
        self.action_clip = 1.0 if mode == "hybrid" else cfg.pure_rl_action_clip
        self.action_mask = residual_joint_mask(cfg, robot.joint_names) if mode == "hybrid" else np.ones(self.nj)
        self.base_height_target = (
            float(robot.q_nominal[2]) if cfg.rewards.base_height_target is None else cfg.rewards.base_height_target
        )
        # Nominal base CoM in the base frame: the centre of the box the payload is drawn in.
        self._ipos0 = pm.mj_model.body_ipos[pm.base_body].copy()
        dims = source_dims(robot)
        self.policy_group = ObservationGroup("policy", cfg.terms_for("policy", mode), dims)
        self.critic_group = ObservationGroup("critic", cfg.terms_for("critic", mode), dims)
        self._sources = set(self.policy_group.sources) | set(self.critic_group.sources)
        #: Seconds spent, summed over steps: mj_step / the sensors + state estimator / classical compute /
        #: residual + actuator law + pushes / observations + reward (see :mod:`benchmarks.env_throughput`).
        self.timing = {
            "physics_s": 0.0,
            "estimator_s": 0.0,
            "classical_s": 0.0,
            "actuator_s": 0.0,
            "obs_reward_s": 0.0,
        }
        self.params: EpisodeParams | None = None
        #: Classical-controller exceptions or invalid commands since construction.
        self.controller_errors = 0
        #: Classical calls skipped (damped stand instead) because the observed state was not finite.
        self.nonfinite_states = 0
        self.episode_step = 0
        self._last_obs: tuple[np.ndarray, np.ndarray] | None = None
        self._privileged_fixed: tuple | None = None
        self._slip_sites = [int(site) for site in pm.contact_site]
        # The legged_gym reward terms' fixed inputs: the soft joint limits (a fraction of each range about
        # its middle) and the geoms of the bodies whose floor contacts ``collision`` counts.
        rc = cfg.rewards
        mid, half = 0.5 * (robot.limits.q_max + robot.limits.q_min), 0.5 * (robot.limits.q_max - robot.limits.q_min)
        self._q_soft_min, self._q_soft_max = mid - rc.soft_dof_pos_limit * half, mid + rc.soft_dof_pos_limit * half
        self._floor_geom = int(pm.floor_geom)
        self._collision_geoms: np.ndarray | None = None
        if rc.collision_bodies is not None and dict(rc.weights).get("collision", 0.0) != 0.0:
            self._collision_geoms = collision_geom_bodies(self.model, rc.collision_bodies)
        #: The sensors and the estimator the policy and the classical base read (``cfg.state``
        #: ``estimated``; without the estimator, ``cfg.estimator`` false: the sensors alone,
        #: :class:`rl_residual.sensor_state.SensorStateSource`); None: they read the true state.
        self.state_source = None
        if cfg.state == "estimated":
            from estimation import EstimatedStateSource
            from robots.sensors import sensor_model

            model = sensor_model(robot.config.name, cfg.sensors, robot.dt)
            if cfg.sensor_rate_hz is not None:
                model = replace(model, rate_hz=cfg.sensor_rate_hz)
            if cfg.estimator:
                self.state_source = EstimatedStateSource(robot, model, rng, log_errors=False)
            else:
                if mode != "pure_rl":
                    raise ValueError(
                        f"estimator false is for mode pure_rl: the classical base of mode {mode!r} reads the "
                        "estimated base position and velocity"
                    )
                from rl_residual.sensor_state import SensorStateSource

                self.state_source = SensorStateSource(robot, model, rng, self.decimation)

    # ------------------------------------------------------------------ randomisation
    def sample_params(self) -> EpisodeParams:
        """Draw one episode's command and randomisation from ``self.rng``."""
        rng, dr, cc = self.rng, self.cfg.domain_rand, self.cfg.commands
        u = rng.uniform
        command = cc.sample(rng)
        friction = self.robot.config.friction if dr.friction is None else u(*dr.friction)
        payload = u(*dr.payload_kg)
        com = self._ipos0 + u(-1.0, 1.0, 3) * np.asarray(dr.payload_com_m)
        latency_s = u(*dr.latency_s)
        pushes: list[Push] = []
        dt = self.robot.dt
        if dr.pushes:
            mass = self.robot.mass + payload
            t = u(*dr.push_interval_s)
            while t < self.cfg.episode_length_s:
                duration = u(*dr.push_duration_s)
                angle = u(0.0, 2.0 * np.pi)
                f = mass * u(*dr.push_delta_v) / duration
                # On the physics-step grid (at least one step), as this env has always drawn them: the
                # window [(k0 - 1/2) dt, (k0 + n - 1/2) dt) holds exactly the steps k0 .. k0 + n - 1,
                # whatever the rounding of the accumulated simulation time.
                k0, n = int(round(t / dt)), max(1, int(round(duration / dt)))
                pushes.append(Push((k0 - 0.5) * dt, n * dt, (f * np.cos(angle), f * np.sin(angle), 0.0)))
                t += duration + u(*dr.push_interval_s)
        # The draws below come after the pushes' (the order fixes what a seed gives).
        motor_strength, kp_scale, kd_scale = u(*dr.motor_strength), u(*dr.kp_scale), u(*dr.kd_scale)
        obs_noise = float(u(*dr.obs_noise))
        plant = {}  # the plant-model ranges, drawn last and only when set (unset configs: the same stream)
        if dr.joint_damping is not None:
            plant["joint_damping"] = float(u(*dr.joint_damping))
        if dr.joint_friction is not None:
            plant["joint_friction"] = float(u(*dr.joint_friction))
        if dr.armature_scale is not None:
            plant["armature_scale"] = float(u(*dr.armature_scale))
        if dr.link_mass_scale is not None:
            plant["link_mass_scale"] = float(u(*dr.link_mass_scale))
            plant["link_mass_seed"] = int(rng.integers(2**31))
        if dr.com_offset_m is not None:
            offset = u(*dr.com_offset_m) * random_direction(rng)
            plant["com_offset_body"] = tuple(float(c) for c in offset)
        if dr.contact_timeconst_s is not None:
            plant["contact_timeconst_s"] = float(u(*dr.contact_timeconst_s))
        perturbations = Perturbations(
            pushes=tuple(pushes),
            payload_kg=float(payload),
            payload_com_body=tuple(float(c) for c in com),
            friction_scale=float(friction) / self.robot.config.friction,
            latency_s=float(latency_s),
            obs_noise=obs_noise,
            motor_strength=float(motor_strength),
            kp_scale=float(kp_scale),
            kd_scale=float(kd_scale),
            **plant,
        )
        return EpisodeParams(command=command, perturbations=perturbations)

    def privileged(self) -> PrivilegedInfo:
        p = self.params.perturbations
        fixed = self._privileged_fixed
        if fixed is None or fixed[0] is not p:
            # Constant over an episode: computed once per perturbations (the push force is read per step).
            fixed = self._privileged_fixed = (
                p,
                self.robot.config.friction * p.friction_scale,
                np.asarray(p.payload_com_body) - self._ipos0,
                np.array([p.motor_strength, p.kp_scale, p.kd_scale]),
            )
        return PrivilegedInfo(
            friction=fixed[1],
            payload_kg=p.payload_kg,
            payload_com_body=fixed[2],
            push_force_heading=self.plant.push_force_heading(),
            gains=fixed[3],
        )

    # ------------------------------------------------------------------ episode
    def reset(self, params: EpisodeParams | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Start an episode (new randomisation unless ``params`` is given); returns (obs_policy, obs_critic)."""
        self.params = self.sample_params() if params is None else params
        r, rng = self.robot, self.rng
        q0 = r.q_nominal.copy()
        if self.cfg.init_joint_noise > 0.0:
            q0[7:] = np.clip(
                q0[7:] + rng.uniform(-1.0, 1.0, self.nj) * self.cfg.init_joint_noise, r.limits.q_min, r.limits.q_max
            )
        v0 = np.zeros(r.nv)
        if self.cfg.init_base_vel > 0.0:
            v0[:3] = rng.uniform(-1.0, 1.0, 3) * self.cfg.init_base_vel
        self.plant.reset(self.params.perturbations, q0, v0)
        if self.state_source is not None:
            # The sensor noise of this episode: a stream spawned from the environment's generator (its own
            # draws, randomisation and commands, stay as they were; a re-seeded generator, as Gymnasium's
            # reset(seed=...), spawns the same streams again).
            self.state_source.rng = rng.spawn(1)[0]
            self.state_source.reset(self.plant)
        #: Resampled commands (``commands.resample_interval_s``): their stream and the next time [s].
        self._command_rng: np.random.Generator | None = None
        self._command_due_s = np.inf
        interval = self.cfg.commands.resample_interval_s
        if interval is not None:
            self._command_rng = rng.spawn(1)[0]
            self._command_due_s = float(self.plant.data.time) + self._command_rng.uniform(*interval)
        self.episode_step = 0
        self.episode_return = 0.0
        self.action = np.zeros(self.nj)
        self.last_action = np.zeros(self.nj)
        self.residual = np.zeros(self.nj)
        state = self.observe()
        measured = self.measured_state(state)
        # legged_gym's per-foot swing clocks and last contacts (feet_air_time), last joint velocities (dof_acc).
        self._qd_prev = state.qd_joints.copy()
        self._air_time = np.zeros(self.n_feet)
        self._last_foot_contact = np.asarray(state.foot_contact, dtype=bool).copy()
        self._classical: JointCommand | None = None
        self._classical_step = -1
        self._qp_failures0 = 0
        self._controller_failed = False
        if self.controller is not None:
            self.controller.reset(measured)
            self._qp_failures0 = int(self.controller.info().get("qp_failures", 0) or 0)
            # As the harness: the first command is computed on the initial state, before any step.
            self._classical = self._classical_command()
            self._classical_step = 0
        # Trailing base velocities (vx, vy, wz; base frame) for the oscillation reward terms.
        window = max(1, int(round(self.cfg.rewards.oscillation_window_s / self.cfg.policy_dt)))
        # (window, 3), oldest first (the order np.mean sums in, as over the deque this replaced).
        self._velocity_window = np.tile(_planar_velocity(state), (window, 1))
        values_p, values_c = self._observation_values(state, measured)
        obs = (
            self.policy_group.reset(values_p, rng, self._policy_noise_level()),
            self.critic_group.reset(values_c),
        )
        self._last_obs = obs
        return obs

    def observe(self) -> RobotState:
        """True state now, with this episode's command."""
        return self.plant.observe(self.params.command)

    def measured_state(self, truth: RobotState) -> RobotState:
        """What the policy and the classical base read at ``truth``'s instant (with its command).

        ``cfg.state`` ``estimated``: the estimator's state on the sensors (orientation, angular velocity
        and gravity from the IMU model, joints from the encoder model, base position and linear velocity
        from the Kalman filter; :meth:`estimation.StateEstimator.state`), else ``truth`` itself.
        """
        return truth if self.state_source is None else self.state_source.state(truth)

    def _policy_noise_level(self) -> float:
        """The level of the policy terms' ``noise_std``: none on an estimated state (the episode's
        ``obs_noise`` is in the raw sensors there, as in the harness)."""
        return 0.0 if self.state_source is not None else self.params.perturbations.obs_noise

    def _observation_values(
        self, truth: RobotState, measured: RobotState
    ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Raw term values of the policy group (on ``measured``) and of the critic group (on ``truth``)."""
        ctx = self._context(truth)
        if measured is truth:
            values = compute_sources(ctx, self._sources)
            return values, values
        return (
            compute_sources(replace(ctx, state=measured), self.policy_group.sources),
            compute_sources(ctx, self.critic_group.sources),
        )

    def _noisy(self, state: RobotState) -> RobotState:
        """The harness's controller-side noise (:func:`robots.sim.add_observation_noise`); none on an
        estimated state (its noise is in the sensors)."""
        if self.state_source is not None:
            return state
        return add_observation_noise(state, self.params.perturbations.obs_noise, self.rng)

    def _classical_input(self) -> RobotState:
        """The state the classical controller reads now: ``_noisy(measured_state(observe()))``.

        With a state estimator the true state is not built: the estimate takes only its time and
        command (:meth:`EstimatedStateSource.state_at`), and the truth's contact forces cost about
        as much as the estimate (one ``mj_contactForce`` per contact, five times per policy step)."""
        source = self.state_source
        if source is not None:
            return source.state_at(float(self.plant.data.time), self.params.command)
        return self._noisy(self.observe())

    def _classical_command(self) -> JointCommand:
        """The classical command now, from this environment's own controller."""
        return _drive(self._classical_command_iter(), self.compute_classical)

    def compute_classical(self, state: RobotState) -> JointCommand | Exception:
        """``controller.compute(state, state.t)``, or the exception it raised (timed as classical)."""
        t0 = time.perf_counter()
        try:
            cmd = self.controller.compute(state, state.t)
        except Exception as e:
            cmd = e
        self.timing["classical_s"] += time.perf_counter() - t0
        return cmd

    def _classical_command_iter(self) -> Generator[RobotState, JointCommand | Exception, JointCommand]:
        """The classical command now: yields the state the controller must read and receives its command
        (or the exception it raised): the caller may compute many environments' commands together
        (:class:`wbc.batched.BatchedClassicalController` in :mod:`rl_residual.vec_env`)."""
        t0 = time.perf_counter()
        state = self._classical_input()
        if not state.is_finite():
            # As the harness: a controller never reads a non-finite state; the damped stand holds
            # instead, counted, and the episode ends as a time-out.
            if self.nonfinite_states == 0:
                warnings.warn("non-finite state: classical controller skipped; episode truncated", stacklevel=2)
            self.nonfinite_states += 1
            self._controller_failed = True
            self.timing["classical_s"] += time.perf_counter() - t0
            return fallback_command(self.robot)
        self.timing["classical_s"] += time.perf_counter() - t0
        cmd = yield state
        t0 = time.perf_counter()
        try:
            if isinstance(cmd, Exception):
                raise cmd
            cmd.validate(self.nj)
        except Exception as e:
            # A controller bug (an exception or a bad command) must neither reach the motors nor stop
            # a long training run: hold the nominal pose, count it, and end the episode as a time-out
            # (not the policy's fault). The first traceback is reported once per environment.
            if self.controller_errors == 0:
                warnings.warn(f"classical controller failed ({type(e).__name__}: {e}); episode truncated", stacklevel=2)
            self.controller_errors += 1
            self._controller_failed = True
            cmd = fallback_command(self.robot)
        self.timing["classical_s"] += time.perf_counter() - t0
        return cmd

    def _context(self, state: RobotState) -> ObsContext:
        gait = (
            GaitFeatures.from_controller(self.controller, self.n_feet, state.t, self.robot.contact_foot_index)
            if self.controller is not None
            else GaitFeatures.zeros(self.n_feet)
        )
        return ObsContext(
            state=state,
            q_joints_nominal=self.q_nominal,
            q_des_classical=None if self._classical is None else self._classical.q_des,
            gait=gait,
            last_action=self.action,
            privileged=self.privileged(),
            mass=self.robot.mass,
        )

    def step(self, action: np.ndarray) -> StepResult:
        """Advance one policy step (``decimation`` physics steps) with ``action`` (nj,)."""
        return _drive(self.step_iter(action), self._answer)

    def _answer(self, request: RobotState | _EstimatorDue) -> JointCommand | Exception | None:
        """This environment's own answer to a request of :meth:`step_iter`."""
        if request is ESTIMATOR_DUE:
            self.state_source.update_alone()
            return None
        return self.compute_classical(request)

    def step_iter(
        self, action: np.ndarray
    ) -> Generator[RobotState | _EstimatorDue, JointCommand | Exception | None, StepResult]:
        """:meth:`step` as a generator: it yields each state whose classical command it needs and
        receives the command (or the controller's exception), and, with a shared state estimator
        (:meth:`estimation.EstimatedStateSource.share`), :data:`ESTIMATOR_DUE` after each physics step
        with a sensor reading, answered by ``None`` once the batch is updated; it returns the
        :class:`StepResult`."""
        action = np.asarray(action, dtype=float).reshape(self.nj)
        if not np.all(np.isfinite(action)):
            raise ValueError(f"non-finite action {action}")
        plant = self.plant
        self.last_action = self.action
        self.action = np.clip(action, -self.action_clip, self.action_clip) * self.action_mask
        torque_sq = 0.0
        diverged = False
        t_phys = t_ctrl = t_est = 0.0
        applied_cmd = None
        clock = time.perf_counter
        actuate, integrate, diverged_now = plant.actuate, plant.integrate, plant.diverged
        source = self.state_source
        classical_every = self.ctrl_decimation if self.controller is not None else 0
        for _ in range(self.decimation):
            t0 = clock()
            if classical_every and plant.steps % classical_every == 0 and self._classical_step != plant.steps:
                t_wait = clock()
                self._classical = yield from self._classical_command_iter()
                t0 += clock() - t_wait  # the classical time is counted by the command itself
                self._classical_step = plant.steps
                applied_cmd = None
            if applied_cmd is None:
                # Recomposed only when the classical command changed: the action is held over the step.
                applied_cmd = self._applied_command()
                plant.set_command(applied_cmd)
            tau = actuate()
            torque_sq += float(tau @ tau)
            t1 = clock()
            integrate()
            t2 = clock()
            if source is not None:
                t3 = t2
                source.step(plant)  # the sensors sample what this physics step left (as the harness)
                if source.deferred and source.has_reading:
                    t_wait = clock()
                    yield ESTIMATOR_DUE  # the batch's update is timed by its owner
                    t3 += clock() - t_wait
                t_est += clock() - t3
            t_ctrl += t1 - t0
            t_phys += t2 - t1
            if diverged_now():
                diverged = True
                break
        t0 = time.perf_counter()
        self.episode_step += 1
        if self._command_rng is not None and plant.data.time >= self._command_due_s - 1e-9:
            # A new command from now on (before this instant's classical command and observation); a new
            # EpisodeParams, so that a caller's (reset(params)) is never changed.
            cc = self.cfg.commands
            self.params = replace(self.params, command=cc.sample(self._command_rng))
            self._command_due_s += self._command_rng.uniform(*cc.resample_interval_s)
        info: dict = {}
        if self.controller is not None:
            info["qp_failures"] = int(self.controller.info().get("qp_failures", 0) or 0) - self._qp_failures0
        if diverged:
            obs_p, obs_c = self._last_obs
            terminated = True
            reward, terms = compute_reward_diverged(self.cfg)
        else:
            if self._classical_due():
                # The classical command of this instant is computed now, before the observation, so
                # the policy sees the q_des its residual will be added to (as ResidualPolicyController).
                t_wait = time.perf_counter()
                self._classical = yield from self._classical_command_iter()
                t0 += time.perf_counter() - t_wait
                self._classical_step = plant.steps
            state = self.observe()
            terminated = plant.fallen()
            values_p, values_c = self._observation_values(state, self.measured_state(state))
            obs_p = self.policy_group.compute(values_p, self.rng, self._policy_noise_level())
            obs_c = self.critic_group.compute(values_c)
            vw = self._velocity_window
            vw[:-1] = vw[1:].copy()
            vw[-1] = _planar_velocity(state)
            ctx = RewardContext(
                state=state,
                action=self.action,
                last_action=self.last_action,
                residual=self.residual,
                torque_sq=torque_sq / self.decimation,
                contact_slip_sq=self._contact_slip_sq(),
                point_contact=state.point_contact,
                terminated=terminated,
                base_height_target=self.base_height_target,
                tracking_sigma=self.cfg.rewards.tracking_sigma,
                velocity_window_mean=np.mean(self._velocity_window, axis=0),
                qd_prev=self._qd_prev,
                policy_dt=self.cfg.policy_dt,
                feet_touchdown_air_time=self._update_air_time(state),
                feet_air_time_target=self.cfg.rewards.feet_air_time_target,
                air_time_min_command=self.cfg.rewards.air_time_min_command,
                q_soft_min=self._q_soft_min,
                q_soft_max=self._q_soft_max,
                collision_count=None if self._collision_geoms is None else self._collision_count(),
            )
            reward, terms = compute_reward(ctx, self.cfg.rewards, self.cfg.policy_dt)
            self._qd_prev = state.qd_joints.copy()
        self._last_obs = (obs_p, obs_c)
        # Counted after this step's last classical call.
        info["controller_errors"], info["nonfinite_states"] = self.controller_errors, self.nonfinite_states
        truncated = (not terminated) and (self.episode_step >= self.max_episode_steps or self._controller_failed)
        self.episode_return += reward
        if terminated or truncated:
            info["episode"] = {
                "return": self.episode_return,
                "length_s": self.episode_step * self.cfg.policy_dt,
                "fell": float(terminated),
            }
        self.timing["physics_s"] += t_phys
        self.timing["estimator_s"] += t_est
        self.timing["actuator_s"] += t_ctrl
        self.timing["obs_reward_s"] += time.perf_counter() - t0
        return StepResult(obs_p, obs_c, reward, terms, terminated, truncated, info)

    def _classical_due(self) -> bool:
        return (
            self.controller is not None
            and self.plant.steps % self.ctrl_decimation == 0
            and self._classical_step != self.plant.steps
        )

    def _applied_command(self) -> JointCommand:
        """The mode's command (the plant applies the gain scales, latency and actuator law)."""
        cmd, self.residual = compose_command(
            self.mode,
            self._classical,
            self.action,
            self.cfg.action_scale,
            self.q_nominal,
            self.pd_kp,
            self.pd_kd,
            self.cfg.pure_rl_action_clip,
            self.cfg.residual_kp,
        )
        return cmd

    def _update_air_time(self, state: RobotState) -> np.ndarray:
        """Advance the feet's swing clocks by one policy step; returns (n_feet,) the air time [s] of each
        foot that touched down this step (0 for the others).

        As legged_gym's ``_reward_feet_air_time``: a foot counts as in contact if it is now or was at the
        last step (a one-step filter against contact flicker), a touchdown is the first contact after
        some air time, and the clock of a foot in contact restarts at 0.
        """
        contact = np.asarray(state.foot_contact, dtype=bool)
        contact_filt = contact | self._last_foot_contact
        self._last_foot_contact = contact.copy()
        first_contact = (self._air_time > 0.0) & contact_filt
        self._air_time += self.cfg.policy_dt
        touchdown = np.where(first_contact, self._air_time, 0.0)
        self._air_time[contact_filt] = 0.0
        return touchdown

    def _collision_count(self) -> int:
        """Number of the ``collision_bodies`` that touch the floor now (penetrating contacts)."""
        d, floor, geoms = self.data, self._floor_geom, self._collision_geoms
        touching: set[int] = set()
        for i in range(d.ncon):
            c = d.contact[i]
            if c.dist > 0.0:
                continue
            g1, g2 = int(c.geom1), int(c.geom2)
            other = g2 if g1 == floor else g1 if g2 == floor else -1
            if other >= 0 and geoms[other] >= 0:
                touching.add(int(geoms[other]))
        return len(touching)

    def _contact_slip_sq(self) -> np.ndarray:
        """(nc,) squared horizontal world speed of each contact site."""
        out = np.zeros(len(self._slip_sites))
        v = np.zeros(6)
        m, d, site_type = self.model, self.data, mujoco.mjtObj.mjOBJ_SITE
        for i, site in enumerate(self._slip_sites):
            # mj_objectVelocity returns [angular, linear]; flg_local=0: world-aligned frame.
            mujoco.mj_objectVelocity(m, d, site_type, site, v, 0)
            out[i] = v[3] ** 2 + v[4] ** 2
        return out


def collision_geom_bodies(model: mujoco.MjModel, pattern: str) -> np.ndarray:
    """(ngeom,) for each geom the id of its body if the body's name matches ``pattern`` (``re.search``),
    else -1: the geoms whose floor contacts the ``collision`` reward term counts, by body.

    Raises:
        ValueError: ``pattern`` matches no body of the model that has a colliding geom.
    """
    rx = re.compile(pattern)
    out = np.full(model.ngeom, -1, dtype=int)
    for g in range(model.ngeom):
        if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0:
            continue  # visual only
        body = int(model.geom_bodyid[g])
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body) or ""
        if rx.search(name):
            out[g] = body
    if not (out >= 0).any():
        raise ValueError(f"collision_bodies {pattern!r} matches no body with a colliding geom")
    return out


def _drive(gen: Generator, compute: Callable[[RobotState], JointCommand | Exception]):
    """Run a generator of :class:`ResidualEnvCore` to its return value, answering each state it yields
    with ``compute(state)``."""
    try:
        request = next(gen)
        while True:
            request = gen.send(compute(request))
    except StopIteration as stop:
        return stop.value


def _planar_velocity(state: RobotState) -> np.ndarray:
    """(vx, vy, wz) of the base in the base frame."""
    return np.array([state.v_base_body[0], state.v_base_body[1], state.w_base_body[2]])


def compute_reward_diverged(cfg: EnvCfg) -> tuple[float, dict[str, float]]:
    """Reward of a step whose physics diverged (:func:`rl_residual.rewards.compute_reward_diverged`)."""
    from rl_residual import rewards

    return rewards.compute_reward_diverged(cfg.rewards, cfg.policy_dt)
