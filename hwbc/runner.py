"""One episode = one robot, one controller, one command schedule, perturbations and a seed -> a result dict.

The result dict is the schema every run command writes (``hwbc stand/run/compare --json``); see README.
"""

from __future__ import annotations

import math
import time
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from hwbc.policies import POLICIES_DIR
from robots import Robot, load_robot
from robots.metrics import compute_metrics
from robots.plant_model import PlantModel
from robots.sim import CommandSchedule, Perturbations, Simulator, StateSource, constant_command

__all__ = [
    "COMPARE_STATE",
    "CONTROLLERS",
    "DEFAULT_STATE",
    "STATE_SOURCES",
    "EpisodeSpec",
    "available_controllers",
    "check_control_rate",
    "make_controller",
    "plant_model_of",
    "run_episode",
]


def _stand(robot: Robot, **_: object):
    from wbc import StandController

    return StandController(robot)


def _classical(
    robot: Robot,
    gait: str | None = None,
    friction_model: object | None = None,
    friction_observer: object | None = None,
    variant: str = "default",
    params: dict | None = None,
    speed_schedule_mps: Sequence[float] | None = None,
    gait_schedule: tuple[tuple[float, str], ...] | None = None,
    **_: object,
):
    """``friction_model``: a ``wbc.classical.JointFrictionModel`` the controller compensates (feed-forward);
    ``friction_observer``: whether it estimates the joint friction online (``wbc.friction``): True / False
    turn the profile's observer on / off, a ``FrictionObserverConfig`` replaces it, None keeps the
    profile's; ``variant``: ``wbc.search_space.classical_config``'s (the shipped tuned parameters or not);
    ``params``: a sample of ``wbc.search_space.SEARCH_SPACE`` over the untuned config (``hwbc tune``'s
    trials), scheduled by speed with ``speed_schedule_mps`` (a tuned file's ``[v_tuned, v_untuned]`` [m/s];
    ``hwbc tune --rerank-include``); ``gait_schedule``: ``((t_s, gait), ...)``, gait switches on the fly
    (``ClassicalController.request_gait``)."""
    from wbc import ClassicalController
    from wbc.friction import FrictionObserverConfig
    from wbc.search_space import classical_config

    def config_of(gait_name: str | None):
        config = classical_config(robot, variant, gait=gait_name, params=params, speed_schedule_mps=speed_schedule_mps)
        if friction_model is not None:
            config = replace(config, friction_compensation=friction_model)
        if isinstance(friction_observer, FrictionObserverConfig):
            config = replace(config, friction_observer=friction_observer)
        elif friction_observer is not None:
            enabled = bool(friction_observer)
            config = replace(config, friction_observer=replace(config.friction_observer, enabled=enabled))
        return config

    config = config_of(gait)
    # A gait schedule: every gait's own config (its profile entry, the same tuned factors); the WBC and its
    # settings stay the first gait's.
    configs = {g: replace(config_of(g), wbc=config.wbc) for _, g in gait_schedule or () if g != config.gait}
    return ClassicalController(robot, config=config, gait_schedule=gait_schedule or (), gait_configs=configs)


def _classical_untuned(robot: Robot, **options: object):
    """The classical controller on its profile's config, without any shipped tuned parameters."""
    controller = _classical(robot, **{**options, "variant": "untuned"})
    controller.name = "classical_untuned"
    return controller


def _classical_tuned(robot: Robot, **options: object):
    """The classical controller with the shipped tuned parameters (``wbc/tuned/<robot>.json``) whether or not
    they are the default; a robot without such a file is refused."""
    controller = _classical(robot, **{**options, "variant": "tuned"})
    controller.name = "classical_tuned"
    return controller


def _classical_rl_rate(robot: Robot, **_: object):
    from rl_residual.core import fast_training_rates, rl_classical_factory

    if fast_training_rates(robot.config.name) is None:
        raise ValueError(
            f"classical_100hz is a faster training base that the {robot.config.name} profile does not have "
            "(no training_base rates); use 'classical'"
        )
    controller = rl_classical_factory(robot)
    controller.name = "classical_100hz"
    return controller


def default_policy(robot_name: str, mode: str = "hybrid") -> Path:
    """The shipped policy of a robot (``hwbc/policies/<robot>_<mode>/policy.onnx``, package data), used when
    no ``--policy`` is given."""
    return POLICIES_DIR / f"{robot_name}_{mode}" / "policy.onnx"


def _policy_controller(mode: str):
    def factory(robot: Robot, policy: str | Path | None = None, gait: str | None = None, **_: object):
        from rl_residual import make_hybrid_controller

        path = Path(policy) if policy else default_policy(robot.config.name, mode)
        if not path.is_file():
            hint = "" if policy else f" (no policy shipped for {robot.config.name}; train one with `hwbc train`)"
            raise FileNotFoundError(f"policy file not found: {path}{hint}")
        controller = make_hybrid_controller(robot, policy=path, gait=gait)
        controller.name = mode
        return controller

    return factory


def _external(robot: Robot, **options: object):
    from hwbc.external_policy import external_factory  # lazy: torch only when an external policy runs

    return external_factory(robot, **options)


#: controller name -> factory(robot, **options)
CONTROLLERS: dict[str, Callable] = {
    "stand": _stand,
    "classical": _classical,
    # The profile's config without the shipped tuned parameters (wbc/tuned/<robot>.json, issue 21).
    "classical_untuned": _classical_untuned,
    "classical_tuned": _classical_tuned,
    # A faster base for training residuals: the classical controller at WBC 100 Hz, MPC 33 Hz.
    "classical_100hz": _classical_rl_rate,
    "hybrid": _policy_controller("hybrid"),
    "pure_rl": _policy_controller("pure_rl"),
    "external": _external,
}


def available_controllers() -> list[str]:
    return sorted(CONTROLLERS)


def make_controller(name: str, robot: Robot, **options: object):
    """Build a registered controller; an unknown name raises a ValueError listing the controllers."""
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; available controllers: {', '.join(available_controllers())}")
    return CONTROLLERS[name](robot, **options)


#: What a controller reads by default in one episode (``EpisodeSpec.state``, ``hwbc run --state``): the
#: true state. ``hwbc run`` is the diagnostic of one controller, and the README's acceptance tables and
#: every ``hwbc run`` command in it are on the true state; the comparisons and training, where controllers
#: and policies are held against each other, default to :data:`COMPARE_STATE`.
DEFAULT_STATE = "truth"
#: What every controller reads by default in ``hwbc compare`` and in the RL environment (``hwbc train``):
#: the estimator on the robot's sensors, the only state a Go2 or G1 has (issue 14).
COMPARE_STATE = "estimated"
STATE_SOURCES = ("truth", "estimated")


@dataclass
class EpisodeSpec:
    """Everything that defines one episode.

    Attributes:
        robot: registered robot name. controller: registered controller name.
        duration_s: simulated time [s]. command: schedule ``t -> (vx, vy, yaw_rate)``.
        perturbations: see :class:`robots.sim.Perturbations`. seed: noise seed.
        controller_options: passed to the controller factory (e.g. ``gait``, ``policy``).
        dt: physics timestep [s].
        plant_mjcf: run the plant on this MJCF model of the robot instead of the robot's own scene
            (:meth:`robots.plant_model.PlantModel.from_mjcf`; the controller keeps its model).
        state: what the controller reads: ``truth`` (the simulator's state) or ``estimated`` (the
            ``estimation`` package's filter on the robot's sensors).
        sensors: the sensor preset of an estimated state (``ideal`` or ``realistic``, robots.sensors).
        start: a pose of the robot's profile (``modes.poses``, e.g. the Go2's ``lying``) the run starts in:
            it stands up, then runs the controller (``wbc.modes.ModeController``); ``None``: standing.
        sit_down_at_s: the robot sits down (its profile's ``modes.sit_pose``) at this time [s].
    """

    robot: str
    controller: str = "stand"
    duration_s: float = 5.0
    command: CommandSchedule = field(default_factory=constant_command)
    command_desc: object = None
    perturbations: Perturbations = field(default_factory=Perturbations)
    seed: int = 0
    controller_options: dict = field(default_factory=dict)
    dt: float = 0.002
    plant_mjcf: str | None = None
    state: str = DEFAULT_STATE
    sensors: str = "realistic"
    start: str | None = None
    sit_down_at_s: float | None = None


def make_state_source(spec: EpisodeSpec, robot: Robot) -> StateSource | None:
    """``None`` (the truth) or an ``estimation.EstimatedStateSource`` on the robot's sensors; the sensor
    noise is seeded from the episode seed (its own stream: the observation-noise stream is unchanged)."""
    if spec.state not in STATE_SOURCES:
        raise ValueError(f"unknown state source {spec.state!r}; available: {', '.join(STATE_SOURCES)}")
    if spec.state == "truth":
        return None
    from estimation import EstimatedStateSource
    from robots.sensors import sensor_model

    rng = np.random.default_rng([spec.seed, zlib.crc32(b"sensors")])
    return EstimatedStateSource(robot, sensor_model(robot.config.name, spec.sensors, robot.dt), rng)


def check_control_rate(controller: object, dt: float) -> None:
    """Raise a ValueError unless the physics timestep ``dt`` [s] divides the controller's ``control_dt``.

    The simulator calls the controller every ``round(control_dt / dt)`` steps: any other ``dt`` would
    silently run the controller at another rate than it was built (and tuned) for.
    """
    control_dt = float(getattr(controller, "control_dt", dt))
    ratio = control_dt / dt
    if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6 * ratio:
        name = getattr(controller, "name", type(controller).__name__)
        raise ValueError(
            f"physics timestep dt {dt:g} s does not divide the {name} controller's period {control_dt:g} s "
            f"(it would run at another rate); use e.g. dt {control_dt / max(1, math.ceil(ratio)):g} s"
        )


_PLANT_MODELS: dict[tuple, tuple[Robot, PlantModel]] = {}


def plant_model_of(robot: Robot, mjcf: str | Path) -> PlantModel:
    """:meth:`PlantModel.from_mjcf` of ``robot`` and ``mjcf``, built once per process (a comparison runs
    many episodes on it); a file changed since is read again.

    Raises:
        ValueError: see :meth:`PlantModel.from_mjcf`.
    """
    path = Path(mjcf)
    stamp = path.stat().st_mtime_ns if path.is_file() else None
    key = (robot.config.name, robot.dt, str(path.resolve()), stamp)
    if key not in _PLANT_MODELS or _PLANT_MODELS[key][0] is not robot:
        _PLANT_MODELS[key] = (robot, PlantModel.from_mjcf(robot, path))
    return _PLANT_MODELS[key][1]


def run_episode(spec: EpisodeSpec, video: str | Path | None = None, return_log: bool = False) -> dict:
    """Simulate one episode and return its result dict (and the log under ``"_log"`` if asked)."""
    if not spec.duration_s > 0.0:
        raise ValueError(f"duration must be positive, got {spec.duration_s}")
    robot = load_robot(spec.robot, dt=spec.dt)
    controller = make_controller(spec.controller, robot, **spec.controller_options)
    # Operating modes (wbc.modes): start from a pose and stand up, or sit down; the command applies during
    # locomotion only, and the metrics are computed over it.
    modes = None
    if spec.start is not None or spec.sit_down_at_s is not None:
        from wbc.modes import ModeController

        controller = modes = ModeController(robot, controller, start=spec.start, sit_down_at_s=spec.sit_down_at_s)
    check_control_rate(controller, robot.dt)
    plant_model = plant_model_of(robot, spec.plant_mjcf) if spec.plant_mjcf else None
    if plant_model is not None and spec.state != "truth" and plant_model.imu_prefix is None:
        raise ValueError(
            f"--state estimated needs an IMU on the plant: {spec.plant_mjcf} has no body "
            f"{robot.config.imu_link or robot.config.base_link!r} to put it on (use --state truth)"
        )
    source = make_state_source(spec, robot)
    sim = Simulator(
        robot,
        controller,
        spec.perturbations,
        spec.command,
        seed=spec.seed,
        plant_model=plant_model,
        state_source=source,
        q0=None if modes is None else modes.q_start,
    )
    if modes is not None:
        sim.command = modes.gate(spec.command)
    recorder = None
    if video:
        from robots.render import VideoRecorder

        recorder = VideoRecorder(robot, sim.model, video)
        recorder.camera.trackbodyid = sim.plant.plant_model.base_body
    t0 = time.perf_counter()
    log = sim.run(
        spec.duration_s,
        on_frame=recorder,
        frame_every=recorder.frame_every(robot.dt) if recorder else 0,
    )
    wall = time.perf_counter() - t0
    if recorder:
        recorder.write()
    info = controller.info() if hasattr(controller, "info") else {}
    simulated = float(log.n * robot.dt)
    result = {
        "robot": robot.config.name,
        "controller": getattr(controller, "name", spec.controller),
        "duration_s": spec.duration_s,
        "simulated_s": simulated,
        "fell": bool(sim.fell),
        "fall_time_s": sim.fall_time_s,
        "seed": spec.seed,
        "dt": robot.dt,
        "control_dt": controller.control_dt,
        "command": spec.command_desc if spec.command_desc is not None else np.asarray(spec.command(0.0)).tolist(),
        "perturbations": spec.perturbations.to_dict(),
        "metrics": compute_metrics(log, qp_failures=info.get("qp_failures")),
        "invalid_commands": sim.invalid_commands,
        "nonfinite_states": sim.nonfinite_states,
        "controller_info": {k: v for k, v in info.items() if isinstance(v, int | float | str | bool)},
        "wall_time_s": wall,
        "realtime_factor": simulated / wall if wall > 0 else None,
    }
    if plant_model is not None:
        result["plant"] = plant_model.summary()
    result["state"] = spec.state
    if source is not None:
        result["sensors"] = spec.sensors
        result["metrics"].update(source.metrics())
        result["estimator"] = source.info()
    if video:
        result["video"] = str(video)
    if modes is not None:
        result.update(_modes_result(modes, log, info))
    if return_log:
        result["_log"] = log
    return result


def _modes_result(modes, log, info: dict) -> dict:
    """The mode timeline, and the metrics recomputed over the locomotion phase (``metrics_phase``)."""
    t0, t1 = modes.locomotion_start_s, modes.locomotion_end_s
    out = {"modes": {**modes.summary(), "command_applies": "during locomotion only (zero before and after)"}}
    if t0 is None:
        out["metrics_phase"] = {"phase": "none: locomotion was not reached", "start_s": None, "end_s": None}
        return out
    end = float(log.t[-1]) + log.dt if t1 is None else t1
    window = log.window(t0, t1)
    out["metrics"] = compute_metrics(window, qp_failures=info.get("qp_failures")) if window.n else {}
    out["metrics_phase"] = {"phase": "locomotion", "start_s": t0, "end_s": end}
    out["final_q_joints"] = log.q_joints[-1].tolist()
    out["final_base_height_m"] = float(log.p_base_world[-1, 2])
    return out
