"""Comparison scenarios as data: a command schedule, perturbations, a duration.

A :class:`Scenario` is robot-agnostic; :func:`scenarios_for` scales it to one robot with one rule:

* commands (vx, vy [m/s], yaw rate [rad/s]) are written for a Go2-sized robot and multiplied by the
  robot's :class:`RobotScaling` (``scenario_scaling`` in its profile, :mod:`robots.profiles`: the G1
  walks slower);
* pushes are given as the base velocity change they would cause on a free body, ``delta_v = impulse / m``
  [m/s], so the impulse scales with the robot's mass; payloads are a fraction of the robot's mass.

Per-seed randomness (push time and direction jitter) comes from a generator seeded by
``(seed, scenario name)``, so every controller meets the same pushes for the same seed. Observation
noise (``obs_noise``, the ``sensor_noise`` scenario) is drawn from the episode seed: on an estimated state
(``hwbc compare``'s default) it goes into the raw sensors (:class:`robots.sensors.Sensors`: gyro, encoders,
IMU tilt), as on a robot; on the true state the simulator adds it to the controller's state.

Add a scenario with a few lines, either in Python::

    SCENARIOS["speed_steps"] = Scenario("speed_steps", 8.0, ((0, 0.2, 0, 0), (4, 0.6, 0, 0)), description="...")

or in a YAML file read by :func:`load_scenarios` (same field names, ``schedule`` as a list of
``[t_start, vx, vy, yaw_rate]``, ``pushes`` as a list of ``{t_s, delta_v_mps, direction_deg, duration_s}``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import yaml

from robots.dataclass_io import from_dict, to_dict
from robots.plant import JointTable, joint_table, random_direction
from robots.profiles import get_profile
from robots.sim import Perturbations, Push

__all__ = [
    "SCENARIOS",
    "CommandSchedule",
    "CommandSegment",
    "PushSpec",
    "RobotScaling",
    "Scenario",
    "available_scenarios",
    "check_scenario_name",
    "get_scenario",
    "load_scenarios",
    "robot_scaling",
    "scenarios_for",
]


class CommandSegment(NamedTuple):
    """From ``t_start_s`` [s] on (until the next segment) command ``(vx, vy, yaw_rate)`` [m/s, m/s, rad/s],
    heading frame."""

    t_start_s: float
    vx: float
    vy: float
    yaw_rate: float


@dataclass(frozen=True)
class CommandSchedule:
    """Piecewise-constant velocity command: a picklable ``t -> (vx, vy, yaw_rate)`` for the Simulator."""

    segments: tuple[CommandSegment, ...]

    def __post_init__(self) -> None:
        if not self.segments:
            raise ValueError("a command schedule needs at least one segment")
        starts = [s.t_start_s for s in self.segments]
        if starts != sorted(starts) or starts[0] != 0.0:
            raise ValueError(f"segment start times must be sorted and start at 0, got {starts}")
        object.__setattr__(self, "_starts", np.array(starts))
        object.__setattr__(self, "_values", np.array([s[1:] for s in self.segments], dtype=float))

    def __call__(self, t: float) -> np.ndarray:
        i = int(np.searchsorted(self._starts, t, side="right")) - 1
        return self._values[max(i, 0)].copy()

    def to_list(self) -> list[list[float]]:
        """JSON form: ``[[t_start, vx, vy, yaw_rate], ...]``."""
        return [[float(x) for x in s] for s in self.segments]


@dataclass(frozen=True)
class PushSpec:
    """A push on the base, scale-free.

    Attributes:
        t_s: nominal start time [s] (jittered per seed by the scenario's ``push_time_jitter_s``).
        delta_v_mps: impulse / robot mass [m/s]: the force is ``m * delta_v / duration``.
        direction_deg: direction in the heading frame [deg]: 0 forward (+x), 90 left (+y).
        duration_s: how long the force acts [s].
    """

    t_s: float
    delta_v_mps: float
    direction_deg: float
    duration_s: float = 0.1

    def __post_init__(self) -> None:
        if not all(math.isfinite(x) for x in (self.t_s, self.delta_v_mps, self.direction_deg, self.duration_s)):
            raise ValueError(f"push values must be finite numbers, got {self}")
        if self.duration_s <= 0.0 or self.delta_v_mps < 0.0:
            raise ValueError("push duration must be positive and delta_v non-negative")


@dataclass(frozen=True)
class RobotScaling:
    """How a robot scales the scale-free scenario values: commands are multiplied by ``speed`` (vx, vy)
    and ``yaw_rate``."""

    speed: float = 1.0
    yaw_rate: float = 1.0


def robot_scaling(robot_name: str) -> RobotScaling:
    """The robot's scaling: the ``scenario_scaling`` part of its profile (G1: 0.8 of the Go2's commands,
    0.4 m/s forward in the walking scenarios, below the 0.5 m/s unitree_rl_gym deploys its G1 policy at)."""
    data = get_profile(robot_name).scenario_scaling
    return from_dict(RobotScaling, data, where=f"robot profile {robot_name!r} scenario_scaling")


#: Scenario fields that are plain numbers.
_SCALAR_FIELDS = (
    "duration_s",
    "payload_mass_fraction",
    "friction_scale",
    "latency_s",
    "obs_noise",
    "motor_strength",
    "push_time_jitter_s",
    "push_direction_jitter_deg",
    "link_mass_scale",
)


#: Scenario names become file names (``<out>/<scenario>_side_by_side.mp4``): letters, digits, ``_ . -``.
_SAFE_NAME = re.compile(r"[A-Za-z0-9_.-]+")


def check_scenario_name(name: object) -> str:
    """``name`` if it is a safe file-name part (``[A-Za-z0-9_.-]+``, no ``..``, not starting with ``.``);
    otherwise a ValueError (a name like ``../x`` would write outside the output folder)."""
    if not isinstance(name, str) or not _SAFE_NAME.fullmatch(name) or ".." in name or name.startswith("."):
        raise ValueError(
            f"scenario name {name!r} is not allowed: use letters, digits, '_', '.', '-' (no '..', no leading '.')"
        )
    return name


@dataclass(frozen=True)
class Scenario:
    """One comparison scenario.

    Attributes:
        name: registry key. duration_s: simulated time [s].
        schedule: command segments ``(t_start_s, vx, vy, yaw_rate)``, first at t = 0 (plain tuples are
            converted).
        pushes: see :class:`PushSpec`.
        payload_mass_fraction: mass added to the base as a fraction of the robot's mass.
        payload_com_body: (3,) where the payload sits in the base frame [m].
        friction_scale, latency_s, obs_noise, motor_strength: see :class:`robots.sim.Perturbations`.
        push_time_jitter_s: each push starts uniformly within +- this of ``t_s`` [s], per seed.
        push_direction_jitter_deg: each push direction is jittered uniformly within +- this [deg], per seed.
        joint_damping, joint_friction: added to every joint [N m s/rad], [N m], or per joint as a
            ``{joint regex: value}`` mapping (first full match wins; stored as a table), unknown to the
            controller (see :class:`robots.sim.Perturbations`).
        armature_scale: rotor armature factor, or a ``[low, high]`` range drawn uniformly per seed.
        link_mass_scale: each link's mass and inertia times a factor in ``1 +- this``, drawn per seed.
        com_offset_m: base CoM offset [m]: ``[x, y, z]`` in the base frame, or a magnitude in a random
            direction drawn per seed.
        contact_timeconst_s: contact time constant [s] (softer contacts: larger); ``None``: the model's.
        description: one line for the report.
        scaled_for: the robot this scenario was scaled for by :func:`scenarios_for` ("" if unscaled).
        state: what the controller reads in this scenario, ``"truth"`` or ``"estimated"``, whatever the
            run's ``--state``; ``""`` (default): the run's. For a held-out tuning file that must see a run
            on the state another check uses (the acceptance runs read the true state, ``hwbc tune`` and
            ``hwbc compare`` the estimated one). Left out of :meth:`to_dict` when ``""``, so the form of
            every other scenario (and the fingerprints of studies and caches built on it) is unchanged.
    """

    name: str
    duration_s: float
    schedule: tuple[CommandSegment, ...] = ((0.0, 0.0, 0.0, 0.0),)
    pushes: tuple[PushSpec, ...] = ()
    payload_mass_fraction: float = 0.0
    payload_com_body: tuple[float, float, float] = (0.0, 0.0, 0.0)
    friction_scale: float = 1.0
    latency_s: float = 0.0
    obs_noise: float = 0.0
    motor_strength: float = 1.0
    push_time_jitter_s: float = 0.0
    push_direction_jitter_deg: float = 0.0
    joint_damping: float | dict[str, float] | JointTable = ()
    joint_friction: float | dict[str, float] | JointTable = ()
    armature_scale: float | tuple[float, float] = 1.0
    link_mass_scale: float = 0.0
    com_offset_m: float | tuple[float, float, float] = 0.0
    contact_timeconst_s: float | None = None
    description: str = ""
    scaled_for: str = ""
    state: str = ""

    def __post_init__(self) -> None:
        check_scenario_name(self.name)
        if self.state not in ("", "truth", "estimated"):
            raise ValueError(f"scenario {self.name!r}: state must be 'truth' or 'estimated', got {self.state!r}")
        for name in ("joint_damping", "joint_friction"):
            try:
                object.__setattr__(self, name, joint_table(getattr(self, name), name))
            except ValueError as e:
                raise ValueError(f"scenario {self.name!r}: {e}") from None
        arm = self.armature_scale
        arm = (float(arm), float(arm)) if isinstance(arm, int | float) else tuple(float(x) for x in arm)
        if len(arm) != 2 or not all(math.isfinite(x) for x in arm) or not 0.0 <= arm[0] <= arm[1]:
            raise ValueError(f"scenario {self.name!r}: armature_scale must be >= 0 or a [low, high] range, got {arm}")
        object.__setattr__(self, "armature_scale", arm[0] if arm[0] == arm[1] else arm)
        com = self.com_offset_m
        if isinstance(com, int | float):
            if not (math.isfinite(com) and com >= 0.0):
                raise ValueError(f"scenario {self.name!r}: com_offset_m magnitude must be finite and >= 0, got {com}")
        elif len(com) != 3 or not all(math.isfinite(x) for x in com):
            raise ValueError(f"scenario {self.name!r}: com_offset_m must be a magnitude or [x, y, z], got {com}")
        numbers = {f: getattr(self, f) for f in _SCALAR_FIELDS}
        bad = [f"{k} = {v!r}" for k, v in numbers.items() if not math.isfinite(v)]
        if bad:
            raise ValueError(f"scenario {self.name!r}: {', '.join(bad)}: must be finite numbers")
        if not self.duration_s > 0.0:
            raise ValueError(f"scenario {self.name!r}: duration must be positive, got {self.duration_s}")
        if self.payload_mass_fraction < 0.0 or self.push_time_jitter_s < 0.0 or self.push_direction_jitter_deg < 0.0:
            raise ValueError(f"scenario {self.name!r}: payload_mass_fraction and the push jitters must be >= 0")
        object.__setattr__(self, "schedule", tuple(CommandSegment(*map(float, s)) for s in self.schedule))
        object.__setattr__(self, "pushes", tuple(p if isinstance(p, PushSpec) else PushSpec(**p) for p in self.pushes))
        object.__setattr__(self, "payload_com_body", tuple(float(x) for x in self.payload_com_body))
        if not all(math.isfinite(x) for seg in self.schedule for x in seg) or not all(
            math.isfinite(x) for x in self.payload_com_body
        ):
            raise ValueError(f"scenario {self.name!r}: schedule and payload_com_body must be finite numbers")
        CommandSchedule(self.schedule)  # validates the segments
        # Perturbations validates friction, latency, noise and strength.
        try:
            Perturbations(
                friction_scale=self.friction_scale,
                latency_s=self.latency_s,
                obs_noise=self.obs_noise,
                motor_strength=self.motor_strength,
                link_mass_scale=self.link_mass_scale,
                contact_timeconst_s=self.contact_timeconst_s,
            )
        except ValueError as e:
            raise ValueError(f"scenario {self.name!r}: {e}") from None

    # ------------------------------------------------------------------ per robot
    def scaled(self, robot_name: str) -> Scenario:
        """This scenario with commands scaled by :func:`robot_scaling` for ``robot_name``."""
        if self.scaled_for:
            if self.scaled_for != robot_name:
                raise ValueError(f"scenario {self.name!r} is already scaled for {self.scaled_for!r}")
            return self
        k = robot_scaling(robot_name)
        schedule = tuple(
            CommandSegment(s.t_start_s, s.vx * k.speed, s.vy * k.speed, s.yaw_rate * k.yaw_rate) for s in self.schedule
        )
        return dataclasses.replace(self, schedule=schedule, scaled_for=robot_name)

    def command_schedule(self) -> CommandSchedule:
        """The schedule as a callable ``t -> (vx, vy, yaw_rate)``."""
        return CommandSchedule(self.schedule)

    def rng(self, seed: int) -> np.random.Generator:
        """The generator of this scenario's per-seed randomness (independent of the controller)."""
        return np.random.default_rng([int(seed), zlib.crc32(self.name.encode())])

    def perturbations(self, robot_mass_kg: float, seed: int) -> Perturbations:
        """Concrete perturbations for a robot of ``robot_mass_kg`` [kg] and ``seed``."""
        rng = self.rng(seed)
        pushes = []
        for p in self.pushes:
            t = p.t_s + rng.uniform(-self.push_time_jitter_s, self.push_time_jitter_s)
            jitter = self.push_direction_jitter_deg
            ang = np.deg2rad(p.direction_deg + rng.uniform(-jitter, jitter))
            f = robot_mass_kg * p.delta_v_mps / p.duration_s  # [N]
            force = (float(f * np.cos(ang)), float(f * np.sin(ang)), 0.0)
            pushes.append(Push(max(0.0, float(t)), p.duration_s, force))
        # The plant-model draws have their own generator: the pushes of a seed stay what they were.
        plant_rng = np.random.default_rng([int(seed), zlib.crc32(self.name.encode()), zlib.crc32(b"plant")])
        arm = self.armature_scale
        armature = float(plant_rng.uniform(*arm)) if isinstance(arm, tuple) else float(arm)
        link_mass_seed = int(plant_rng.integers(2**31)) if self.link_mass_scale > 0.0 else 0
        com = self.com_offset_m
        if isinstance(com, int | float):
            com = tuple(float(x) for x in com * random_direction(plant_rng)) if com > 0.0 else (0.0, 0.0, 0.0)
        return Perturbations(
            pushes=tuple(pushes),
            payload_kg=self.payload_mass_fraction * robot_mass_kg,
            payload_com_body=self.payload_com_body,
            friction_scale=self.friction_scale,
            latency_s=self.latency_s,
            obs_noise=self.obs_noise,
            motor_strength=self.motor_strength,
            joint_damping=self.joint_damping,
            joint_friction=self.joint_friction,
            armature_scale=armature,
            link_mass_scale=self.link_mass_scale,
            link_mass_seed=link_mass_seed,
            com_offset_body=com,
            contact_timeconst_s=self.contact_timeconst_s,
        )

    def with_duration(self, duration_s: float) -> Scenario:
        """A copy that runs ``duration_s`` [s] (quick runs and tests: events after it do not happen)."""
        return dataclasses.replace(self, duration_s=float(duration_s))

    def to_dict(self) -> dict:
        """JSON/YAML form (round-trips through :func:`load_scenarios`); ``state`` only when set."""
        out = to_dict(self)
        if not self.state:
            del out["state"]
        return out


# ---------------------------------------------------------------------------------------------- the suite
# The nominal schedule: stand, forward, lateral, turn while walking, turn in place, stop (Go2 units).
_NOMINAL = (
    (0.0, 0.0, 0.0, 0.0),
    (1.0, 0.5, 0.0, 0.0),
    (5.0, 0.0, 0.25, 0.0),
    (8.0, 0.3, 0.0, 0.5),
    (12.0, 0.0, 0.0, -0.5),
    (15.0, 0.0, 0.0, 0.0),
)
_WALK = ((0.0, 0.0, 0.0, 0.0), (1.0, 0.4, 0.0, 0.0))

# Pushes of increasing size while walking, alternating lateral (left/right) and longitudinal (back/forward),
# 2.5 s apart so the robot recovers before the next one. delta_v 0.3 .. 1.2 m/s: Go2 (16 kg) 4.8 .. 19 N s.
_PUSHES = tuple(
    PushSpec(t_s=3.0 + 2.5 * i, delta_v_mps=dv, direction_deg=direction, duration_s=0.1)
    for i, (dv, direction) in enumerate(
        [(0.3, 90.0), (0.3, 180.0), (0.6, -90.0), (0.6, 0.0), (0.9, 90.0), (0.9, 180.0), (1.2, -90.0), (1.2, 0.0)]
    )
)

SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("nominal", 17.0, _NOMINAL, description="forward, lateral, turning and stop commands"),
        Scenario(
            "push",
            3.0 + 2.5 * len(_PUSHES),
            _WALK,
            pushes=_PUSHES,
            push_time_jitter_s=0.3,
            push_direction_jitter_deg=15.0,
            description="walking; lateral and longitudinal pushes of increasing impulse (delta_v 0.3 to 1.2 m/s)",
        ),
        Scenario(
            "payload",
            10.0,
            _WALK,
            payload_mass_fraction=0.2,
            payload_com_body=(0.03, 0.0, 0.05),
            description="walking with 20 % of the robot's mass added to the base, slightly forward and up",
        ),
        Scenario("low_friction", 10.0, _WALK, friction_scale=0.4, description="walking on friction x0.4"),
        Scenario("latency", 10.0, _WALK, latency_s=0.02, description="walking with a 20 ms actuator delay"),
        Scenario(
            "sensor_noise", 10.0, _WALK, obs_noise=1.0, description="walking with unitree_rl_gym-level sensor noise"
        ),
        Scenario(
            "combined",
            12.0,
            _NOMINAL[:4],
            pushes=(PushSpec(4.0, 0.5, 90.0), PushSpec(9.0, 0.5, 180.0)),
            payload_mass_fraction=0.1,
            friction_scale=0.6,
            latency_s=0.01,
            obs_noise=0.5,
            motor_strength=0.9,
            push_time_jitter_s=0.3,
            push_direction_jitter_deg=15.0,
            description="10 % payload, friction x0.6, 10 ms latency, half noise, 90 % motor strength, two pushes",
        ),
        # Real joints are not the URDF's frictionless ones: independent MuJoCo models of the Go2 and G1
        # put 1-2 N m s/rad of damping and 0.2-0.3 N m of friction loss on every joint.
        Scenario(
            "joint_friction",
            10.0,
            _WALK,
            joint_damping=2.0,
            joint_friction=0.3,
            description="walking with joint damping 2 N m s/rad and friction loss 0.3 N m, unknown to the controller",
        ),
        Scenario(
            "model_mismatch",
            10.0,
            _WALK,
            link_mass_scale=0.15,
            com_offset_m=0.02,
            armature_scale=(0.5, 2.0),
            contact_timeconst_s=0.04,
            description="walking; link masses +-15 %, base CoM 2 cm off, armature x0.5-2 (per seed), softer contacts",
        ),
    )
}


def available_scenarios() -> list[str]:
    return list(SCENARIOS)


def get_scenario(name: str) -> Scenario:
    """A registered scenario (unscaled); an unknown name raises a ValueError listing the scenarios."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; available scenarios: {', '.join(available_scenarios())}")
    return SCENARIOS[name]


def scenarios_for(robot_name: str, names: list[str] | str = "all") -> dict[str, Scenario]:
    """The scenarios ``names`` (or ``"all"``, in registry order) scaled for ``robot_name``."""
    chosen = available_scenarios() if names == "all" else [names] if isinstance(names, str) else list(names)
    return {n: get_scenario(n).scaled(robot_name) for n in chosen}


#: Upper bounds of scenario-file values (the log of an episode is allocated for its whole duration, and the
#: latency buffer for its whole delay).
_YAML_MAX = {"duration_s": 3600.0, "latency_s": 1.0}


def load_scenarios(path: str | os.PathLike, register: bool = False) -> dict[str, Scenario]:
    """Scenarios from a YAML file: a list of mappings (or a ``{name: fields}`` mapping) with the
    :class:`Scenario` field names. ``register=True`` also adds them to :data:`SCENARIOS`.

    Raises:
        OSError: the file cannot be read.
        ValueError: not YAML, or a field of the wrong type or value (the message names the file, the
            scenario and the field); a scenario name that is not a safe file name.
    """
    text = Path(path).read_text()
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(e, "problem", None) or type(e).__name__
        raise ValueError(f"{path}: not valid YAML ({problem}{at})") from None
    if isinstance(raw, dict):
        if not all(isinstance(v, dict) for v in raw.values()):
            raise ValueError(f"{path}: a {{name: fields}} mapping needs a mapping of fields under each name")
        raw = [{"name": k, **v} for k, v in raw.items()]
    if not isinstance(raw, list) or not raw:
        raise ValueError(f"{path}: expected a list of scenarios (or {{name: fields}}), got {raw!r}")
    out = {}
    for i, entry in enumerate(raw):
        s = from_dict(Scenario, entry, where=f"{path}: scenario {i}")
        for key, limit in _YAML_MAX.items():
            if getattr(s, key) > limit:
                raise ValueError(f"{path}: scenario {s.name!r}: {key}: must be <= {limit:g}, got {getattr(s, key)!r}")
        if s.name in out:
            raise ValueError(f"{path}: scenario {s.name!r} is defined twice")
        out[s.name] = s
    if register:
        SCENARIOS.update(out)
    return out
