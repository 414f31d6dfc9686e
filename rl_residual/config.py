"""Configuration of the residual-RL environment and of PPO training, as frozen dataclasses.

Everything is validated in ``__post_init__``; dictionaries appear only at the rsl_rl border
(:meth:`TrainCfg.to_rsl_rl`), in exported policy metadata (:func:`obs_terms_to_dicts`) and in run files
(``env_cfg.json``, ``ppo_cfg.json``), all read and written by :mod:`robots.dataclass_io`. The robot
defaults (:meth:`EnvCfg.for_robot`, :meth:`TrainCfg.for_robot`) are the ``env`` and ``train`` parts of
the robot's profile (:mod:`robots.profiles`).

Modes (see :data:`MODES`):

* ``hybrid``: ``q_target = q_des_classical + action_scale * clip(a, -1, 1)``; the classical
  ``qd_des``, ``tau_ff``, ``kp`` and ``kd`` are kept.
* ``pure_rl``: ``q_target = q_nominal + action_scale * a`` with PD only (the unitree_rl_gym recipe).
* ``classical``: the action is ignored; the classical command goes to the motors unchanged.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace

import numpy as np

from rl_residual.observations import OBS_TERMS
from rl_residual.rewards import REWARD_TERMS
from robots.dataclass_io import from_dict, to_dict
from robots.profiles import get_profile

__all__ = [
    "ALGORITHMS",
    "CLASSICAL_OBS_SOURCES",
    "CRITIC_OBS_SOURCES",
    "MODES",
    "POLICY_OBS_SOURCES",
    "REWARD_TERMS",
    "CommandCfg",
    "DomainRandCfg",
    "EnvCfg",
    "ObsTermCfg",
    "RewardCfg",
    "SacCfg",
    "TrainCfg",
    "obs_terms_from_dicts",
    "obs_terms_to_dicts",
    "validate_algorithm",
    "validate_mode",
]

MODES = ("hybrid", "pure_rl", "classical")

# The observation and reward terms are declared once, in their registries; the name lists here are
# views of them (validation and error messages).
#: Observation sources a policy may see (deployable: measured or known to the controller).
POLICY_OBS_SOURCES = tuple(n for n, t in OBS_TERMS.items() if not t.privileged and not t.needs_clock)
#: Sources that come from the classical controller (absent in ``pure_rl``, where it does not run).
CLASSICAL_OBS_SOURCES = tuple(n for n, t in OBS_TERMS.items() if t.needs_classical)
#: Every source of the environment: the policy ones, then the privileged ones, only for the critic
#: (simulation ground truth and randomised parameters).
CRITIC_OBS_SOURCES = (*POLICY_OBS_SOURCES, *(n for n, t in OBS_TERMS.items() if t.privileged and not t.needs_clock))


def validate_mode(mode: str) -> str:
    """Return ``mode`` if it is one of :data:`MODES`, else raise a ValueError listing them."""
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}; available modes: {', '.join(MODES)}")
    return mode


def _resolved_init_std(init_std: float | None, mode: str) -> float:
    """The policy's initial action std: ``init_std``, else 0.2 for a residual (it starts near the
    classical base) and 1.0 for pure RL; one place for PPO and SAC."""
    if init_std is not None:
        return init_std
    return 0.2 if validate_mode(mode) == "hybrid" else 1.0


def _symmetry_cfg(mirror_loss_coeff: float) -> dict | None:
    """rsl_rl's ``symmetry_cfg`` for a left-right mirror loss of this weight (None: no symmetry term); one
    place for PPO and SAC."""
    if mirror_loss_coeff == 0.0:
        return None
    return {
        "data_augmentation_func": "rl_residual.symmetry:mirror_augmentation",
        "use_data_augmentation": False,
        "use_mirror_loss": True,
        "mirror_loss_coeff": mirror_loss_coeff,
    }


def _check_range(name: str, r: tuple[float, float], lo: float = -math.inf, hi: float = math.inf) -> None:
    if len(r) != 2 or not r[0] <= r[1]:
        raise ValueError(f"{name} must be a (low, high) pair with low <= high, got {r}")
    if r[0] < lo or r[1] > hi:
        raise ValueError(f"{name} must lie in [{lo}, {hi}], got {r}")


@dataclass(frozen=True)
class ObsTermCfg:
    """One named observation term: ``clip(scale * (value + noise), -clip, clip)``, stacked over ``history``.

    Attributes:
        source: which quantity, a term of :data:`rl_residual.observations.OBS_TERMS` (one of
            :data:`CRITIC_OBS_SOURCES`); also the term's name.
        noise_std: standard deviation of the Gaussian noise added to the raw value at noise level 1,
            in the quantity's physical unit (rad, rad/s, ...). Only the policy group is noisy.
        scale: multiplies the (noisy) value; a float or one factor per component.
        clip: symmetric bound after scaling.
        history: number of policy steps stacked, newest first (1 = current only).
    """

    source: str
    noise_std: float = 0.0
    scale: float | tuple[float, ...] = 1.0
    clip: float = 100.0
    history: int = 1

    def __post_init__(self) -> None:
        if self.source in OBS_TERMS and OBS_TERMS[self.source].needs_clock:
            raise ValueError(
                f"observation source {self.source!r} needs a gait clock, which the residual-RL environment does not "
                f"have (external policies only); available sources: {', '.join(CRITIC_OBS_SOURCES)}"
            )
        if self.source not in CRITIC_OBS_SOURCES:
            raise ValueError(
                f"unknown observation source {self.source!r}; available sources: {', '.join(CRITIC_OBS_SOURCES)}"
            )
        if self.noise_std < 0.0 or not self.clip > 0.0 or self.history < 1:
            raise ValueError(f"observation term {self.source}: need noise_std >= 0, clip > 0, history >= 1")
        if isinstance(self.scale, list):
            object.__setattr__(self, "scale", tuple(float(s) for s in self.scale))

    @property
    def name(self) -> str:
        return self.source


def obs_terms_to_dicts(terms: tuple[ObsTermCfg, ...]) -> list[dict]:
    """Plain dicts (JSON / policy metadata)."""
    return [to_dict(t) for t in terms]


def obs_terms_from_dicts(items: list[dict], where: str = "observation terms") -> tuple[ObsTermCfg, ...]:
    """Inverse of :func:`obs_terms_to_dicts` (``where`` names the source in error messages)."""
    if not isinstance(items, list | tuple):
        raise ValueError(f"{where}: expected a list of observation terms, got {type(items).__name__}")
    return tuple(from_dict(ObsTermCfg, d, where=f"{where}[{i}]") for i, d in enumerate(items))


# unitree_rl_gym's noise levels and scales (ang_vel 0.25, dof_vel 0.05, commands 2/2/0.25).
_HISTORY = 3
DEFAULT_POLICY_TERMS: tuple[ObsTermCfg, ...] = (
    ObsTermCfg("ang_vel_body", noise_std=0.2, scale=0.25, history=_HISTORY),
    ObsTermCfg("projected_gravity", noise_std=0.05, history=_HISTORY),
    ObsTermCfg("command", scale=(2.0, 2.0, 0.25), history=_HISTORY),
    ObsTermCfg("joint_pos_rel", noise_std=0.01, history=_HISTORY),
    ObsTermCfg("joint_vel", noise_std=1.5, scale=0.05, history=_HISTORY),
    ObsTermCfg("last_action", history=_HISTORY),
    ObsTermCfg("classical_q_des_rel", history=_HISTORY),
    ObsTermCfg("gait_phase_sin", history=_HISTORY),
    ObsTermCfg("gait_phase_cos", history=_HISTORY),
    ObsTermCfg("contact_plan", history=_HISTORY),
)
# The critic sees the current, noiseless values of the policy terms plus privileged ones.
DEFAULT_CRITIC_TERMS: tuple[ObsTermCfg, ...] = (
    *(ObsTermCfg(t.source, scale=t.scale, clip=t.clip) for t in DEFAULT_POLICY_TERMS),
    ObsTermCfg("lin_vel_body", scale=2.0),
    ObsTermCfg("base_height"),
    ObsTermCfg("foot_contact"),
    ObsTermCfg("contact_forces"),  # already divided by m g
    ObsTermCfg("friction"),
    ObsTermCfg("payload"),
    ObsTermCfg("push_force"),  # already divided by m g
    ObsTermCfg("actuator_gains"),
)


@dataclass(frozen=True)
class CommandCfg:
    """Velocity command ranges, sampled once per episode (heading frame), or again every few seconds.

    Attributes:
        lin_vel_x, lin_vel_y: [m/s]. yaw_rate: [rad/s].
        standing_prob: probability of a zero command (the robot must also learn to stand).
        resample_interval_s: ``None`` (default): one command per episode. A ``(low, high)`` range [s]: a new
            command from the same distribution after each interval drawn from it (legged_gym: every
            10 s; mjlab: 3-8 s), from a stream spawned per episode (the episode draws stay as without it).
    """

    lin_vel_x: tuple[float, float] = (-0.5, 1.0)
    lin_vel_y: tuple[float, float] = (-0.3, 0.3)
    yaw_rate: tuple[float, float] = (-1.0, 1.0)
    standing_prob: float = 0.1
    resample_interval_s: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        _check_range("lin_vel_x", self.lin_vel_x)
        _check_range("lin_vel_y", self.lin_vel_y)
        _check_range("yaw_rate", self.yaw_rate)
        if not 0.0 <= self.standing_prob <= 1.0:
            raise ValueError(f"standing_prob must be in [0, 1], got {self.standing_prob}")
        if self.resample_interval_s is not None:
            _check_range("resample_interval_s", self.resample_interval_s, lo=1e-3)

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """(3,) one command (vx [m/s], vy [m/s], yaw rate [rad/s]): uniform in the ranges, zero with
        ``standing_prob`` (four draws from ``rng``, in this order)."""
        u = rng.uniform
        command = np.array([u(*self.lin_vel_x), u(*self.lin_vel_y), u(*self.yaw_rate)])
        if rng.uniform() < self.standing_prob:
            command[:] = 0.0
        return command

    @classmethod
    def fixed(cls, vx: float = 0.0, vy: float = 0.0, yaw_rate: float = 0.0) -> CommandCfg:
        """Always the same command."""
        return cls((vx, vx), (vy, vy), (yaw_rate, yaw_rate), standing_prob=0.0)


@dataclass(frozen=True)
class DomainRandCfg:
    """Per-episode domain randomisation (uniform ranges).

    Attributes:
        friction: floor/foot sliding friction coefficient; ``None`` keeps the robot's nominal one.
        payload_kg: mass added to the base [kg] (negative removes mass).
        payload_com_m: half-width of the box, centred on the base CoM, in which the payload sits [m].
        motor_strength, kp_scale, kd_scale: actuator torque and gain scales.
        latency_s: command-to-actuator delay [s] (rounded to physics steps).
        obs_noise: noise level multiplying every term's ``noise_std`` (and the classical controller's
            :data:`robots.sim.OBS_NOISE_STD`).
        push_interval_s: time between pushes [s]. push_duration_s: push length [s].
        push_delta_v: base velocity change a push would cause on the whole robot [m/s] (force =
            total mass * delta_v / duration, horizontal, random direction in the heading frame).
        joint_damping: viscous damping added to every joint [N m s/rad]; ``None``: none.
        joint_friction: dry friction (MuJoCo frictionloss) added to every joint [N m]; ``None``: none.
        armature_scale: rotor armature factor; ``None``: nominal.
        link_mass_scale: every link's mass and inertia times a factor in ``1 +- s`` per link, ``s`` drawn
            from this range (the per-link factors from a drawn seed); ``None``: nominal.
        com_offset_m: magnitude of the base CoM offset [m], random direction; ``None``: none.
        contact_timeconst_s: contact time constant (MuJoCo solref) [s]; ``None``: the model's.

    The plant-model ranges default to ``None`` and are drawn only when set (after every other draw), so
    configs without them draw exactly the same episodes as before they existed.
    """

    friction: tuple[float, float] | None = (0.3, 1.25)
    payload_kg: tuple[float, float] = (-1.0, 3.0)
    payload_com_m: tuple[float, float, float] = (0.05, 0.03, 0.02)
    motor_strength: tuple[float, float] = (0.9, 1.1)
    kp_scale: tuple[float, float] = (0.9, 1.1)
    kd_scale: tuple[float, float] = (0.9, 1.1)
    latency_s: tuple[float, float] = (0.0, 0.02)
    obs_noise: tuple[float, float] = (0.5, 1.5)
    push_interval_s: tuple[float, float] = (4.0, 8.0)
    push_duration_s: tuple[float, float] = (0.05, 0.2)
    push_delta_v: tuple[float, float] = (0.0, 0.8)
    pushes: bool = True
    joint_damping: tuple[float, float] | None = None
    joint_friction: tuple[float, float] | None = None
    armature_scale: tuple[float, float] | None = None
    link_mass_scale: tuple[float, float] | None = None
    com_offset_m: tuple[float, float] | None = None
    contact_timeconst_s: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.friction is not None:
            _check_range("friction", self.friction, lo=1e-3)
        _check_range("payload_kg", self.payload_kg)
        _check_range("motor_strength", self.motor_strength, lo=1e-3)
        _check_range("kp_scale", self.kp_scale, lo=0.0)
        _check_range("kd_scale", self.kd_scale, lo=0.0)
        _check_range("latency_s", self.latency_s, lo=0.0)
        _check_range("obs_noise", self.obs_noise, lo=0.0)
        _check_range("push_interval_s", self.push_interval_s, lo=1e-3)
        _check_range("push_duration_s", self.push_duration_s, lo=1e-3)
        _check_range("push_delta_v", self.push_delta_v, lo=0.0)
        for name, lo, hi in (
            ("joint_damping", 0.0, math.inf),
            ("joint_friction", 0.0, math.inf),
            ("armature_scale", 0.0, math.inf),
            ("link_mass_scale", 0.0, 0.99),
            ("com_offset_m", 0.0, math.inf),
            ("contact_timeconst_s", 1e-3, math.inf),
        ):
            if getattr(self, name) is not None:
                _check_range(name, getattr(self, name), lo=lo, hi=hi)
        if len(self.payload_com_m) != 3 or min(self.payload_com_m) < 0.0:
            raise ValueError(f"payload_com_m must be three non-negative half-widths, got {self.payload_com_m}")

    @classmethod
    def nominal(cls) -> DomainRandCfg:
        """No randomisation at all: nominal physics, no noise, no pushes (tests, evaluation)."""
        return cls(
            friction=None,
            payload_kg=(0.0, 0.0),
            payload_com_m=(0.0, 0.0, 0.0),
            motor_strength=(1.0, 1.0),
            kp_scale=(1.0, 1.0),
            kd_scale=(1.0, 1.0),
            latency_s=(0.0, 0.0),
            obs_noise=(0.0, 0.0),
            pushes=False,
        )


#: The default weight of every registered reward term that is in the defaults, in registry order.
_DEFAULT_WEIGHTS: tuple[tuple[str, float], ...] = tuple(
    (name, t.weight) for name, t in REWARD_TERMS.items() if t.in_defaults
)


@dataclass(frozen=True)
class RewardCfg:
    """Reward = sum over terms of ``weight * raw_term * policy_dt`` (legged_gym / Isaac Lab convention).

    Attributes:
        weights: (term name, weight) pairs, summed in this order; names from
            :data:`rl_residual.rewards.REWARD_TERMS` (default: every term at its registered default
            weight). A term with weight 0 is still logged (as 0) so that runs stay comparable; a term
            not listed is not computed.
        tracking_sigma: width of the exp kernels of velocity tracking [(m/s)^2].
        base_height_target: [m]; ``None`` = the robot's nominal standing height.
        oscillation_window_s: trailing window of the ``*_oscillation`` terms [s] (one trot cycle:
            an oscillation at the gait frequency averages out of the window mean).
        only_positive_rewards: legged_gym's clip: the step's reward is the sum of the terms but
            ``termination`` clipped at 0, plus ``termination`` (pure-RL stage configs; off by default).
        feet_air_time_target: [s] swing time beyond which ``feet_air_time`` pays (legged_gym 0.5).
        air_time_min_command: [m/s] ``|v_xy_cmd|`` at or below which ``feet_air_time`` is 0.
        soft_dof_pos_limit: fraction of each joint's range, centred on its middle, inside which
            ``dof_pos_limits`` is 0 (legged_gym 0.9).
        collision_bodies: regular expression of the MuJoCo body names whose floor contacts
            ``collision`` counts (Go2 stage configs: ``_(thigh|calf)$``); ``None``: none counted.
    """

    weights: tuple[tuple[str, float], ...] = _DEFAULT_WEIGHTS
    tracking_sigma: float = 0.25
    base_height_target: float | None = None
    oscillation_window_s: float = 0.5
    only_positive_rewards: bool = False
    feet_air_time_target: float = 0.5
    air_time_min_command: float = 0.1
    soft_dof_pos_limit: float = 0.9
    collision_bodies: str | None = None

    def __post_init__(self) -> None:
        names = [n for n, _ in self.weights]
        unknown = sorted(set(names) - set(REWARD_TERMS))
        if unknown:
            raise ValueError(f"unknown reward terms {unknown}; available terms: {', '.join(REWARD_TERMS)}")
        if len(set(names)) != len(names):
            raise ValueError(f"reward terms listed twice: {names}")
        if not self.tracking_sigma > 0.0:
            raise ValueError(f"tracking_sigma must be positive, got {self.tracking_sigma}")
        if not self.oscillation_window_s > 0.0:
            raise ValueError(f"oscillation_window_s must be positive, got {self.oscillation_window_s}")
        if not 0.0 < self.soft_dof_pos_limit <= 1.0:
            raise ValueError(f"soft_dof_pos_limit must be in (0, 1], got {self.soft_dof_pos_limit}")
        if self.feet_air_time_target < 0.0 or self.air_time_min_command < 0.0:
            raise ValueError("feet_air_time_target and air_time_min_command must be >= 0")
        if self.collision_bodies is not None:
            try:
                re.compile(self.collision_bodies)
            except (re.error, TypeError) as e:
                raise ValueError(f"collision_bodies is not a regular expression: {self.collision_bodies!r}") from e

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.weights)

    def with_weights(self, **weights: float) -> RewardCfg:
        """A copy with some weights changed (or added)."""
        merged = dict(self.weights)
        merged.update(weights)
        return replace(self, weights=tuple(merged.items()))


@dataclass(frozen=True)
class EnvCfg:
    """The residual-RL environment.

    Attributes:
        policy_dt: policy period [s] (50 Hz); a multiple of the physics dt.
        episode_length_s: time limit [s] (a time-out, bootstrapped by PPO).
        action_scale: [rad] per unit action (hybrid: residual scale; pure_rl: offset scale).
        pure_rl_action_clip: bound on pure_rl actions (hybrid actions are always clipped to [-1, 1]).
        pure_rl_kp, pure_rl_kd: PD gains of pure_rl; ``None`` = the robot's defaults.
        residual_kp: hybrid: stiffness [Nm/rad] through which the residual acts (see
            :func:`rl_residual.core.compose_command`); ``None`` = the classical command's ``kp``.
        residual_joints: hybrid: regular expression of the joints the residual drives (the action of
            the others is zeroed, so it neither acts nor appears in ``last_action``); ``None`` = all.
        init_joint_noise: half-width of the uniform noise on the initial joint angles [rad].
        init_base_vel: half-width of the uniform initial base linear velocity [m/s].
        policy_terms / critic_terms: observation terms of the two groups (``None`` = defaults; the
            classical sources are dropped in ``pure_rl``, where no classical controller runs).
        commands, domain_rand, rewards: see their classes.
        plant_mjcf: path of another MuJoCo model of the robot to use as the plant (``hwbc train
            --plant-mjcf``; :meth:`robots.plant_model.PlantModel.from_mjcf`), ``None`` = the robot's
            own scene. The domain randomisation perturbs that model.
        state: where the policy's observations and the classical base's state come from: ``estimated``
            (default; :class:`robots.sensors.Sensors` and the ``estimation`` filter, as on the robot: base
            linear velocity from the filter, angular velocity and gravity from the IMU model, joints from
            the encoder model; the domain randomisation's ``obs_noise`` goes into the raw sensors, the
            terms' ``noise_std`` are then not added on top) or ``truth`` (the simulator's state, with the
            terms' noise). The critic and the reward always read the true state.
        sensors: the sensor preset of an estimated state (``ideal`` or ``realistic``).
        sensor_rate_hz: the sample rate of the sensors, and so of the state estimator, of an estimated
            state [Hz], over the preset's (``None``: the preset's, 500 Hz realistic; the physics rate
            ideal). A lower rate costs proportionally less (the filter runs once per sample) and
            estimates worse (see ``docs/results/estimation.md``); off by default.
        estimator: with an estimated state, whether the state estimator (the Kalman filter of the base
            position and linear velocity) runs. ``False`` (``pure_rl`` only, no ``lin_vel_estimated``
            policy term): the policy reads the sensors directly (IMU angular velocity and orientation,
            joint encoders, contact flags), one reading per policy step with the statistics of the
            sensor-rate reading the estimated path gives it (:mod:`rl_residual.sensor_state`); about half
            the ``pure_rl`` env's CPU. The observation layout is the same either way.
    """

    policy_dt: float = 0.02
    episode_length_s: float = 20.0
    action_scale: float = 0.25
    pure_rl_action_clip: float = 100.0
    pure_rl_kp: float | None = None
    pure_rl_kd: float | None = None
    residual_kp: float | None = None
    residual_joints: str | None = None
    init_joint_noise: float = 0.05
    init_base_vel: float = 0.1
    policy_terms: tuple[ObsTermCfg, ...] = DEFAULT_POLICY_TERMS
    critic_terms: tuple[ObsTermCfg, ...] = DEFAULT_CRITIC_TERMS
    commands: CommandCfg = field(default_factory=CommandCfg)
    domain_rand: DomainRandCfg = field(default_factory=DomainRandCfg)
    rewards: RewardCfg = field(default_factory=RewardCfg)
    plant_mjcf: str | None = None
    state: str = "estimated"
    sensors: str = "realistic"
    sensor_rate_hz: float | None = None
    estimator: bool = True

    def __post_init__(self) -> None:
        if self.plant_mjcf is not None and not isinstance(self.plant_mjcf, str):
            raise ValueError(f"plant_mjcf must be a path string (or None), got {self.plant_mjcf!r}")
        if self.state not in ("truth", "estimated"):
            raise ValueError(f"unknown state source {self.state!r}; available: truth, estimated")
        if self.sensors not in ("ideal", "realistic"):
            raise ValueError(f"unknown sensor preset {self.sensors!r}; available: ideal, realistic")
        if self.sensor_rate_hz is not None and not (math.isfinite(self.sensor_rate_hz) and self.sensor_rate_hz > 0):
            raise ValueError(f"sensor_rate_hz must be a positive number of Hz (or None), got {self.sensor_rate_hz!r}")
        if not self.policy_dt > 0.0 or not self.episode_length_s >= self.policy_dt:
            raise ValueError(f"need policy_dt > 0 and episode_length_s >= policy_dt, got {self}")
        if not self.action_scale > 0.0 or not self.pure_rl_action_clip > 0.0:
            raise ValueError("action_scale and pure_rl_action_clip must be positive")
        if self.residual_kp is not None and not self.residual_kp >= 0.0:
            raise ValueError(f"residual_kp must be >= 0 (or None), got {self.residual_kp}")
        if self.residual_joints is not None:
            if not isinstance(self.residual_joints, str):
                raise ValueError(
                    f"residual_joints must be one regular expression over joint names (e.g. '.*_(thigh|calf)_joint'), "
                    f"got {type(self.residual_joints).__name__} {self.residual_joints!r}"
                )
            try:
                re.compile(self.residual_joints)
            except re.error as e:
                raise ValueError(f"residual_joints is not a regular expression: {self.residual_joints!r} ({e})") from e
        if self.init_joint_noise < 0.0 or self.init_base_vel < 0.0:
            raise ValueError("initial-state noise must be >= 0")
        for group, terms in (("policy", self.policy_terms), ("critic", self.critic_terms)):
            names = [t.name for t in terms]
            if not names:
                raise ValueError(f"the {group} observation group has no terms")
            if len(set(names)) != len(names):
                raise ValueError(f"{group} observation terms listed twice: {names}")
        privileged = sorted(t.source for t in self.policy_terms if OBS_TERMS[t.source].privileged)
        if privileged:
            raise ValueError(f"privileged sources {privileged} cannot be policy observations (critic only)")
        if self.state == "truth" and any(t.source == "lin_vel_estimated" for t in self.policy_terms):
            # On the true state it would be the true velocity, which no sensor of the robot measures.
            raise ValueError("the policy term lin_vel_estimated needs state 'estimated' (on 'truth' it is the truth)")
        if not isinstance(self.estimator, bool):
            raise ValueError(f"estimator must be true or false, got {self.estimator!r}")
        if not self.estimator:
            if self.state != "estimated":
                raise ValueError("estimator false is for state 'estimated' (the true state runs no estimator)")
            if any(t.source == "lin_vel_estimated" for t in self.policy_terms):
                raise ValueError("the policy term lin_vel_estimated needs the state estimator (estimator true)")

    def terms_for(self, group: str, mode: str) -> tuple[ObsTermCfg, ...]:
        """The terms of ``group`` ("policy" or "critic") in ``mode`` (classical sources dropped in pure_rl)."""
        validate_mode(mode)
        terms = {"policy": self.policy_terms, "critic": self.critic_terms}[group]
        if mode == "pure_rl":
            terms = tuple(t for t in terms if t.source not in CLASSICAL_OBS_SOURCES)
        return terms

    def to_dict(self) -> dict:
        """Plain dict (dumped by the rsl_rl logger, written next to checkpoints)."""
        return to_dict(self)

    @classmethod
    def from_dict(cls, d: dict, where: str = "env_cfg") -> EnvCfg:
        """Inverse of :meth:`to_dict` (e.g. a run's ``env_cfg.json``); missing keys keep the defaults.

        Raises:
            ValueError: unknown keys (at any level) or invalid values; the message names ``where`` and
                the key path.
        """
        return from_dict(cls, d, where=where)

    @classmethod
    def for_robot(cls, name: str) -> EnvCfg:
        """The training config of a robot: the ``env`` part of its profile (:mod:`robots.profiles`; Go2:
        20 Nm/rad residual stiffness, friction from 0.25; G1: leg-only residual, narrower command and
        randomisation ranges) over the defaults."""
        return from_dict(cls, get_profile(name).env, where=f"robot profile {name!r} env")


@dataclass(frozen=True)
class TrainCfg:
    """PPO (rsl_rl ``OnPolicyRunner``, rsl-rl-lib 6.1) settings.

    Attributes:
        num_steps_per_env: rollout length per iteration. save_interval: iterations between checkpoints.
        hidden_dims: actor and critic MLP sizes. activation: MLP activation.
        init_std: initial action std in action units (a hybrid's residual std is
            ``init_std * action_scale`` rad); ``None`` = 0.2 in hybrid (start near the classical
            controller), 1.0 in pure_rl (unitree_rl_gym).
        zero_init_residual: zero the last actor layer in hybrid so the initial mean residual is 0
            (Residual Policy Learning, Silver et al. 2018): training starts *as* the classical controller.
        obs_normalization: running mean/std normaliser on actor and critic inputs (exported with the actor).
        mirror_loss_coeff: weight of rsl_rl's left-right mirror loss ``|pi(M o) - M pi(o)|^2`` on the
            actor's mean action (:mod:`rl_residual.symmetry`); 0 = off.
        The remaining fields are PPO's, with legged_gym's values.
    """

    num_steps_per_env: int = 24
    save_interval: int = 50
    hidden_dims: tuple[int, ...] = (512, 256, 128)
    activation: str = "elu"
    init_std: float | None = None
    zero_init_residual: bool = True
    obs_normalization: bool = True
    mirror_loss_coeff: float = 0.0
    learning_rate: float = 1e-3
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    clip_param: float = 0.2
    entropy_coef: float = 0.01
    value_loss_coef: float = 1.0
    gamma: float = 0.99
    lam: float = 0.95
    desired_kl: float = 0.01
    max_grad_norm: float = 1.0
    schedule: str = "adaptive"
    experiment_name: str = "residual"

    def __post_init__(self) -> None:
        if self.num_steps_per_env < 1 or self.save_interval < 1 or self.num_mini_batches < 1:
            raise ValueError("num_steps_per_env, save_interval and num_mini_batches must be >= 1")
        if not self.hidden_dims or min(self.hidden_dims) < 1:
            raise ValueError(f"hidden_dims must be positive sizes, got {self.hidden_dims}")
        if self.init_std is not None and not self.init_std > 0.0:
            raise ValueError(f"init_std must be positive, got {self.init_std}")
        if not self.mirror_loss_coeff >= 0.0:
            raise ValueError(f"mirror_loss_coeff must be >= 0, got {self.mirror_loss_coeff}")
        if self.schedule not in ("adaptive", "fixed"):
            raise ValueError(f"schedule must be 'adaptive' or 'fixed', got {self.schedule!r}")

    @classmethod
    def for_robot(cls, name: str) -> TrainCfg:
        """The training config of a robot: the ``train`` part of its profile (:mod:`robots.profiles`; G1:
        initial residual std 0.1) over the defaults."""
        return from_dict(cls, get_profile(name).train, where=f"robot profile {name!r} train")

    def to_dict(self) -> dict:
        """Plain-JSON form (a run's ``ppo_cfg.json``); :meth:`from_dict` reads it back."""
        return to_dict(self)

    @classmethod
    def from_dict(cls, d: dict, base: TrainCfg | None = None, where: str = "train_cfg") -> TrainCfg:
        """A config from field names (e.g. ``{"entropy_coef": 0.0}``), the other fields from ``base``
        (default: the defaults).

        Raises:
            ValueError: unknown keys or invalid values; the message names ``where`` and the key.
        """
        return from_dict(cls, d, where=where, base=base)

    def resolved_init_std(self, mode: str) -> float:
        return _resolved_init_std(self.init_std, mode)

    def to_rsl_rl(self, mode: str) -> dict:
        """The ``train_cfg`` dict of rsl_rl's ``OnPolicyRunner`` (a fresh dict each call: rsl_rl mutates it)."""
        model = {
            "class_name": "MLPModel",
            "hidden_dims": list(self.hidden_dims),
            "activation": self.activation,
            "obs_normalization": self.obs_normalization,
        }
        return {
            "num_steps_per_env": self.num_steps_per_env,
            "save_interval": self.save_interval,
            # rsl_rl observation *sets* ("actor", "critic") -> env observation *groups*.
            "obs_groups": {"actor": ["policy"], "critic": ["critic"]},
            "run_name": f"{self.experiment_name}_{mode}",
            "check_for_nan": True,
            "logger": "tensorboard",
            "algorithm": {
                "class_name": "PPO",
                "learning_rate": self.learning_rate,
                "num_learning_epochs": self.num_learning_epochs,
                "num_mini_batches": self.num_mini_batches,
                "clip_param": self.clip_param,
                "entropy_coef": self.entropy_coef,
                "value_loss_coef": self.value_loss_coef,
                "use_clipped_value_loss": True,
                "gamma": self.gamma,
                "lam": self.lam,
                "desired_kl": self.desired_kl,
                "max_grad_norm": self.max_grad_norm,
                "schedule": self.schedule,
                "symmetry_cfg": _symmetry_cfg(self.mirror_loss_coeff),
            },
            "actor": {
                **model,
                "distribution_cfg": {
                    "class_name": "GaussianDistribution",
                    "init_std": self.resolved_init_std(mode),
                    "std_type": "scalar",
                },
            },
            "critic": dict(model),
        }


#: ``hwbc train --algorithm`` choices: rsl_rl's on-policy PPO and off-policy SAC.
ALGORITHMS = ("ppo", "sac")


def validate_algorithm(name: str) -> str:
    """``name`` if it is one of :data:`ALGORITHMS`, else a ValueError naming the valid ones."""
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; available algorithms: {', '.join(ALGORITHMS)}")
    return name


@dataclass(frozen=True)
class SacCfg:
    """SAC (rsl_rl ``OffPolicyRunner`` + ``SAC``, rsl-rl-lib 6.1) settings, the off-policy twin of :class:`TrainCfg`.

    An iteration is ``num_steps_per_env`` steps of every environment (as in PPO, so iteration counts and
    sample budgets compare), then ``num_updates`` gradient steps on minibatches of ``batch_size``
    transitions drawn from the replay buffer.

    Attributes:
        num_steps_per_env, save_interval, hidden_dims, activation, obs_normalization, mirror_loss_coeff,
            zero_init_residual: as in :class:`TrainCfg` (``hidden_dims`` is the actor's: the same as PPO's
            so that a PPO actor's weights carry over, :func:`rl_residual.training.ppo_actor_to_sac`).
        critic_hidden_dims: MLP sizes of each of the ``num_critics`` Q networks (``QMLPModel``).
        init_std: initial std of the Gaussian *before* the tanh squash, in action units; ``None`` = 0.2 in
            hybrid, 1.0 in pure_rl (PPO's). The std is state dependent in SAC and follows the entropy target.
        action_bound: the squashed action lies in ``[-action_bound, action_bound]``; ``None`` = 1.0 in
            hybrid (the environment clips a residual to [-1, 1] anyway, :mod:`rl_residual.config`), 4.0 in
            pure_rl (4 x ``action_scale`` about the nominal posture).
        num_warmup_transitions: replay transitions collected before the first update. A hybrid residual
            (and any loaded actor) explores with its own policy from the start, not rsl_rl's uniform
            warm-up actions, which would be random +-1 residuals: training starts *at* the classical base.
        replay_buffer_capacity: transitions kept (all environments; ~4 kB each for the Go2 observations).
        The remaining fields are rsl_rl ``SAC``'s (its FlashSAC-style defaults, smaller batches for a CPU):
        ``target_entropy_std`` sets the entropy target as that of a Gaussian of this std per action.
    """

    num_steps_per_env: int = 24
    save_interval: int = 50
    hidden_dims: tuple[int, ...] = (512, 256, 128)
    critic_hidden_dims: tuple[int, ...] = (512, 256, 128)
    activation: str = "elu"
    init_std: float | None = None
    action_bound: float | None = None
    zero_init_residual: bool = True
    obs_normalization: bool = True
    mirror_loss_coeff: float = 0.0
    num_critics: int = 2
    num_updates: int = 8
    batch_size: int = 1024
    num_return_steps: int = 3
    gamma: float = 0.99
    tau: float = 0.01
    actor_update_interval: int = 2
    num_warmup_transitions: int = 5000
    replay_buffer_capacity: int = 200_000
    actor_learning_rate: float = 3e-4
    critic_learning_rate: float = 3e-4
    alpha_learning_rate: float = 3e-4
    max_grad_norm: float | None = 1.0
    init_alpha: float = 0.01
    target_entropy_std: float = 0.15
    critic_loss_type: str = "categorical"
    num_bins: int = 101
    value_range: tuple[float, float] = (-5.0, 5.0)
    reward_normalization: bool = True
    exploration_type: str = "held"
    experiment_name: str = "residual"

    def __post_init__(self) -> None:
        ints = ("num_steps_per_env", "save_interval", "num_updates", "batch_size", "num_return_steps")
        if min(getattr(self, k) for k in (*ints, "actor_update_interval")) < 1:
            raise ValueError(f"{', '.join(ints)} and actor_update_interval must be >= 1")
        if self.num_critics < 2:
            raise ValueError(f"SAC needs num_critics >= 2 (the clipped double-Q target), got {self.num_critics}")
        for name in ("hidden_dims", "critic_hidden_dims"):
            dims = getattr(self, name)
            if not dims or min(dims) < 1:
                raise ValueError(f"{name} must be positive sizes, got {dims}")
        for name in ("init_std", "action_bound"):
            v = getattr(self, name)
            if v is not None and not v > 0.0:
                raise ValueError(f"{name} must be positive, got {v}")
        positive = ("actor_learning_rate", "critic_learning_rate", "alpha_learning_rate", "init_alpha")
        for name in (*positive, "target_entropy_std"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if not 0.0 < self.gamma < 1.0 or not 0.0 < self.tau <= 1.0:
            raise ValueError(f"gamma must be in (0, 1) and tau in (0, 1], got {self.gamma}, {self.tau}")
        if not self.mirror_loss_coeff >= 0.0:
            raise ValueError(f"mirror_loss_coeff must be >= 0, got {self.mirror_loss_coeff}")
        if self.num_warmup_transitions < 0 or self.replay_buffer_capacity < 1:
            raise ValueError("num_warmup_transitions must be >= 0 and replay_buffer_capacity >= 1")
        if self.critic_loss_type not in ("categorical", "mse"):
            raise ValueError(f"critic_loss_type must be 'categorical' or 'mse', got {self.critic_loss_type!r}")
        if self.exploration_type not in ("held", "gaussian"):
            raise ValueError(f"exploration_type must be 'held' or 'gaussian', got {self.exploration_type!r}")
        _check_range("value_range", self.value_range)
        if self.num_bins < 2:
            raise ValueError(f"num_bins must be >= 2, got {self.num_bins}")

    @classmethod
    def for_robot(cls, name: str) -> SacCfg:
        """The robot's SAC config: the keys of its profile's ``train`` part that SAC shares with PPO
        (e.g. G1's ``init_std``) over the defaults; PPO-only keys do not apply."""
        train = {k: v for k, v in get_profile(name).train.items() if k in cls.__dataclass_fields__}
        return from_dict(cls, train, where=f"robot profile {name!r} train")

    def to_dict(self) -> dict:
        """Plain-JSON form (a SAC run's ``sac_cfg.json``); :meth:`from_dict` reads it back."""
        return to_dict(self)

    @classmethod
    def from_dict(cls, d: dict, base: SacCfg | None = None, where: str = "train_cfg") -> SacCfg:
        """A config from field names, the other fields from ``base`` (default: the defaults).

        Raises:
            ValueError: unknown keys or invalid values; the message names ``where`` and the key.
        """
        return from_dict(cls, d, where=where, base=base)

    def resolved_init_std(self, mode: str) -> float:
        return _resolved_init_std(self.init_std, mode)

    def resolved_action_bound(self, mode: str) -> float:
        if self.action_bound is not None:
            return self.action_bound
        return 1.0 if validate_mode(mode) == "hybrid" else 4.0

    def to_rsl_rl(self, mode: str) -> dict:
        """The ``train_cfg`` dict of rsl_rl's ``OffPolicyRunner`` (a fresh dict each call: rsl_rl mutates it)."""
        bound = self.resolved_action_bound(mode)
        return {
            "num_steps_per_env": self.num_steps_per_env,
            "save_interval": self.save_interval,
            "obs_groups": {"actor": ["policy"], "critic": ["critic"]},
            "run_name": f"{self.experiment_name}_{mode}_sac",
            "check_for_nan": True,
            "logger": "tensorboard",
            "algorithm": {
                "class_name": "SAC",
                "num_critics": self.num_critics,
                "num_updates": self.num_updates,
                "batch_size": self.batch_size,
                "num_return_steps": self.num_return_steps,
                "gamma": self.gamma,
                "tau": self.tau,
                "actor_update_interval": self.actor_update_interval,
                "num_warmup_transitions": self.num_warmup_transitions,
                "replay_buffer_capacity": self.replay_buffer_capacity,
                "actor_learning_rate": self.actor_learning_rate,
                "critic_learning_rate": self.critic_learning_rate,
                "alpha_learning_rate": self.alpha_learning_rate,
                "max_grad_norm": self.max_grad_norm,
                "init_alpha": self.init_alpha,
                "target_entropy_std": self.target_entropy_std,
                "critic_loss_type": self.critic_loss_type,
                "num_bins": self.num_bins,
                "value_range": list(self.value_range),
                "reward_normalization": self.reward_normalization,
                "exploration_type": self.exploration_type,
                "symmetry_cfg": _symmetry_cfg(self.mirror_loss_coeff),
            },
            "actor": {
                "class_name": "MLPModel",
                "hidden_dims": list(self.hidden_dims),
                "activation": self.activation,
                "obs_normalization": self.obs_normalization,
                "distribution_cfg": {
                    "class_name": "SquashedGaussianDistribution",
                    "init_std": self.resolved_init_std(mode),
                    "action_range": [-bound, bound],
                },
            },
            "critic": {
                "class_name": "QMLPModel",
                "hidden_dims": list(self.critic_hidden_dims),
                "activation": self.activation,
                "obs_normalization": self.obs_normalization,
            },
        }
