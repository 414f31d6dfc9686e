"""``hwbc`` command line: list robots, stand, run a controller, compare controllers."""

from __future__ import annotations

import argparse
import importlib
import itertools
import json
import math
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
# BLAS/OpenMP thread counts: set in hwbc/__init__.py, which runs before this module and before numpy.

__all__ = ["main", "perturbations_from_args"]

#: Help-text placeholders, filled in when a help text is printed rather than when the parser is built:
#: the lookups import the robot models (mujoco, pinocchio), which `hwbc --help` and a command's
#: argument parsing do not need.
_HELP_NAMES = {
    "{robots}": ("robots", "available_robots"),
    "{controllers}": ("hwbc.runner", "available_controllers"),
    "{scenarios}": ("hwbc.scenarios", "available_scenarios"),
}


def _fill_names(text: str) -> str:
    """``text`` with its :data:`_HELP_NAMES` placeholders replaced by the comma-separated names."""
    for key, (module, function) in _HELP_NAMES.items():
        if key in text:
            text = text.replace(key, ", ".join(getattr(importlib.import_module(module), function)()))
    return text


# Sanity ranges of the command-line numbers. Everything is checked before a simulation starts; beyond
# these the run would be meaningless (a 1e6 m/s command), or would allocate an unbounded log (hours of
# simulated time, seconds of latency buffer).
MAX_SPEED_MPS = 10.0  # |vx|, |vy| command [m/s]
MAX_YAW_RATE = 10.0  # |yaw rate| command [rad/s]
MAX_DURATION_S = 3600.0  # simulated time of one episode [s]
MAX_LATENCY_MS = 1000.0
MAX_DT_S = 0.01  # physics timestep [s]
MAX_SEED = 2**32 - 1
MAX_JOINT_DAMPING = 100.0  # [N m s/rad]
MAX_JOINT_FRICTION = 100.0  # [N m]
MAX_SCALE = 100.0  # armature and motor-strength factors
MAX_COM_OFFSET_M = 0.5
MAX_CONTACT_TIMECONST_S = 1.0


class _Parser(argparse.ArgumentParser):
    """One line on stderr and exit code 2 for a usage error (argparse prints the whole usage first)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """The :data:`_HELP_NAMES` placeholders filled in, and ``(default: X)`` appended only where the help
    does not already say what the default is."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        quiet = action.default is None or action.default is False or action.default == argparse.SUPPRESS
        if "default" in text or quiet or not action.option_strings:
            return _fill_names(text)
        return _fill_names(super()._get_help_string(action))


def _number(
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    integer: bool = False,
    unit: str = "",
):
    """An argparse ``type``: a finite number (int when ``integer``) in ``[lo, hi]`` (``(lo, hi]`` when
    ``lo_open``); anything else is a one-line usage error."""

    def parse(text: str) -> float | int:
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            kind = "an integer" if integer else "a number"
            raise argparse.ArgumentTypeError(f"{kind} expected, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
        u = f" {unit}" if unit else ""
        if lo is not None and (value <= lo if lo_open else value < lo):
            raise argparse.ArgumentTypeError(f"must be {'>' if lo_open else '>='} {lo:g}{u}, got {text}")
        if hi is not None and value > hi:
            raise argparse.ArgumentTypeError(f"must be <= {hi:g}{u}, got {text}")
        return value

    parse.__name__ = "integer" if integer else "number"
    return parse


def _name_value(text: str) -> tuple[str, float]:
    """An argparse ``type``: ``NAME=VALUE`` with a finite number as VALUE (names are checked by the command)."""
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f"NAME=VALUE expected, got {text!r}")
    try:
        x = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a number expected after '=', got {text!r}") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return name.strip(), x


def _symmetric(limit: float, unit: str):
    return _number(-limit, limit, unit=unit)


def _gait_schedule(text: str) -> tuple[tuple[float, str], ...]:
    """``--gait-schedule``: ``T:GAIT,T:GAIT,...`` (times [s] from the start, increasing; the first is the
    gait the run starts with, at time 0). Gait names are checked against the robot when the controller
    is built."""
    out = []
    for item in text.split(","):
        t, sep, gait = item.strip().partition(":")
        if not sep or not gait.strip():
            raise argparse.ArgumentTypeError(f"T:GAIT items expected (e.g. 0:trot,5:bound), got {item!r}")
        out.append((_number(0.0, MAX_DURATION_S, unit="s")(t), gait.strip()))
    if any(b[0] <= a[0] for a, b in itertools.pairwise(out)):
        raise argparse.ArgumentTypeError(f"gait schedule times must increase, got {text!r}")
    if out[0][0] != 0.0:
        raise argparse.ArgumentTypeError(
            f"a gait schedule starts at time 0 (the gait the run starts with), got {text!r}"
        )
    return tuple(out)


def _com_offset(text: str) -> float | tuple[float, float, float]:
    """``--com-offset``: a magnitude [m] (a seeded random direction) or ``x,y,z`` [m], base frame."""
    parts = text.split(",")
    if len(parts) not in (1, 3):
        raise argparse.ArgumentTypeError(f"a magnitude or x,y,z expected, got {text!r}")
    parse = _symmetric(MAX_COM_OFFSET_M, "m") if len(parts) == 3 else _number(0.0, MAX_COM_OFFSET_M, unit="m")
    values = [parse(x) for x in parts]
    return values[0] if len(values) == 1 else tuple(values)


def _add_plant_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("plant model (differences from the controller's model; nominal by default)")
    g.add_argument(
        "--joint-damping",
        type=_number(0.0, MAX_JOINT_DAMPING, unit="N m s/rad"),
        default=0.0,
        metavar="D",
        help="viscous damping added to every joint [N m s/rad]",
    )
    g.add_argument(
        "--joint-friction",
        type=_number(0.0, MAX_JOINT_FRICTION, unit="N m"),
        default=0.0,
        metavar="F",
        help="dry friction (MuJoCo frictionloss) added to every joint [N m]",
    )
    g.add_argument(
        "--armature-scale", type=_number(0.0, MAX_SCALE), default=1.0, metavar="S", help="rotor armature factor"
    )
    g.add_argument(
        "--link-mass-scale",
        type=_number(0.0, 0.9),
        default=0.0,
        metavar="S",
        help="every link's mass and inertia times a random factor in 1 +- S (one per link, from --seed)",
    )
    g.add_argument(
        "--com-offset",
        type=_com_offset,
        default=0.0,
        metavar="M|X,Y,Z",
        help="base CoM offset [m]: a magnitude (random direction from --seed) or x,y,z in the base frame",
    )
    g.add_argument(
        "--contact-softness",
        type=_number(0.0, MAX_CONTACT_TIMECONST_S, lo_open=True, unit="s"),
        default=None,
        metavar="T",
        help="contact time constant (MuJoCo solref) [s], >= 2 physics steps (default: the model's 0.02 s)",
    )
    g.add_argument(
        "--motor-strength",
        type=_number(0.0, MAX_SCALE, lo_open=True),
        default=1.0,
        metavar="S",
        help="actuator torque factor (before the effort limits)",
    )


def _add_plant_mjcf(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--plant-mjcf",
        type=Path,
        default=None,
        metavar="MJCF",
        help="run the plant on this MuJoCo model of the robot (sim2sim; the controller keeps its own model): "
        "joints, actuators, feet and floor mapped by name (optional name map MJCF-stem.hwbc.yaml beside it), "
        "its actuators replaced by torque motors (README)",
    )


def _plant_mjcf(args: argparse.Namespace) -> str | None:
    """``--plant-mjcf`` checked (mapped to the robot) before anything runs; None when not given."""
    if args.plant_mjcf is None:
        return None
    from hwbc.runner import plant_model_of
    from robots import load_robot

    plant_model_of(load_robot(args.robot, dt=args.dt), args.plant_mjcf)
    return str(args.plant_mjcf)


def _plant_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(add_help=False)
    _add_plant_options(p)
    return p


def _perturbation_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(add_help=False)
    _add_plant_options(p)
    g = p.add_argument_group("perturbations (shared by every command that runs a robot)")
    g.add_argument(
        "--push-force",
        type=_number(unit="N"),
        default=0.0,
        metavar="N",
        help="push force on the base [N], sign = direction along --push-direction (default 0: none)",
    )
    g.add_argument("--push-time", type=_number(0.0, unit="s"), default=2.0, metavar="S", help="push start time [s]")
    g.add_argument(
        "--push-duration", type=_number(0.0, lo_open=True, unit="s"), default=0.2, metavar="S", help="push duration [s]"
    )
    g.add_argument("--push-direction", choices=("x", "y"), default="y", help="push axis in the heading frame")
    g.add_argument(
        "--payload", type=_number(0.0, unit="kg"), default=0.0, metavar="KG", help="mass added to the base [kg]"
    )
    g.add_argument("--friction", type=_number(0.0, lo_open=True), default=1.0, metavar="SCALE", help="friction scale")
    g.add_argument(
        "--latency-ms",
        type=_number(0.0, MAX_LATENCY_MS, unit="ms"),
        default=0.0,
        metavar="MS",
        help="actuator latency [ms]",
    )
    g.add_argument(
        "--obs-noise",
        type=_number(0.0),
        default=0.0,
        metavar="SCALE",
        help="observation noise scale (1 = default levels)",
    )
    return p


_DT = _number(0.0, MAX_DT_S, lo_open=True, unit="s")
_DURATION = _number(0.0, MAX_DURATION_S, lo_open=True, unit="s")


def _output_parser(duration_s: float) -> argparse.ArgumentParser:
    # One parent per subcommand: argparse shares a parent's actions, so a set_defaults on one
    # subcommand would change the other's default.
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("--duration", type=_DURATION, default=duration_s, metavar="S", help="simulated time [s]")
    p.add_argument("--video", type=Path, metavar="OUT.mp4", help="render an MP4 with a camera tracking the base")
    p.add_argument("--json", type=Path, metavar="OUT.json", help="write the result file (schema in README)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --json / --video file")
    p.add_argument("--seed", type=_number(0, MAX_SEED, integer=True), default=0, help="random seed (observation noise)")
    p.add_argument(
        "--dt",
        type=_DT,
        default=0.002,
        metavar="S",
        help="physics timestep [s]; must divide the controller's period (default 0.002)",
    )
    return p


def _check_contact_softness(args: argparse.Namespace) -> None:
    dt = getattr(args, "dt", 0.002)
    if args.contact_softness is not None and args.contact_softness < 2.0 * dt:
        lo = 2.0 * dt
        raise ValueError(f"--contact-softness must be >= 2 physics steps ({lo:g} s), got {args.contact_softness:g}")


def plant_options_from_args(args: argparse.Namespace) -> dict:
    """The plant-model options as :class:`robots.sim.Perturbations` fields (``link_mass_seed`` and a
    ``--com-offset`` magnitude's direction come from ``args.seed``)."""
    import zlib

    import numpy as np

    from robots.plant import random_direction

    _check_contact_softness(args)
    seed = int(getattr(args, "seed", 0))
    com = args.com_offset
    if not isinstance(com, tuple):
        com = tuple(float(x) for x in com * random_direction(np.random.default_rng([seed, zlib.crc32(b"com_offset")])))
    return {
        "joint_damping": args.joint_damping,
        "joint_friction": args.joint_friction,
        "armature_scale": args.armature_scale,
        "link_mass_scale": args.link_mass_scale,
        "link_mass_seed": seed,
        "com_offset_body": com if any(com) else (0.0, 0.0, 0.0),
        "contact_timeconst_s": args.contact_softness,
        "motor_strength": args.motor_strength,
    }


#: Plant options -> their :class:`hwbc.scenarios.Scenario` (and ``DomainRandCfg``) field, and the default
#: that means "not given".
_PLANT_FIELDS = {
    "joint_damping": ("joint_damping", 0.0),
    "joint_friction": ("joint_friction", 0.0),
    "armature_scale": ("armature_scale", 1.0),
    "link_mass_scale": ("link_mass_scale", 0.0),
    "com_offset": ("com_offset_m", 0.0),
    "contact_softness": ("contact_timeconst_s", None),
    "motor_strength": ("motor_strength", 1.0),
}


def _given_plant_options(args: argparse.Namespace) -> dict:
    """The plant options given on the command line, by their scenario field name."""
    _check_contact_softness(args)
    return {f: getattr(args, k) for k, (f, default) in _PLANT_FIELDS.items() if getattr(args, k) != default}


def perturbations_from_args(args: argparse.Namespace):
    """:class:`robots.sim.Perturbations` from the shared command-line options."""
    from robots.sim import Perturbations, Push

    pushes = ()
    if args.push_force:
        force = (args.push_force, 0.0, 0.0) if args.push_direction == "x" else (0.0, args.push_force, 0.0)
        pushes = (Push(args.push_time, args.push_duration, force),)
    return Perturbations(
        pushes=pushes,
        payload_kg=args.payload,
        friction_scale=args.friction,
        latency_s=args.latency_ms * 1e-3,
        obs_noise=args.obs_noise,
        **plant_options_from_args(args),
    )


def _cmd_robots(args: argparse.Namespace) -> int:
    from robots import available_robots, load_robot

    rows = [load_robot(n).summary() for n in available_robots()]
    if args.json:
        print(json.dumps(rows, indent=2, allow_nan=False))
        return 0
    print(f"{'robot':6s} {'DoF':>4s} {'mass [kg]':>10s} {'base z [m]':>10s}  contact frames")
    for r in rows:
        frames = ", ".join(r["contact_frames"])
        print(f"{r['name']:6s} {r['dof']:4d} {r['mass_kg']:10.2f} {r['nominal_base_height_m']:10.3f}  {frames}")
        print(f"{'':6s} {r['description']}")
    return 0


def _print_result(result: dict) -> None:
    m = result["metrics"]
    status = f"FELL at t = {result['fall_time_s']:.2f} s" if result["fell"] else "stayed up"
    print(
        f"{result['robot']} / {result['controller']}: {status} over {result['simulated_s']:.2f} s "
        f"(real-time factor {result['realtime_factor']:.1f}x)"
    )
    if result.get("metrics_phase"):  # operating modes (--start, --sit-down-at): metrics over locomotion only
        ph = result["metrics_phase"]
        modes = " -> ".join(f"{m['mode']} {m['start_s']:.2f} s" for m in result["modes"]["timeline"])
        print(f"  modes: {modes}; metrics over the {ph['phase']} phase")
    for k, v in m.items():
        if v is not None:
            print(f"  {k:20s} {v:.4g}" if isinstance(v, float) else f"  {k:20s} {v}")


def _check_outputs(args: argparse.Namespace) -> None:
    """Before the run: the --json and --video files can be written (and replace nothing without --overwrite)."""
    from robots.io import check_output_file

    if args.json:
        check_output_file(args.json, "--json file", overwrite=args.overwrite)
    if args.video:
        check_output_file(args.video, "--video file", overwrite=args.overwrite)
        if args.json and Path(args.json).absolute() == Path(args.video).absolute():
            raise ValueError("--json and --video name the same file")


def _run_and_finish(spec, args: argparse.Namespace, extra: dict | None = None) -> int:
    """Run the episode; the video is rendered to a temporary name and moved into place when complete.
    ``extra`` is added to the result file."""
    from hwbc.runner import run_episode
    from robots.io import atomic_write_json

    _check_outputs(args)
    video_tmp = None
    if args.video:
        video_tmp = args.video.with_name(f".{args.video.stem}.partial-{os.getpid()}{args.video.suffix or '.mp4'}")
        args.video.parent.mkdir(parents=True, exist_ok=True)
    try:
        result = run_episode(spec, video=video_tmp)
        if video_tmp is not None:
            os.replace(video_tmp, args.video)
            result["video"] = str(args.video)
    finally:
        if video_tmp is not None and video_tmp.exists():
            video_tmp.unlink()
    result.update(extra or {})
    _print_result(result)
    if args.json:
        atomic_write_json(args.json, {k: v for k, v in result.items() if not k.startswith("_")}, indent=2)
        print(f"wrote {args.json}")
    if args.video:
        print(f"wrote {args.video}")
    return 0


def _cmd_stand(args: argparse.Namespace) -> int:
    from hwbc.runner import EpisodeSpec

    spec = EpisodeSpec(
        robot=args.robot,
        controller="stand",
        duration_s=args.duration,
        perturbations=perturbations_from_args(args),
        seed=args.seed,
        dt=args.dt,
        plant_mjcf=_plant_mjcf(args),
    )
    return _run_and_finish(spec, args)


def _add_state_options(p: argparse.ArgumentParser, default: str = "truth") -> None:
    p.add_argument(
        "--state",
        choices=("truth", "estimated"),
        metavar="truth|estimated",
        default=None,
        help="what the controller reads: the simulator's true state, or the state estimator on the robot's "
        f"sensors (default: {default})",
    )
    p.add_argument(
        "--sensors",
        choices=("ideal", "realistic"),
        metavar="ideal|realistic",
        default=None,
        help="sensor preset of --state estimated (robots.sensors; default: realistic)",
    )


def _state_options(args: argparse.Namespace, default: str | None = None) -> dict:
    """``EpisodeSpec`` fields of ``--state`` / ``--sensors`` (``--sensors`` needs an estimated state);
    ``default``: the command's default state (``hwbc.runner.DEFAULT_STATE`` unless given)."""
    from hwbc.runner import DEFAULT_STATE

    state = args.state or default or DEFAULT_STATE
    if args.sensors is not None and state != "estimated":
        raise ValueError("--sensors is for --state estimated (the true state reads no sensors)")
    return {"state": state, "sensors": args.sensors or "realistic"}


def _cmd_run(args: argparse.Namespace) -> int:
    from hwbc.runner import EpisodeSpec
    from robots.sim import constant_command

    if args.policy and args.controller not in ("hybrid", "pure_rl", "external"):
        raise ValueError(f"--policy is for the hybrid, pure_rl and external controllers, not {args.controller!r}")
    if args.policy_spec and args.controller != "external":
        raise ValueError(f"--policy-spec is for the external controller, not {args.controller!r}")
    options = {}
    if args.gait:
        options["gait"] = args.gait
    if args.gait_schedule:
        if args.controller not in ("classical", "classical_tuned", "classical_untuned"):
            raise ValueError(f"--gait-schedule is for the classical controllers, not {args.controller!r}")
        if args.gait and args.gait != args.gait_schedule[0][1]:
            raise ValueError("--gait and --gait-schedule disagree on the first gait (give one of them)")
        options["gait"] = args.gait_schedule[0][1]
        options["gait_schedule"] = args.gait_schedule
    if getattr(args, "policy", None):
        options["policy"] = args.policy
    if getattr(args, "policy_spec", None):
        options["spec"] = args.policy_spec
    extra = {}
    if args.friction_model is not None:
        if args.controller != "classical":
            raise ValueError(f"--friction-model is for the classical controller, not {args.controller!r}")
        options["friction_model"] = read_friction_model(args.friction_model)
        extra["friction_compensation"] = options["friction_model"].to_dict()
    if args.friction_observer is not None:  # default: the profile's (on for the Go2 and G1)
        if args.controller != "classical":
            flag = "--friction-observer" if args.friction_observer else "--no-friction-observer"
            raise ValueError(f"{flag} is for the classical controller, not {args.controller!r}")
        options["friction_observer"] = args.friction_observer
        extra["friction_observer"] = args.friction_observer
    spec = EpisodeSpec(
        robot=args.robot,
        controller=args.controller,
        duration_s=args.duration,
        command=constant_command(args.vx, args.vy, args.yaw_rate),
        perturbations=perturbations_from_args(args),
        seed=args.seed,
        controller_options=options,
        dt=args.dt,
        plant_mjcf=_plant_mjcf(args),
        **_state_options(args),
        start=args.start,
        sit_down_at_s=args.sit_down_at,
    )
    return _run_and_finish(spec, args, extra)


def read_friction_model(path: Path):
    """A ``wbc.classical.JointFrictionModel`` from JSON: its fields (``damping``, ``coulomb``, ``eps``), or
    an ``hwbc identify`` result (the model under ``friction_model``)."""
    from robots.dataclass_io import from_dict
    from wbc.classical import JointFrictionModel

    try:
        data = _read_json(path)
        return from_dict(JointFrictionModel, data.get("friction_model", data), where=str(path))
    except (OSError, ValueError, TypeError, AttributeError) as e:
        raise ValueError(f"cannot use --friction-model {path}: {e}") from e


def _read_json(path: Path) -> dict:
    """A JSON object from ``path`` (NaN, Infinity and overflowing numbers such as 1e999 refused)."""

    def no_constants(name: str) -> float:
        raise ValueError(f"{name} is not a number JSON allows")

    def finite(text: str) -> float:
        value = float(text)
        if not math.isfinite(value):
            raise ValueError(f"{text} is not a finite number")
        return value

    data = json.loads(path.read_text(), parse_constant=no_constants, parse_float=finite)
    if not isinstance(data, dict):
        raise ValueError(f"expected a JSON object, got {type(data).__name__}")
    return data


#: ``hwbc train --base`` choices -> names in :data:`rl_residual.core.CLASSICAL_BASES`.
TRAIN_BASES = {
    "classical": "full_rate_classical_factory",
    "classical_tuned": "full_rate_tuned_classical_factory",
    "classical_100hz": "rl_classical_factory",
}
#: ``hwbc train --algorithm`` choices: :data:`rl_residual.config.ALGORITHMS` (a copy, so that building the
#: parser imports no RL code; a test keeps them equal).
TRAIN_ALGORITHMS = ("ppo", "sac")


def _cmd_train(args: argparse.Namespace) -> int:
    from rl_residual import EnvCfg, train
    from rl_residual.core import classical_base
    from rl_residual.training import RUN_MARKERS
    from robots.io import check_output_dir

    _check_backend_options(args)
    check_output_dir(args.out, "--out folder", overwrite=args.overwrite, markers=RUN_MARKERS)
    env_cfg = None
    if args.env_cfg is not None:
        try:
            env_cfg = EnvCfg.from_dict(_read_json(args.env_cfg))
        except (OSError, ValueError, TypeError, AttributeError) as e:
            raise ValueError(f"cannot use --env-cfg {args.env_cfg}: {e}") from e
    if args.plant_mjcf is not None:
        from dataclasses import replace

        from robots import load_robot
        from robots.plant_model import PlantModel

        PlantModel.of(load_robot(args.robot), args.plant_mjcf)  # an unmappable model fails before training
        env_cfg = replace(env_cfg or EnvCfg.for_robot(args.robot), plant_mjcf=str(args.plant_mjcf))
    if args.state is not None or args.sensors is not None:
        from dataclasses import replace

        # --state/--sensors over the --env-cfg's (or the robot's) setting, default estimated (EnvCfg.state).
        env_cfg = env_cfg or EnvCfg.for_robot(args.robot)
        state = args.state or env_cfg.state
        if args.sensors is not None and state != "estimated":
            raise ValueError("--sensors is for --state estimated (the true state reads no sensors)")
        env_cfg = replace(env_cfg, state=state, sensors=args.sensors or env_cfg.sensors)
    plant = _given_plant_options(args)
    if plant:
        from dataclasses import replace

        if isinstance(plant.get("com_offset_m"), tuple):
            raise ValueError("hwbc train: --com-offset takes a magnitude (a random direction per episode), not x,y,z")
        env_cfg = env_cfg or EnvCfg.for_robot(args.robot)
        fixed = {k: (float(v), float(v)) for k, v in plant.items()}
        env_cfg = replace(env_cfg, domain_rand=replace(env_cfg.domain_rand, **fixed))
    train_cfg = None
    if args.train_cfg is not None:
        from rl_residual.config import SacCfg, TrainCfg

        cfg_cls = SacCfg if args.algorithm == "sac" else TrainCfg
        try:
            train_cfg = cfg_cls.from_dict(_read_json(args.train_cfg), cfg_cls.for_robot(args.robot))
        except (OSError, ValueError, TypeError, AttributeError) as e:
            raise ValueError(f"cannot use --train-cfg {args.train_cfg} with --algorithm {args.algorithm}: {e}") from e
    from robots.io import sigterm_as_interrupt

    with sigterm_as_interrupt():  # `kill PID` stops a background run as Ctrl-C does (checkpoints kept)
        result = _train_from_args(train, classical_base, args, env_cfg, train_cfg)
    print(f"checkpoint: {result.checkpoint}\nONNX: {result.onnx}\nTorchScript: {result.torchscript}")
    print(f"run it: hwbc run {args.robot} --controller {args.mode} --policy {result.onnx}")
    return 0


def _train_from_args(train, classical_base, args: argparse.Namespace, env_cfg, train_cfg):
    """``rl_residual.train`` with the parsed ``hwbc train`` options."""
    return train(
        args.robot,
        mode=args.mode,
        iterations=args.iterations,
        num_envs=args.num_envs,
        num_workers=args.workers,
        out_dir=args.out,
        resume=args.resume,
        seed=args.seed,
        classical_factory=classical_base(TRAIN_BASES[args.base]) if args.mode == "hybrid" else None,
        env_cfg=env_cfg,
        train_cfg=train_cfg,
        overwrite=args.overwrite,
        backend=args.backend,
        ray_address=args.ray_address,
        algorithm=args.algorithm,
    )


def _pure_rl_row(robot: str, controllers: list[str], args: argparse.Namespace) -> list[str]:
    """The ``pure_rl`` row runs an external policy when ``--pure-rl-policy`` is a YAML spec, or when the
    robot has no pure-RL policy of ours but its profile names an external one (G1: unitree_rl_gym's)."""
    from hwbc.runner import default_policy
    from robots.profiles import get_profile

    if "pure_rl" not in controllers:
        return controllers
    spec = args.pure_rl_policy if str(args.pure_rl_policy or "").endswith((".yaml", ".yml")) else None
    own = args.pure_rl_policy if spec is None else None
    if spec is not None:
        args.policy_spec, args.pure_rl_policy = spec, None
    elif own is None and not default_policy(robot, "pure_rl").is_file() and get_profile(robot).external_policy_spec:
        spec_name = get_profile(robot).external_policy_spec
        print(f"pure_rl: no {robot} pure-RL policy of ours; running the external policy {spec_name} (its profile's)")
    else:
        return controllers
    return ["external" if c == "pure_rl" else c for c in controllers]


def _chosen_scenarios(names: str | None, files: list[Path] | None) -> list[str] | str:
    """``--scenarios`` / ``--scenario-file``: a file's scenarios are added to the registry and, unless
    ``--scenarios`` names others, are the ones run."""
    from hwbc.scenarios import load_scenarios

    loaded: list[str] = []
    for path in files or []:
        try:
            loaded += list(load_scenarios(path, register=True))
        except (OSError, ValueError, TypeError) as e:
            raise ValueError(f"cannot read scenario file {path}: {e}") from e
    if names is None:
        return loaded or "all"
    return "all" if names == "all" else [s for s in names.split(",") if s]


def _cmd_compare(args: argparse.Namespace) -> int:
    from hwbc.compare import OUTPUT_MARKERS, compare
    from hwbc.runner import COMPARE_STATE
    from robots.io import check_output_dir

    _check_backend_options(args)
    scenarios = _chosen_scenarios(args.scenarios, args.scenario_file)  # inputs first, then the output folder
    plant = _given_plant_options(args)
    if plant:
        from dataclasses import replace

        from hwbc.scenarios import available_scenarios, get_scenario

        names = available_scenarios() if scenarios == "all" else scenarios
        scenarios = [replace(get_scenario(n), **plant) for n in names]
    check_output_dir(args.out, "--out folder", overwrite=args.overwrite, markers=OUTPUT_MARKERS)
    controllers = _pure_rl_row(args.robot, [c for c in args.controllers.split(",") if c], args)
    results = compare(
        args.robot,
        controllers,
        scenarios,
        seeds=args.seeds,
        out_dir=args.out,
        policy=args.policy,
        pure_rl_policy=args.pure_rl_policy,
        pure_rl_policy_spec=args.policy_spec,
        external_policy_path=args.external_policy,
        video=args.video,
        video_duration_s=args.video_duration,
        workers=args.workers,
        progress=not args.no_progress,
        duration_s=args.duration,
        dt=args.dt,
        overwrite=args.overwrite,
        plant_mjcf=args.plant_mjcf,
        backend=args.backend,
        ray_address=args.ray_address,
        **_state_options(args, COMPARE_STATE),
    )
    print((Path(args.out) / "results.md").read_text())
    for f in results["files"]:
        print(f"wrote {f}")
    if results.get("errors"):
        print(f"hwbc: {len(results['errors'])} episode(s) failed twice (error rows in results.json)", file=sys.stderr)
        return 1
    return 0


def _cmd_tune(args: argparse.Namespace) -> int:
    from hwbc.tune import tune

    if args.controller != "classical":
        raise ValueError(f"hwbc tune searches the classical controller only; got --controller {args.controller!r}")
    doc = tune(
        args.robot,
        args.scenario_file,
        trials=args.trials,
        seeds=args.seeds,
        out_dir=args.out,
        workers=args.workers,
        resume=args.resume,
        overwrite=args.overwrite,
        progress=not args.no_progress,
        duration_s=args.duration,
        sampler_seed=args.sampler_seed,
        rerank=args.rerank,
        rerank_seeds=args.rerank_seeds,
        rerank_extra=args.rerank_extra_scenarios,
        fixed=dict(args.fix or []),
        local=args.local,
        rerank_include=args.rerank_include or (),
    )
    score, study = doc["score"], doc["study"]
    if "rerank" in doc:
        rr = doc["rerank"]
        chosen = f"trial {rr['best_trial']}" if rr["best_trial"] is not None else rr["best_file"]
        included = f" and {len(rr['include'])} included file(s)" if rr.get("include") else ""
        print(
            f"re-ranked the top {rr['k']} trials{included} on seeds {rr['seeds']}: {chosen} "
            f"(the study's best: trial {rr['study_best_trial']})"
        )
        print((Path(args.out) / "rerank.md").read_text().split("\n\n")[-1].rstrip())
    best = doc["rerank"]["best_trial"] if "rerank" in doc else study["best_trial"]
    best = f"trial {best} of {study['complete']}" if best is not None else doc["rerank"]["best_file"]
    print(
        f"best {best}: score {score['value']:.3f} (untuned 0), wins "
        f"{score['wins']}, survival losses {score['losses']}, survival {score['survived']:g} vs "
        f"{score['reference_survived']:g}, tracking sum {score['tracking_sum']:.4f} vs "
        f"{score['reference_tracking_sum']:.4f}, nominal ratio {score['nominal_ratio']:.3f}"
    )
    for f in ("best_config.json", "history.png", "study.db", *(("rerank.md",) if "rerank" in doc else ())):
        print(f"wrote {Path(args.out) / f}")
    return 0


def _cmd_identify(args: argparse.Namespace) -> int:
    from hwbc.identify import ChirpCfg, identify_joint_friction
    from robots.io import atomic_write_json, check_output_file
    from robots.sim import Perturbations

    if args.json:
        check_output_file(args.json, "--json file", overwrite=args.overwrite)
    pert = Perturbations(**{k: v for k, v in plant_options_from_args(args).items() if k != "motor_strength"})
    result = identify_joint_friction(args.robot, pert, ChirpCfg(duration_s=args.duration), dt=args.dt)
    print(
        f"{result['robot']}: {result['samples']} samples; per joint: damping [N m s/rad], friction [N m], "
        "armature [kg m^2] (+- standard error)"
    )
    for j in result["joints"]:
        print(
            f"  {j['name']:28s} {j['damping']:8.4f} +- {j['damping_se']:.4f}  {j['coulomb']:8.4f} +- "
            f"{j['coulomb_se']:.4f}  {j['armature']:8.5f} +- {j['armature_se']:.5f}"
        )
    if args.json:
        atomic_write_json(args.json, result, indent=2)
        print(f"wrote {args.json} (use it: hwbc run {args.robot} --friction-model {args.json})")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from rl_residual import export_checkpoint

    onnx_path, jit_path = export_checkpoint(args.checkpoint, args.out, overwrite=args.overwrite)
    print(f"ONNX: {onnx_path}\nTorchScript: {jit_path}")
    return 0


def _cmd_view(args: argparse.Namespace) -> int:
    from hwbc.viewer import check_display, view

    check_display()  # before the robot models load: a headless machine gets its one-line error at once
    result = view(
        args.robot,
        args.controller,
        (args.vx, args.vy, args.yaw_rate),
        duration_s=args.duration,
        gait=args.gait,
        start=args.start,
    )
    vx, vy, wz = result["command"]
    fell = ", fell" if result["fell"] else ""
    print(
        f"viewer closed after {result['simulated_s']:.2f} s simulated (last command vx {vx:+.2f} vy {vy:+.2f} "
        f"yaw {wz:+.2f}{fell})"
    )
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from hwbc.demo import demo

    return demo()


def _add_backend_options(p: argparse.ArgumentParser, what: str) -> None:
    """``--backend local|ray`` and ``--ray-address`` (robots.cluster)."""
    p.add_argument(
        "--backend",
        choices=("local", "ray"),  # robots.cluster.BACKENDS (not imported: parsing stays light)
        default="local",
        metavar="local|ray",
        help=f"where the {what} run: local processes, or Ray (pip install 'hybrid-wbc[ray]')",
    )
    p.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDR",
        help="--backend ray: the cluster to join (auto, HOST:6379, ray://HOST:10001; see `ray start --head`); "
        "default: a Ray instance on this machine",
    )


def _check_backend_options(args: argparse.Namespace) -> None:
    if args.ray_address is not None and args.backend != "ray":
        raise ValueError("--ray-address needs --backend ray")
    if args.backend == "ray":
        from robots.cluster import require_ray

        require_ray()


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="hwbc", description="hybrid-wbc: classical MPC+WBC and residual RL for legged robots in MuJoCo"
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("robots", help="list the robots (DoF, mass, contact frames)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_cmd_robots)

    p = sub.add_parser(
        "stand",
        parents=[_output_parser(5.0), _perturbation_parser()],
        help="hold the nominal pose (PD + gravity compensation)",
        formatter_class=_HelpFormatter,
    )
    p.add_argument("robot", help="robot name ({robots})")
    _add_plant_mjcf(p)
    p.set_defaults(func=_cmd_stand)

    p = sub.add_parser(
        "run",
        parents=[_output_parser(10.0), _perturbation_parser()],
        help="run a controller on a velocity command",
        formatter_class=_HelpFormatter,
    )
    p.add_argument("robot", help="robot name ({robots})")
    p.add_argument("--controller", default="classical", help="controller ({controllers})")
    p.add_argument("--vx", type=_symmetric(MAX_SPEED_MPS, "m/s"), default=0.0, help="forward velocity command [m/s]")
    p.add_argument("--vy", type=_symmetric(MAX_SPEED_MPS, "m/s"), default=0.0, help="lateral velocity command [m/s]")
    p.add_argument("--yaw-rate", type=_symmetric(MAX_YAW_RATE, "rad/s"), default=0.0, help="yaw-rate command [rad/s]")
    p.add_argument("--gait", default=None, help="gait name (default: the robot's walking gait)")
    p.add_argument(
        "--gait-schedule",
        type=_gait_schedule,
        default=None,
        metavar="T:GAIT,...",
        help="classical: switch gaits on the fly, e.g. 0:trot,5:bound,8:trot (each switch waits until all "
        "feet stand, then starts the new gait's cycle)",
    )
    p.add_argument(
        "--policy",
        default=None,
        help="policy (.onnx / TorchScript .pt / checkpoint) for hybrid, pure_rl or external; default: the shipped one",
    )
    p.add_argument("--policy-spec", default=None, help="external-policy YAML (default for g1: unitree_g1)")
    p.add_argument(
        "--friction-model",
        type=Path,
        default=None,
        metavar="JSON",
        help="classical: compensate this joint friction model (D qd + F tanh(qd/eps); an `hwbc identify` result "
        'or {"damping": D, "coulomb": F})',
    )
    p.add_argument(
        "--friction-observer",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="classical: estimate the joint friction online and compensate it once its gate opens "
        "(wbc/friction.py); default: the robot profile's (on for the Go2 and G1)",
    )
    _add_plant_mjcf(p)
    _add_state_options(p)
    # Operating modes (wbc.modes): start from a pose of the robot's profile, stand up, walk; sit down.
    p.add_argument(
        "--start",
        default=None,
        metavar="POSE",
        help="start in this pose of the robot's profile (go2: lying, g1: crouched), stand up, then run the "
        "controller; metrics over the locomotion phase (default: standing)",
    )
    p.add_argument(
        "--sit-down-at",
        type=_number(0.0, MAX_DURATION_S, unit="s"),
        default=None,
        metavar="S",
        help="end locomotion at this time and sit down (go2: to lying, then damped; g1: the walk stops in "
        "double support, then to crouched, held)",
    )
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser(
        "train",
        parents=[_plant_parser()],
        help="train a residual (hybrid) or pure-RL policy with rsl_rl PPO or SAC",
        formatter_class=_HelpFormatter,
    )
    p.add_argument("robot", help="robot name ({robots})")
    p.add_argument("--mode", choices=("hybrid", "pure_rl"), default="hybrid", help="what the policy outputs")
    p.add_argument(
        "--iterations",
        type=_number(1, 10**7, integer=True),
        default=500,
        help="iterations (each: num_steps_per_env steps of every env, then the PPO or SAC updates)",
    )
    p.add_argument(
        "--algorithm",
        choices=TRAIN_ALGORITHMS,
        default="ppo",
        help="rsl_rl PPO (OnPolicyRunner, TrainCfg) or SAC (OffPolicyRunner, SacCfg); --algorithm sac "
        "--resume <PPO checkpoint or exported policy.onnx> fine-tunes a PPO actor with SAC",
    )
    p.add_argument("--num-envs", type=_number(1, 100_000, integer=True), default=32, help="parallel environments")
    p.add_argument("--workers", type=_number(0, 1024, integer=True), default=2, help="worker processes (0: in-process)")
    p.add_argument(
        "--out",
        type=Path,
        default=Path("runs/train"),
        help="run folder (checkpoints, TensorBoard, export); must be empty or new unless --overwrite",
    )
    p.add_argument(
        "--overwrite", action="store_true", help="replace a non-empty --out (as a whole, once the run has finished)"
    )
    p.add_argument(
        "--resume",
        type=Path,
        default=None,
        help="checkpoint to continue from (model_<it>.pt; or an exported PPO policy.onnx: its actor, a fresh critic)",
    )
    p.add_argument("--seed", type=_number(0, MAX_SEED, integer=True), default=0, help="random seed")
    p.add_argument(
        "--env-cfg",
        type=Path,
        default=None,
        metavar="JSON",
        help="environment config (a run's env_cfg.json; missing keys = defaults); default: the robot's",
    )
    p.add_argument(
        "--train-cfg",
        type=Path,
        default=None,
        metavar="JSON",
        help='PPO settings (TrainCfg field names, e.g. a run\'s ppo_cfg.json or {"entropy_coef": 0.0}), or with '
        "--algorithm sac SAC settings (SacCfg, e.g. a run's sac_cfg.json); missing keys = the robot's defaults",
    )
    p.add_argument(
        "--base",
        choices=tuple(TRAIN_BASES),
        default="classical",
        help="hybrid: the classical controller under the residual (classical = the profile's untuned config "
        "at full rate, the shipped residuals' base, i.e. `classical_untuned`; classical_tuned = the shipped "
        "tuned parameters, wbc/tuned/<robot>.json, at full rate; classical_100hz = Go2 WBC at 100 Hz, faster "
        "to train)",
    )
    _add_backend_options(p, "environment workers (--workers of them)")
    _add_plant_mjcf(p)
    _add_state_options(
        p, default="estimated: the policy and the classical base read the sensors + estimator, the critic the truth"
    )
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser(
        "compare",
        parents=[_plant_parser()],
        help="compare controllers over scenarios x seeds (results.json, results.md, plots, video); the "
        "plant-model options replace every scenario's",
        formatter_class=_HelpFormatter,
    )
    p.add_argument("robot", help="robot name ({robots})")
    p.add_argument("--controllers", default="classical", help="comma-separated ({controllers})")
    p.add_argument(
        "--scenarios",
        default=None,
        help="comma-separated or 'all' ({scenarios}); default: all, or the --scenario-file's",
    )
    p.add_argument(
        "--scenario-file",
        type=Path,
        action="append",
        metavar="YAML",
        help="extra scenarios (hwbc.scenarios.load_scenarios format, e.g. examples/validation_scenarios.yaml); "
        "repeatable",
    )
    p.add_argument(
        "--seeds", type=_number(1, 10_000, integer=True), default=3, help="seeds per scenario and controller (0 .. n-1)"
    )
    p.add_argument(
        "--out", type=Path, default=Path("out/compare"), help="output folder; must be empty or new unless --overwrite"
    )
    p.add_argument(
        "--overwrite", action="store_true", help="replace a non-empty --out (as a whole, once the comparison is done)"
    )
    p.add_argument("--duration", type=_DURATION, default=None, metavar="S", help="override every scenario's duration")
    p.add_argument("--policy", default=None, help="hybrid policy (default: the shipped one)")
    p.add_argument(
        "--pure-rl-policy",
        default=None,
        help="pure_rl row: our policy file, or an external-policy SPEC.yaml (runs it through the adapter); "
        "default: the shipped one (G1: unitree_rl_gym's pretrained policy)",
    )
    p.add_argument("--policy-spec", default=None, help="external-policy YAML (None: unitree_g1 for the g1)")
    p.add_argument("--external-policy", default=None, help="external policy file (overrides the YAML's policy_path)")
    p.add_argument("--video", action="store_true", help="side-by-side MP4 of the controllers (first seed)")
    p.add_argument(
        "--video-duration", type=_DURATION, default=None, metavar="S", help="render only the first S seconds"
    )
    p.add_argument(
        "--workers",
        type=_number(1, 1024, integer=True),
        default=None,
        help="worker processes, >= 1 (1: in-process; default: one per core)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_plant_mjcf(p)
    p.add_argument(
        "--dt", type=_DT, default=0.002, metavar="S", help="physics timestep [s]; must divide every controller's period"
    )
    _add_backend_options(p, "episodes (on Ray: --workers = CPUs started here, or episodes in flight on a cluster)")
    _add_state_options(p, default="estimated, for every controller")
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser(
        "tune",
        help="search the classical controller's config on held-out scenarios (Optuna TPE, SQLite storage in "
        "--out: rerunning the same command continues the study)",
        formatter_class=_HelpFormatter,
    )
    p.add_argument("robot", help="robot name ({robots})")
    p.add_argument("--controller", default="classical", help="the controller to tune (classical)")
    p.add_argument(
        "--scenario-file",
        type=Path,
        required=True,
        action="append",
        metavar="YAML",
        help="scenarios to tune on (held out); repeat it to tune on several files' scenarios (names distinct)",
    )
    p.add_argument(
        "--trials",
        type=_number(1, 100_000, integer=True),
        default=60,
        help="complete trials the study holds at the end (the untuned trial 0 included)",
    )
    p.add_argument("--seeds", type=_number(1, 1000, integer=True), default=1, help="seeds per scenario (0 .. n-1)")
    p.add_argument("--out", type=Path, default=Path("out/tune"), help="study folder (study.db, best_config.json)")
    p.add_argument("--resume", action="store_true", help="continue the study in --out (refuse to start a new one)")
    p.add_argument("--overwrite", action="store_true", help="replace a --out that holds a different study")
    p.add_argument("--duration", type=_DURATION, default=None, metavar="S", help="override every scenario's duration")
    p.add_argument(
        "--workers",
        type=_number(1, 1024, integer=True),
        default=None,
        help="episode worker processes, >= 1 (1: in-process; default: one per core)",
    )
    p.add_argument("--sampler-seed", type=_number(0, MAX_SEED, integer=True), default=0, help="TPE seed")
    p.add_argument(
        "--rerank",
        type=_number(0, 10_000, integer=True),
        default=0,
        metavar="K",
        help="after the search, re-run the top K trials (and the untuned config) on --rerank-seeds seeds of the "
        "same scenarios and write the best of that ranking, by the same score, as best_config.json (table: "
        "rerank.md; episodes cached in rerank/, so a rerun or a larger K reuses them); 0: the study's best",
    )
    p.add_argument(
        "--rerank-seeds",
        type=_number(2, 1000, integer=True),
        default=3,
        metavar="S",
        help="seeds 0 .. S-1 per scenario for --rerank (more than --seeds)",
    )
    p.add_argument(
        "--rerank-extra-scenarios",
        type=Path,
        default=None,
        metavar="YAML",
        help="scenarios the --rerank step runs besides --scenario-file's (held out from the search too; "
        "names distinct from the study's)",
    )
    p.add_argument(
        "--rerank-include",
        type=Path,
        action="append",
        metavar="JSON",
        help="a tuned-parameter file (wbc/tuned/<robot>.json or best_config.json form, its speed_schedule_mps "
        "included) that the --rerank step scores as one more candidate row, by the same rule on the same "
        "episodes; it may be chosen as best_config.json (repeatable; the study is unchanged)",
    )
    p.add_argument(
        "--fix",
        type=_name_value,
        action="append",
        metavar="NAME=VALUE",
        help="hold a search parameter at VALUE instead of sampling it (repeatable; names: wbc.search_space)",
    )
    p.add_argument(
        "--local",
        type=_number(1.0, 100.0, lo_open=True),
        default=None,
        metavar="F",
        help="local search: every range narrowed to [u/F, u*F] around the untuned value u (F > 1)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_tune)

    p = sub.add_parser(
        "identify",
        parents=[_plant_parser()],
        help="fit joint damping, friction and armature from a chirp on the robot in the air (the plant-model "
        "options give the robot to identify)",
        formatter_class=_HelpFormatter,
    )
    p.add_argument("robot", help="robot name ({robots})")
    p.add_argument("--json", type=Path, metavar="OUT.json", help="write the fit (hwbc run --friction-model reads it)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --json file")
    p.add_argument("--duration", type=_number(0.5, 600.0, unit="s"), default=4.0, metavar="S", help="chirp length [s]")
    p.add_argument("--seed", type=_number(0, MAX_SEED, integer=True), default=0, help="seed of the random plant draws")
    p.add_argument("--dt", type=_DT, default=0.002, metavar="S", help="physics timestep [s]")
    p.set_defaults(func=_cmd_identify)

    p = sub.add_parser("export", help="export a training checkpoint's actor to ONNX and TorchScript")
    p.add_argument("checkpoint", type=Path, help="model_<it>.pt written by `hwbc train`")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: <run>/exported)")
    p.add_argument("--overwrite", action="store_true", help="replace policy.onnx / policy.pt already in the folder")
    p.set_defaults(func=_cmd_export)

    p = sub.add_parser(
        "view",
        help="run a controller live in MuJoCo's interactive viewer (keys: arrows/WASD velocity, Q/E yaw, X stop, "
        "G gait, P push; needs a display)",
        formatter_class=_HelpFormatter,
    )
    p.add_argument("robot", help="robot name ({robots})")
    p.add_argument("--controller", default="classical", help="controller ({controllers})")
    p.add_argument("--gait", default=None, help="gait name (default: the robot's walking gait)")
    p.add_argument("--vx", type=_symmetric(MAX_SPEED_MPS, "m/s"), default=0.0, help="initial forward command [m/s]")
    p.add_argument("--vy", type=_symmetric(MAX_SPEED_MPS, "m/s"), default=0.0, help="initial lateral command [m/s]")
    p.add_argument("--yaw-rate", type=_symmetric(MAX_YAW_RATE, "rad/s"), default=0.0, help="initial yaw rate [rad/s]")
    p.add_argument(
        "--duration",
        type=_DURATION,
        default=None,
        metavar="S",
        help="stop after S simulated seconds (default: until the window is closed)",
    )
    p.add_argument("--start", default=None, metavar="POSE", help="start in this pose and stand up (as hwbc run)")
    p.set_defaults(func=_cmd_view)

    p = sub.add_parser("demo", help="the main job: a short demonstration run (what `make demo` runs)")
    p.set_defaults(func=_cmd_demo)
    return parser


def _one_line(exc: BaseException, limit: int = 500) -> str:
    """The exception's message on one line (some library messages span paragraphs)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def main(argv: list[str] | None = None) -> int:
    """Run the ``hwbc`` command line; returns the exit code.

    User errors (bad options, unreadable or unsafe files, outputs that would be overwritten) end in one
    line on stderr and exit code 2, a Ctrl-C in ``hwbc: interrupted`` and 130. ``HWBC_TRACEBACK=1``
    re-raises instead (debugging).
    """
    try:
        try:
            args = build_parser().parse_args(argv)
        except SystemExit as exc:  # --help, or a usage error already printed on one line
            return exc.code if isinstance(exc.code, int) else 2
        return int(args.func(args) or 0)
    except KeyboardInterrupt as exc:
        if os.environ.get("HWBC_TRACEBACK"):
            raise
        kept = getattr(exc, "staged", None)
        note = f" (earlier outputs untouched; the complete checkpoints so far are in {kept})" if kept else ""
        print(f"hwbc: interrupted{note}", file=sys.stderr)
        return 130
    except (ValueError, OSError) as exc:
        if os.environ.get("HWBC_TRACEBACK"):
            raise
        print(f"hwbc: error: {_one_line(exc)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
