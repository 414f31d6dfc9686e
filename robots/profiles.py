"""Robot profiles: everything robot-specific beyond the model, as data found by robot name.

A :class:`RobotProfile` holds the robot's :class:`~robots.config.RobotConfig` (URDF, contacts, nominal
pose, PD gains, fall thresholds) and, as plain nested dicts, the partial configs of the layers above
``robots`` (which ``robots`` cannot import: ``robots <- mpc <- wbc <- rl_residual <- hwbc``). Each
layer reads its part with its own typed loader (:func:`robots.dataclass_io.from_dict`), so a wrong key
in a profile fails with the valid keys listed:

* ``classical``: a partial ``ClassicalConfig``, read by ``wbc.default_classical_config``;
* ``training_base``: ``control_dt`` and ``mpc_every`` of the faster RL training base
  (``rl_residual.core.rl_classical_factory``, ``classical_100hz``); empty: the default rates, and
  ``classical_100hz`` is refused;
* ``env``, ``train``: partial ``EnvCfg`` / ``TrainCfg`` (``rl_residual.EnvCfg/TrainCfg.for_robot``);
* ``scenario_scaling``: ``RobotScaling`` fields (``hwbc.scenarios.robot_scaling``);
* ``external_policy_spec``: the default policy YAML of the ``external`` controller
  (``hwbc.external_policy.external_factory``);
* ``sensors``: ``SensorModel`` fields over its defaults (``robots.sensors.sensor_model``: the IMU,
  encoder and contact characteristics of the ``realistic`` preset);
* ``modes``: a partial ``wbc.modes.ModesConfig`` (named poses such as ``lying``, the ruckig velocity,
  acceleration and jerk limits of the stand-up / sit-down transitions, their gains).

Values that depend on the model are written in a small vocabulary that the reading layer resolves
(``classical``): ``base_height_offset_m`` (commanded base height = nominal + offset [m]),
``mpc.f_max_per_weight`` (MPC ``f_max`` = this times ``m g``), ``wbc.posture_joint_weights`` as a
``((joint regex, weight), ...)`` table (first match wins, like the PD gain tables), ``contact_mu`` (the
friction coefficient of both the MPC's and the WBC's pyramids, one place for both); the other ``mpc``
keys are ``MPCConfig`` fields over ``MPCConfig.for_robot(robot, foot_load_ratio)``.

A profile may inherit: ``RobotProfile("go2_heavy", based_on="go2", robot_overrides={...})`` takes the
parent's robot config (renamed, with ``robot_overrides`` applied) and deep-merges its own dicts over
the parent's. :func:`register_profile` adds a profile (and its robot to :data:`robots.config.ROBOTS`)
at runtime. Adding a robot = its ``RobotConfig`` and its profile, both in this package.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace

from robots.config import G1, GO2, ROBOTS, RobotConfig
from robots.dataclass_io import from_dict

__all__ = [
    "PROFILES",
    "RobotProfile",
    "available_profiles",
    "get_profile",
    "merge_dicts",
    "register_profile",
    "unregister_profile",
]


@dataclass(frozen=True)
class RobotProfile:
    """The robot-specific data of one robot (see the module docstring for who reads which field).

    Attributes:
        name: registry name (also the name of the robot config it registers).
        robot: the robot config; ``None`` with ``based_on``: the parent's, renamed.
        based_on: name of a registered profile to inherit from.
        robot_overrides: ``RobotConfig`` fields changed from ``robot`` (or the parent's), e.g.
            ``{"link_mass_scale": (("base", 1.1),)}``.
        classical, training_base, env, train, scenario_scaling, sensors, modes: partial configs (nested dicts).
        external_policy_spec: default external-policy YAML (or bundled name) for the ``external``
            controller; ``None``: none (inherited from the parent when ``None``).
    """

    name: str
    robot: RobotConfig | None = None
    based_on: str | None = None
    robot_overrides: dict[str, object] = field(default_factory=dict)
    classical: dict[str, object] = field(default_factory=dict)
    training_base: dict[str, object] = field(default_factory=dict)
    env: dict[str, object] = field(default_factory=dict)
    train: dict[str, object] = field(default_factory=dict)
    scenario_scaling: dict[str, object] = field(default_factory=dict)
    external_policy_spec: str | None = None
    sensors: dict[str, object] = field(default_factory=dict)
    modes: dict[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.name or self.name != self.name.lower():
            raise ValueError(f"profile name must be a non-empty lower-case string, got {self.name!r}")
        if (self.robot is None) == (self.based_on is None):
            raise ValueError(f"profile {self.name!r}: give exactly one of robot= and based_on=")


def merge_dicts(parent: Mapping, child: Mapping) -> dict:
    """``child`` over ``parent``; nested mappings merged key by key, any other value replaced."""
    out = dict(parent)
    for k, v in child.items():
        out[k] = merge_dicts(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) else v
    return out


_merge = merge_dicts


def _resolve(profile: RobotProfile) -> RobotProfile:
    """The profile with its parent's data merged in and its robot config built (``based_on`` = None)."""
    if profile.based_on is None:
        parent, base_robot = None, profile.robot
    else:
        parent = get_profile(profile.based_on)
        base_robot = parent.robot
    robot = base_robot
    if profile.robot_overrides or robot.name != profile.name:
        where = f"robot profile {profile.name!r} robot_overrides"
        robot = from_dict(RobotConfig, {**profile.robot_overrides, "name": profile.name}, where=where, base=robot)
    if parent is None:
        return replace(profile, robot=robot, robot_overrides={})
    return RobotProfile(
        name=profile.name,
        robot=robot,
        classical=_merge(parent.classical, profile.classical),
        training_base=_merge(parent.training_base, profile.training_base),
        env=_merge(parent.env, profile.env),
        train=_merge(parent.train, profile.train),
        scenario_scaling=_merge(parent.scenario_scaling, profile.scenario_scaling),
        external_policy_spec=profile.external_policy_spec or parent.external_policy_spec,
        sensors=_merge(parent.sensors, profile.sensors),
        modes=_merge(parent.modes, profile.modes),
    )


#: name -> resolved profile (robot config built, parents merged in).
PROFILES: dict[str, RobotProfile] = {}


def register_profile(profile: RobotProfile, replace_existing: bool = False) -> RobotProfile:
    """Add ``profile`` (and its robot config to :data:`robots.config.ROBOTS`); returns it resolved.

    A profile registered at runtime exists in this process only: vectorised RL workers started by
    spawn re-import the package (use ``num_workers=0``, or register it at import time of a module).

    Raises:
        ValueError: the name is taken (unless ``replace_existing``), an unknown parent, or invalid
            ``robot_overrides``.
    """
    if not replace_existing and (profile.name in PROFILES or profile.name in ROBOTS):
        raise ValueError(f"robot profile {profile.name!r} is already registered")
    resolved = _resolve(profile)
    PROFILES[resolved.name] = resolved
    ROBOTS[resolved.name] = resolved.robot
    return resolved


def unregister_profile(name: str) -> None:
    """Remove a profile and its robot config (tests that register a temporary robot)."""
    PROFILES.pop(name, None)
    ROBOTS.pop(name, None)


def available_profiles() -> list[str]:
    return sorted(PROFILES)


def get_profile(name: str) -> RobotProfile:
    """The resolved profile of a robot; a robot registered in ``ROBOTS`` without one gets an empty
    profile (every layer's defaults).

    Raises:
        ValueError: unknown name (the message lists the profiles).
    """
    key = str(name).lower()
    if key in PROFILES:
        return PROFILES[key]
    if key in ROBOTS:
        return RobotProfile(key, robot=ROBOTS[key])
    raise ValueError(f"unknown robot profile {name!r}; available profiles: {', '.join(available_profiles())}")


# ---------------------------------------------------------------------------------------------- the robots
GO2_PROFILE = RobotProfile(
    name="go2",
    robot=GO2,
    classical={
        "gait": "trot",
        # The friction coefficient the MPC's and the WBC's friction pyramids assume (one value for both).
        "contact_mu": 0.4,
        # Joint friction estimated online and fed forward once its gate opens (wbc/friction.py): a real
        # robot's joints (~1-2 N m s/rad, 0.2-0.3 N m) are not in the model.
        "friction_observer": {"enabled": True},
        "mpc": {"horizon": 10, "dt": 0.025},
        "swing": {"lift_height": 0.08},
        # Per gait, over the above (wbc.default_classical_config). Every gait but the trot takes the WBC's
        # base accelerations from the MPC's forces: their stance feet are off a line through the CoM, and
        # a WBC asking for zero base acceleration drops the forces (pace, bound: a fall in 0.2 s). Periods
        # of MIT's Cheetah gaits (0.26 s): the one-side or one-end support of a pace or bound lasts
        # shorter than the body takes to tip (sqrt(h / g) ~ 0.18 s).
        "gaits": {
            # The trot's period and duty factor by commanded speed (measured, benchmarks/go2_gaits.py; 10 s
            # runs, vx RMSE true state / estimated seeds 0-2). 0.5 s, duty 0.5 up to 1 m/s (the trot of every
            # acceptance run, unchanged); 0.4 s from 1.5 m/s, where it halves the sway of the 0.5 s trot (vy
            # RMSE 0.128 -> 0.085 m/s; 0.3 s sways more, 0.18). From 1.5 to 2 m/s the duty falls to 0.38, a
            # flying trot (at 2.5 m/s stance 0.15 s, 0.38 m of stride under the hip; swing 0.25 s). The
            # 0.5-duty trot's stance stride at 2.5 m/s (0.69 m at 0.55 s) was beyond the legs' reach: the body
            # sank to 0.27 m, thighs at their torque limit, calves at 50 rad/s, a fall at 2.97 s. Duty at
            # 2.5 m/s: 0.38 0.020 / 0.077-0.079, 0.40 0.062 / 0.080-0.102, 0.42 0.079 / 0.051-0.054, 0.44
            # 0.091 / 0.25-0.29 (one fall); periods 0.375 / 0.425 s at 0.38: 0.066 / 0.029. At 2 m/s the
            # flying trot gives 0.006 / 0.043-0.045 (the 0.55 s, 0.5-duty trot before: 0.091).
            "trot": {
                "gait_period_scale_by_speed": ((1.0, 1.0), (1.5, 0.8)),
                "gait_duty_by_speed": ((1.5, 0.5), (2.0, 0.38)),
            },
            # Feet 0.4 of the nominal stance width from the CoM: one side's support has a roll moment of
            # m g times that lever, more than the friction cone's lateral forces can balance at 0.163 m. The
            # pace starts behind 0.6 s of trot, which brings the feet in from the wide stand.
            "pace": {
                "gait_period_s": 0.26,
                "wbc_feedforward": True,
                "stance_width_scale": 0.4,
                "lead_in_gait": "trot",
                "lead_in_s": 0.6,
            },
            # A switch away from the bound first stands on all feet for 0.08 s: it leaves with a pitch rate
            # of ~3 rad/s, which a trot's first diagonal support does not take (a fall 2 s later). Longer
            # stands fail the other way at speed (0.2 s: the tuned trot falls; 0.3 s: both), the feet held
            # while the body moves on (trot -> bound -> trot at 1 m/s, 10 switch times, both controllers).
            "bound": {"gait_period_s": 0.26, "wbc_feedforward": True, "switch_settle_s": 0.08},
            "pronk": {"gait_period_s": 0.26, "wbc_feedforward": True},
            "walk": {"wbc_feedforward": True},
        },
    },
    # WBC 100 Hz, MPC 33 Hz (``classical_100hz``): the 250 Hz WBC costs ~10x the physics in the training
    # loop; at 100 Hz the trot keeps the same tracking and push recovery, and 100 Hz divides the 50 Hz
    # policy rate.
    training_base={"control_dt": 0.01, "mpc_every": 3},
    # The residual acts through 20 Nm/rad (unitree_rl_gym's Go2 stiffness) rather than the classical stance
    # kp of 5 Nm/rad, which leaves a residual ~1 Nm in stance; friction down to 0.25 so that walking below
    # the MPC/WBC's assumed mu (0.4) is part of training.
    env={"residual_kp": 20.0, "domain_rand": {"friction": (0.25, 1.25)}},
    scenario_scaling={"speed": 1.0, "yaw_rate": 1.0},
    # The SensorModel defaults are the Go2's (foot force sensors, 15-bit encoders behind a 6.33:1 gear).
    sensors={},
    # Lying on its belly, legs folded under the hips (unitree_guide's passive pose; calf 0.07 rad inside its
    # -2.72 rad limit) and splayed 0.3 rad: the belly, not the folded legs, carries the weight, so a damped
    # robot lying there does not press its calves into their limits (with the hips at 0 the lowest points
    # are the feet, 2 cm below the belly, and the damped legs fold onto the calf limit).
    # Transitions at 1.5 rad/s, 10 rad/s^2, 100 rad/s^3: a stand-up of ~1.1 s.
    modes={
        "poses": {
            "lying": {
                **{f"{leg}_hip_joint": (0.3 if leg[1] == "L" else -0.3) for leg in ("FL", "FR", "RL", "RR")},
                **{f"{leg}_thigh_joint": 1.36 for leg in ("FL", "FR", "RL", "RR")},
                **{f"{leg}_calf_joint": -2.65 for leg in ("FL", "FR", "RL", "RR")},
            }
        },
        "floor_poses": ("lying",),
        "sit_pose": "lying",
        "after_sit": "damping",
        "max_velocity": 1.5,
        "max_acceleration": 10.0,
        "max_jerk": 100.0,
        "kp": 60.0,
        "kd": 3.0,
        "damping_kd": 1.0,
    },
)

G1_PROFILE = RobotProfile(
    name="g1",
    robot=G1,
    classical={
        "gait": "walk",
        # Joint friction estimated online and fed forward once its gate opens (wbc/friction.py): a real
        # robot's joints (~1-2 N m s/rad, 0.2-0.3 N m) are not in the model.
        "friction_observer": {"enabled": True},
        # Knees bent 6 cm below the nominal pose: near-straight stance legs hit the knee limit when the
        # CoM sways over the foot.
        "base_height_offset_m": -0.064,
        # for_robot's biped horizon (10 x 0.04 s); f_max per sole corner = the weight, so that two corners
        # can carry a single support with the CoP at the sole's edge (1.5 m g / 4 cannot). Weights:
        # upright body (roll/pitch 50), weak lateral position/velocity (the CoM must sway over the stance
        # foot; the capture-point footholds regulate it), forward velocity tracked.
        "contact_mu": 0.4,
        # The diamond pyramid |f_x| + |f_y| <= mu f_z (mpc.friction_pyramid_faces; MuJoCo's pyramidal cone) on
        # both QPs, not the box |f_x|, |f_y| <= mu f_z: the WBC put the sole corners' forces on the box's
        # corners (sqrt(2) mu f_z), and on friction x0.5 (the floor's mu is this 0.4) the first stance foot
        # spun at 5 rad/s and the estimated state fell at 0.93-1.03 s (issue 15; with the start shift below
        # it walks, seeds 1-9 8/9; the cost: --obs-noise 1 on the true state, seeds 1-3, 2/3 -> 0/3; README
        # rows of session 12 in docs/results/g1_walk_acceptance_start_shift_session12.json).
        "contact_pyramid": "diamond",
        # After a standing sole (0.1 s down) turns about the vertical (> 1.0 rad/s for 3 periods: it slips; not
        # during push recovery), both QPs' friction 0.4 -> 0.3 for 5 s (wbc.classical.SlipFrictionConfig; issue
        # 15, session 13). On friction x0.4 (mu 0.32) the soles slid at the 0.4 pyramid's edge and the walk fell
        # (compare low_friction, estimated, seeds 0-2: 0/3 -> 3/3). A fixed 0.3 (or 0.35) costs the faster walks
        # on ordinary floors (val_nominal's segment at 1.25x its G1 speed, 0.5 m/s: falls on 2 of 3 seeds);
        # latched by a slip, a walk in which no sole slips is unchanged bit for bit (docs/results/g1_rob13/).
        "slip_friction": {
            "enabled": True,
            "mu": 0.3,
            "min_yaw_rate": 1.0,
            "min_samples": 3,
            "min_stance_s": 0.1,
            "hold_s": 5.0,
        },
        "mpc": {
            "f_max_per_weight": 1.0,
            # 20 outer ProxQP iterations: a successful G1 MPC solve needs at most 9, and one outer
            # iteration on its 240-variable QP costs ~2.5 ms, so a failing solve stops at ~50 ms, not ~250.
            "max_iter": 20,
            "state_weights": (50.0, 50.0, 10.0, 2.0, 2.0, 50.0, 1.0, 1.0, 0.3, 5.0, 2.0, 0.1),
        },
        # Upper body (waist, arms) held to its posture 100x more than the legs: otherwise the WBC swings
        # the arms and bends the torso to make up for infeasible base tasks in single support.
        "wbc": {
            "posture_joint_weights": ((r".*(hip|knee|ankle).*", 1.0), (r".*", 100.0)),
            # Failed WBC QPs (held feet that cannot stay still within the torque limits and friction) get
            # the two-stage feasibility-first QP of wbc/fallback.py, not the previous torques: the same
            # falls, 0.1 instead of 15 failures per 1,000 soak steps (docs/results/qp_failures_lexicographic.md).
            "lexicographic_fallback": True,
        },
        "swing": {"lift_height": 0.06},
        "foothold": "capture_point",
        # Side-stepping (issue 15): while |vy| >= 0.05 m/s is commanded, the xy reference leads the base by
        # at most 1.5 cm and the LIPM pivot moves to the new foot 0.3 into the double support (vy 0.3 m/s
        # fell at 1.5 s without). Only then: at every command they cost the -y 150 N push, a payload seed
        # and yaw tracking (README "The humanoid with the same controller"). 1.5 cm, not 2: measured on the
        # estimated state (benchmarks/g1_walk_acceptance.py --cases vy03), vy RMSE 0.083 / 0.116 / 0.085 ->
        # 0.083 / 0.082 / 0.082, seeds 1-3, 10 s (seeds 4-7: 0.225 / 0.074 / 0.084 / fell at 8.6 s -> 0.135 /
        # 0.047 / 0.072 / 0.103); truth, seed 1: 0.045 -> 0.044.
        "side_step": {
            "enabled": True,
            "min_lateral_speed": 0.05,
            "max_position_error": 0.015,
            "dcm_switch_fraction": 0.3,
        },
        # Turning (issue 15): while |yaw rate| >= 0.05 rad/s is commanded, the base yaw task's gains are
        # 500 / 45 instead of 100 / 20 (roll and pitch stay): yaw-rate RMSE at 0.5 rad/s 0.135 -> 0.052.
        # At every command they make it fall on friction x0.5 (1.3 s: the stance foot slips in yaw).
        "turn": {"enabled": True, "min_yaw_rate": 0.05, "extra_kp_yaw": 400.0, "extra_kd_yaw": 25.0},
        # Fast walking (issue 15, vx 0.8 m/s fell at 2.4 s): above 0.5 m/s shorter steps (period x0.9 at
        # 0.8 m/s) with a shorter double support (duty 0.6 -> 0.55); from 0.55 m/s a 10x heavier WBC base
        # position task (it let the pelvis rise 4.5 cm to help the swing foot's reach until the stance knee
        # hit its limit) and the LIPM pivot switched 0.3 into the double support. Below 0.5 m/s nothing changes.
        "gait_period_scale_by_speed": ((0.5, 1.0), (0.8, 0.9)),
        "gait_duty_by_speed": ((0.5, 0.6), (0.8, 0.55)),
        "fast_walk": {"enabled": True, "min_forward_speed": 0.55, "w_base": 10.0, "dcm_switch_fraction": 0.3},
        # Push recovery (issue 15, 150 N x 0.2 s pushes at vx 0.3 fell at 5.71 s (x) and 6.17 s (+y), truth): while
        # the DCM error |v_com - v_cmd| / w is 0.13 m or more (0.5 m/s; no other acceptance run comes near: <= 0.37
        # m/s, truth) and 1.5 s after, the base position weight 10 (the pelvis rose over the reaching swing foot
        # until the stance knee straightened and the body vaulted), step location and time from the DCM error
        # (the gait clock up to 3x faster when the nominal touchdown's step is out of bounds) and the double
        # supports 3x faster (the +y push on the estimated state: 0/3 -> 3/3 seeds, -y 3/3 -> 1/3; 2x: 2/3, 2/3).
        # Off below it, bit for bit.
        "push_recovery": {
            "enabled": True,
            "min_dcm_error": 0.13,
            "hold_s": 1.5,
            "w_base": 10.0,
            "max_clock_rate": 3.0,
            "double_support_clock_rate": 3.0,
        },
        # A weight shift before the first step (issue 15, session 12): both feet stand one gait period (0.7 s,
        # so the gait's phase at any later time is the one without it) while the base reference moves 0.3 of
        # the way to the first stance foot; the command starts after it. Without it the right foot lifted
        # 0.07 s after the start with the CoM centred (--obs-noise 1, truth, seeds 1-6, box pyramids: falls at
        # 1.3-1.5 s on 3/6 -> 1/6 at 9.3 s; with the diamond above and no shift: 4/6 falls at 1.4-7.7 s).
        # Fractions 0.2 / 0.45 fell more on friction x0.5 (estimated, seeds 1-9, 0.4 s stand: 1 / 3 falls
        # against 0 at 0.3).
        "start_shift": {"enabled": True, "duration_s": 0.7, "shift_fraction": 0.3, "release_s": 0.35},
        "contact_detection": True,
        "max_command_accel": (0.5, 0.5, 1.0),
        # Leg PD around the WBC set-points far softer than the robot's defaults (hips/knees 150/4): the
        # set-points come from a measured state that is noisy and, behind actuator latency, stale, and
        # stiff gains feed both straight to the motors; the WBC torques carry the motion (the Go2 uses 5/1
        # for the same reason). Stiffer swing legs fall under actuator latency (measured:
        # docs/results/notes.md, like the filter figures below).
        "kp_stance": 30.0,
        "kd_stance": 2.0,
        "kp_swing": 30.0,
        "kd_swing": 1.0,
        # Model-predicted velocity filters (v_dot = the WBC's a): they remove most of the joint and base
        # velocity noise without the lag of a plain low-pass (which triples the tracking error). A push is
        # not in the prediction: a lower joint cutoff lags it and a 100 N push topples. The base-twist
        # filter is what lets it survive actuator latency and 100 N pushes both ways; its price is a rare
        # infeasible WBC QP in double support (counted, previous torques held).
        "velocity_filter_hz": 10.0,
        "base_velocity_filter_hz": 5.0,
        "velocity_filter_predict": True,
    },
    # The training base keeps the default rates (WBC 250 Hz): at 100 Hz the humanoid walk falls on the
    # comparison's nominal schedule.
    training_base={},
    # The residual on the 12 leg joints only (random waist/arm targets of 0.05 rad make the classical walk
    # fall); command ranges and randomisation within what its classical walk survives (vx 0..0.4 m/s,
    # |vy| <= 0.1 m/s, |yaw rate| <= 0.5 rad/s, pushes up to 0.5 m/s, friction >= 0.5, latency <= 4 ms,
    # observation noise <= 0.2 of the default levels): with the quadruped's ranges the G1 base fell within
    # seconds and PPO saw little but falls (measured before the G1 velocity filters: docs/results/notes.md).
    env={
        "residual_joints": r"(hip|knee|ankle)",
        "init_joint_noise": 0.02,
        "init_base_vel": 0.0,
        "commands": {"lin_vel_x": (0.0, 0.4), "lin_vel_y": (-0.1, 0.1), "yaw_rate": (-0.5, 0.5)},
        "domain_rand": {
            "friction": (0.5, 1.25),
            "latency_s": (0.0, 0.004),
            "obs_noise": (0.0, 0.2),
            "push_delta_v": (0.0, 0.5),
        },
    },
    # Initial residual std 0.1 (0.025 rad): with 0.2 the exploration noise alone makes the walk fall
    # (docs/results/notes.md).
    train={"init_std": 0.1},
    # 0.8 of the Go2's commands: 0.4 m/s forward in the walking scenarios, below the 0.5 m/s
    # unitree_rl_gym deploys its G1 policy at.
    scenario_scaling={"speed": 0.8, "yaw_rate": 0.8},
    # unitree_rl_gym's pretrained walking policy (hwbc/policies/unitree_g1.yaml).
    external_policy_spec="unitree_g1",
    # No foot force sensors: the contact flags stand for a contact estimator (a threshold on the simulated
    # sole-corner force; 10 N per corner, assumption: ~1/8 of the weight on four corners of a stance sole).
    # Encoder step 1e-4 rad: assumption (Unitree publishes no G1 encoder resolution).
    sensors={"foot_force_sensor": False, "contact_force_threshold_n": 10.0, "encoder_resolution_rad": 1e-4},
    # Crouched: hips, knees and ankles bent with hip + knee + ankle pitch = 0 (the torso upright over flat
    # soles). It cannot be damped in a crouch: no damping phase before standing up (damping_s 0), and it sits
    # down to the crouch and holds it (PD + gravity compensation). Sitting down, the walk first stops: the
    # command ramps to zero over 0.6 s, then both feet stand 0.2 s and the base slows below 0.1 m/s (the stop
    # mode). Switched from the walk
    # to the crouch mid-step it fell 1.1 s later (0.3 m/s, sit at 8 s); after a zero command at once the
    # feet stood 0.12 m apart fore-aft with the body still at 0.21 m/s, and the crouch tipped it (20 deg,
    # 0.44 m/s 2 s later); with the ramp they stand side by side (2 cm), the body at rest. Slower
    # transitions than the Go2's (0.5 rad/s): the CoM must stay over the soles. Gains: the robot's defaults.
    modes={
        "poses": {
            "crouched": {
                **{f"{side}_hip_pitch_joint": -0.6 for side in ("left", "right")},
                **{f"{side}_knee_joint": 1.2 for side in ("left", "right")},
                **{f"{side}_ankle_pitch_joint": -0.6 for side in ("left", "right")},
            }
        },
        "floor_poses": (),
        "sit_pose": "crouched",
        "after_sit": "hold",
        "stop_ramp_s": 0.6,
        "stop_settle_s": 0.2,
        "stop_max_speed": 0.1,
        "damping_s": 0.0,
        "max_velocity": 0.5,
        "max_acceleration": 2.0,
        "max_jerk": 20.0,
    },
)

for _p in (GO2_PROFILE, G1_PROFILE):
    register_profile(_p, replace_existing=True)
