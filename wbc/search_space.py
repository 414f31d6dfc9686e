"""The classical controller's tunable parameters, declared once, and the tuned parameters shipped as data.

:data:`SEARCH_SPACE` lists what ``hwbc tune`` searches (:mod:`hwbc.tune`): each :class:`Param` names a
:class:`~wbc.classical.ClassicalConfig` quantity, a range and whether it is sampled on a log scale.
Ranges are either absolute (``"value"``: friction coefficient, swing height, gait period ...) or factors on
the robot's untuned value (``"scale"``: gains and weights, whose sensible magnitudes differ per robot);
so one space serves every robot. :func:`apply_params` turns a ``{name: value}`` sample into a validated
``ClassicalConfig`` over the untuned one.

Friction: the coefficient both pyramids assume is the robot profile's ``contact_mu`` (the ground the
controller is told it stands on, one place: issue 21 item 4), not a searched gain; ``wbc_mu_ratio`` <= 1
makes the WBC's cone at most as wide as the MPC's: the WBC must not ask the ground for forces the MPC's
plan did not assume. A sample or tuned file that names ``contact_mu`` is refused (:data:`GROUND_PARAMS`);
a study that searched it before it left the space (``hwbc tune``'s legacy space) is used *projected*
(:func:`project_params`: the parameter dropped, i.e. the profile's value).

Tuned parameters: ``wbc/tuned/<robot>.json`` (package data, read as JSON, never executed):
``{"params": {name: value}, "default": bool, "study": {...}}``; ``hwbc tune --out DIR`` writes the same
form as ``DIR/best_config.json``. ``"default": true`` makes the tuned parameters the ``classical``
controller's (:func:`classical_config`); ``classical_untuned`` always runs the profile's config.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

from robots import Robot

__all__ = [
    "GROUND_PARAMS",
    "LEGACY_SPACE",
    "SEARCH_SPACE",
    "TUNED_DIR",
    "Param",
    "apply_params",
    "check_params",
    "classical_config",
    "load_tuned",
    "param_names",
    "project_params",
    "restrict_space",
    "scheduled_config",
    "untuned_values",
]

#: Where the tuned parameters of each robot are shipped (``<robot>.json``).
TUNED_DIR = Path(__file__).resolve().parent / "tuned"

_MPC_WEIGHT_GROUPS = {"orientation": (0, 1, 2), "position": (3, 4, 5), "angular_velocity": (6, 7, 8)}
_MPC_WEIGHT_GROUPS["linear_velocity"] = (9, 10, 11)


@dataclass(frozen=True)
class Param:
    """One searched quantity.

    Attributes:
        name: the parameter's name in samples and in the tuned JSON.
        low, high: range (0 < low < high for log scales).
        log: sample ``log(value)`` uniformly (gains, weights) rather than the value.
        kind: ``"value"``: the parameter is the quantity itself; ``"scale"``: a factor on the robot's
            untuned value (1 = untuned).
        doc: what it sets, with units.
    """

    name: str
    low: float
    high: float
    log: bool = False
    kind: Literal["value", "scale"] = "value"
    doc: str = ""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
            raise ValueError(f"search parameter {self.name!r}: need finite low < high, got [{self.low}, {self.high}]")
        if self.log and not self.low > 0.0:
            raise ValueError(f"search parameter {self.name!r}: a log range needs low > 0, got {self.low}")
        if self.kind not in ("value", "scale"):
            raise ValueError(f"search parameter {self.name!r}: kind must be 'value' or 'scale', got {self.kind!r}")

    def contains(self, x: float) -> bool:
        return math.isfinite(x) and self.low - 1e-12 <= x <= self.high + 1e-12


def _scale(name: str, lo: float, hi: float, doc: str) -> Param:
    return Param(name, lo, hi, log=True, kind="scale", doc=doc)


#: Parameters that are the assumed ground, not gains: never searched, refused in a sample or tuned file
#: (name -> why). Trials of a study that searched them are used without them (:func:`project_params`).
GROUND_PARAMS: dict[str, str] = {
    "contact_mu": "the friction coefficient the controller assumes is the robot profile's contact_mu "
    "(robots/profiles.py), not a tuned parameter",
}

#: The searched parameters (names, ranges, log/linear). Scale ranges span 2x (gains) to 4x (weights) each
#: way around the untuned values.
SEARCH_SPACE: tuple[Param, ...] = (
    Param("wbc_mu_ratio", 0.7, 1.0, doc="WBC mu / MPC mu (<= 1: the WBC's cone is never wider)"),
    *(
        _scale(f"mpc_w_{g}", 0.33, 3.0, f"factor on the MPC's {g} state weights")
        for g in ("orientation", "position", "angular_velocity", "linear_velocity")
    ),
    _scale("mpc_alpha", 0.25, 4.0, "factor on the MPC's force weight alpha"),
    _scale("wbc_kp_base", 0.5, 2.0, "factor on the WBC base-position kp (kd follows sqrt: same damping ratio)"),
    _scale("wbc_kp_base_rot", 0.5, 2.0, "factor on the WBC base-orientation kp (kd follows sqrt)"),
    _scale("wbc_kp_swing", 0.5, 2.0, "factor on the WBC swing-foot kp (kd follows sqrt)"),
    _scale("wbc_w_swing", 0.25, 4.0, "factor on the WBC swing-task weight"),
    _scale("wbc_w_force", 0.25, 4.0, "factor on the WBC contact-force reference weight"),
    _scale("wbc_w_posture", 0.25, 4.0, "factor on the WBC posture-task weight"),
    _scale("kp_stance", 0.5, 2.0, "factor on the stance-leg joint PD kp [N m/rad]"),
    _scale("kd_stance", 0.5, 2.0, "factor on the stance-leg joint PD kd [N m s/rad]"),
    _scale("kp_swing", 0.5, 2.0, "factor on the swing-leg joint PD kp [N m/rad]"),
    _scale("kd_swing", 0.5, 2.0, "factor on the swing-leg joint PD kd [N m s/rad]"),
    _scale("swing_height", 0.6, 1.5, "factor on the swing apex height [m]"),
    _scale("raibert_gain", 0.33, 3.0, "factor on the Raibert velocity-feedback gain k_velocity [s]"),
    _scale("gait_period", 0.8, 1.25, "factor on the gait period [s]"),
)

#: The space before ``contact_mu`` left it (sessions 5-8: the committed Go2 study searched this one); only
#: so that ``hwbc tune`` recognises (fingerprints) such a study and uses its trials projected.
LEGACY_SPACE: tuple[Param, ...] = (
    Param("contact_mu", 0.2, 0.7, doc="friction coefficient of the MPC's and the WBC's pyramids"),
    *SEARCH_SPACE,
)


def project_params(params: Mapping[str, object]) -> dict[str, object]:
    """``params`` without the :data:`GROUND_PARAMS` (a trial of a study that searched them, projected onto
    :data:`SEARCH_SPACE`: the profile's values stand instead)."""
    return {k: v for k, v in params.items() if k not in GROUND_PARAMS}


def param_names() -> list[str]:
    return [p.name for p in SEARCH_SPACE]


def _by_name() -> dict[str, Param]:
    return {p.name: p for p in SEARCH_SPACE}


def check_params(params: Mapping[str, object], where: str = "tuned parameters") -> dict[str, float]:
    """``params`` as floats after checking every name is a :data:`SEARCH_SPACE` parameter and every value is
    inside its range (a subset is fine: the others stay untuned).

    Raises:
        ValueError: an unknown name (the message lists the valid ones) or a value out of range.
    """
    space = _by_name()
    out: dict[str, float] = {}
    for k, v in params.items():
        if k in GROUND_PARAMS:
            raise ValueError(f"{where}: {k!r} is not tunable: {GROUND_PARAMS[k]}")
        if k not in space:
            raise ValueError(f"{where}: unknown parameter {k!r}; valid: {', '.join(space)}")
        try:
            x = float(v)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise ValueError(f"{where}: {k} must be a number, got {v!r}") from None
        p = space[k]
        if not p.contains(x):
            raise ValueError(f"{where}: {k} = {x:g} is outside its range [{p.low:g}, {p.high:g}]")
        out[k] = x
    return out


def restrict_space(
    center: Mapping[str, float],
    fixed: Mapping[str, object] | None = None,
    local: float | None = None,
    space: Sequence[Param] = SEARCH_SPACE,
) -> tuple[Param, ...]:
    """The parameters a restricted search samples: ``space`` without the ``fixed`` ones (held at their
    values) and, with ``local``, each range narrowed to ``[c / local, c * local]`` around its ``center``
    value ``c`` (a trust region around the untuned point, :func:`untuned_values`), within the declared
    range. Why: with many scenarios held to the nominal bound, samples from the full ranges rarely stay
    within it (the G1 study of session 10: 0 of 27); a local search refines the untuned config instead.

    Args:
        center: ``{name: value}`` for every parameter of ``space`` (the untuned point).
        fixed: ``{name: value}`` held constant (checked like a tuned file: names and ranges).
        local: the trust-region factor, > 1; None: the declared ranges.

    Raises:
        ValueError: an unknown or out-of-range fixed parameter, ``local`` <= 1 or not finite, a centre
            value missing or outside its range, or nothing left to sample.
    """
    fixed_p = check_params(fixed or {}, "fixed parameters")
    if local is not None and not (math.isfinite(float(local)) and float(local) > 1.0):
        raise ValueError(f"the local search factor must be a finite number > 1, got {local}")
    out: list[Param] = []
    for p in space:
        if p.name in fixed_p:
            continue
        if local is not None:
            c = center.get(p.name)
            if c is None or not p.contains(float(c)):
                raise ValueError(f"restrict_space: centre value of {p.name!r} missing or outside its range: {c}")
            lo, hi = max(p.low, float(c) / float(local)), min(p.high, float(c) * float(local))
            p = replace(p, low=lo, high=hi)
        out.append(p)
    if not out:
        raise ValueError("every search parameter is fixed: nothing to search")
    return tuple(out)


def untuned_values(base: object) -> dict[str, float]:
    """The point of :data:`SEARCH_SPACE` that reproduces ``base`` (a ``ClassicalConfig``): all scales 1,
    ``wbc_mu_ratio`` = WBC mu / MPC mu (clipped into the range)."""
    cfg = base
    out = {p.name: 1.0 for p in SEARCH_SPACE if p.kind == "scale"}
    space = _by_name()
    ratio = space["wbc_mu_ratio"]
    out["wbc_mu_ratio"] = min(max(cfg.wbc.mu / cfg.mpc.mu, ratio.low), ratio.high)
    return out


def apply_params(robot: Robot, base: object, params: Mapping[str, object]) -> object:
    """``base`` (a ``ClassicalConfig``, the robot's untuned one) with ``params`` applied; unnamed parameters
    keep ``base``'s values. Returns a ``ClassicalConfig`` (validated by its own ``__post_init__``).

    Raises:
        ValueError: see :func:`check_params`.
    """
    from mpc import get_gait

    p = check_params(params)
    cfg = base
    mpc, wbc = cfg.mpc, cfg.wbc
    top: dict[str, object] = {}
    if "wbc_mu_ratio" in p:
        # The MPC keeps the profile's mu (the assumed ground); the WBC's cone is a fraction of it.
        wbc = replace(wbc, mu=mpc.mu * p["wbc_mu_ratio"])
    weights = list(mpc.state_weights)
    for group, idx in _MPC_WEIGHT_GROUPS.items():
        for i in idx:
            weights[i] *= p.get(f"mpc_w_{group}", 1.0)
    mpc = replace(mpc, state_weights=tuple(weights), alpha=mpc.alpha * p.get("mpc_alpha", 1.0))
    w: dict[str, float] = {}
    for task in ("base", "base_rot", "swing"):
        s = p.get(f"wbc_kp_{task}", 1.0)
        w[f"kp_{task}"] = getattr(wbc, f"kp_{task}") * s
        w[f"kd_{task}"] = getattr(wbc, f"kd_{task}") * math.sqrt(s)  # same damping ratio
    for term in ("swing", "force", "posture"):
        w[f"w_{term}"] = getattr(wbc, f"w_{term}") * p.get(f"wbc_w_{term}", 1.0)
    wbc = replace(wbc, **w)
    n_feet = len(robot.config.feet)
    for gain in ("kp_stance", "kd_stance", "kp_swing", "kd_swing"):
        if gain in p:
            value = getattr(cfg, gain)
            if value is None:  # the robot's default PD: a scale of its first-matching (leg) gain
                table = robot.config.kp if gain.startswith("kp") else robot.config.kd
                value = robot.config.gain_for(table, robot.joint_names[0])
            top[gain] = float(value) * p[gain]
    swing = replace(cfg.swing, lift_height=cfg.swing.lift_height * p.get("swing_height", 1.0))
    footstep = replace(cfg.footstep, k_velocity=cfg.footstep.k_velocity * p.get("raibert_gain", 1.0))
    if p.get("gait_period", 1.0) != 1.0:
        period = cfg.gait_period_s or get_gait(cfg.gait, n_feet).period_s
        top["gait_period_s"] = period * p["gait_period"]
    return replace(cfg, mpc=mpc, wbc=wbc, swing=swing, footstep=footstep, **top)


def load_tuned(robot_name: str, path: str | Path | None = None) -> dict | None:
    """The tuned-parameter file of a robot (``wbc/tuned/<robot>.json``, or ``path``), checked; ``None``
    when no file is shipped for it.

    Raises:
        FileNotFoundError: ``path`` is not a file.
        ValueError: not JSON, not the expected form, a ``"robot"`` other than ``robot_name``, parameters
            outside :data:`SEARCH_SPACE`, or a bad ``speed_schedule_mps``.
    """
    f = Path(path) if path is not None else TUNED_DIR / f"{robot_name}.json"
    if not f.is_file():
        if path is not None:
            raise FileNotFoundError(f"tuned-parameter file not found: {f}")
        return None
    try:
        data = json.loads(f.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{f}: not valid JSON ({e.msg} at line {e.lineno})") from None
    if not isinstance(data, dict) or not isinstance(data.get("params"), dict):
        raise ValueError(f"{f}: expected an object with a 'params' mapping")
    if "robot" in data and data["robot"] != robot_name:
        # Scale parameters are factors on a robot's own untuned values: another robot's mean nothing here.
        raise ValueError(f"{f}: tuned parameters for {data['robot']!r}, not {robot_name!r}")
    data["params"] = check_params(data["params"], where=str(f))
    sched = data.get("speed_schedule_mps")
    if sched is not None and not (
        isinstance(sched, list)
        and len(sched) == 2
        and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in sched)
        and 0.0 < sched[0] < sched[1]
    ):
        raise ValueError(f"{f}: speed_schedule_mps must be [v_tuned, v_untuned] with 0 < v_tuned < v_untuned [m/s]")
    data["default"] = bool(data.get("default", False))
    return data


def classical_config(
    robot: Robot,
    variant: Literal["default", "tuned", "untuned"] = "default",
    gait: str | None = None,
    params: Mapping[str, object] | None = None,
    speed_schedule_mps: Sequence[float] | None = None,
) -> object:
    """The classical config of ``robot``: ``"untuned"`` = the profile's (``wbc.default_classical_config``),
    ``"tuned"`` = that with the shipped tuned parameters (a ValueError when none are shipped),
    ``"default"`` = tuned when the shipped file says ``"default": true``, else untuned. ``params`` (a
    search sample, e.g. a trial of ``hwbc tune``, or a tuned file's) are applied over the untuned config
    instead of any file, scheduled by speed with ``speed_schedule_mps`` (a tuned file's
    ``[v_tuned, v_untuned]`` [m/s], :func:`scheduled_config`; None: not scheduled).

    Raises:
        ValueError: bad ``params`` or schedule, or ``speed_schedule_mps`` without ``params`` (a shipped
            file's schedule comes with its parameters).
    """
    from wbc.classical import default_classical_config

    base = default_classical_config(robot, gait)
    if params is not None:
        return scheduled_config(robot, base, params, speed_schedule_mps)
    if speed_schedule_mps is not None:
        raise ValueError("speed_schedule_mps schedules tuned parameters: it needs params")
    if variant == "untuned":
        return base
    if variant not in ("default", "tuned"):
        raise ValueError(f"unknown classical variant {variant!r}; use 'default', 'tuned' or 'untuned'")
    tuned = load_tuned(robot.config.name)
    if tuned is None:
        if variant == "tuned":
            raise ValueError(f"no tuned classical parameters shipped for {robot.config.name} ({TUNED_DIR})")
        return base
    if variant == "tuned" or tuned["default"]:
        return scheduled_config(robot, base, tuned["params"], tuned.get("speed_schedule_mps"))
    return base


#: Levels of a tuned file's speed schedule (:func:`scheduled_config`): the blend from the tuned to the
#: untuned parameters is quantised so that the controller swaps settings a few times per speed ramp
#: (each swap rebuilds the WBC's QP layouts) rather than at every step.
SCHEDULE_LEVELS = 6


def scheduled_config(
    robot: Robot, base: object, params: Mapping[str, object], speed_schedule_mps: Sequence[float] | None = None
) -> object:
    """``params`` applied over ``base`` (:func:`apply_params`), and with ``speed_schedule_mps = (v_tuned,
    v_untuned)`` [m/s] a gain schedule by the commanded speed (``ClassicalConfig.speed_schedule``): the
    tuned parameters up to ``v_tuned`` (the speeds the search validated), ``base``'s from ``v_untuned`` on,
    and between, :data:`SCHEDULE_LEVELS` steps of a blend linear in the speed (scale factors
    geometrically, ``f ** (1 - w)``; ``wbc_mu_ratio`` linearly), each step at the midpoint of its speed
    band. Why: a config tuned on commands up to ``v_tuned`` is not validated above it (the Go2 search's
    narrower WBC cone and lower Raibert gain fall in the 2.5 m/s flying trot), while ``base`` is validated
    over the whole command range (README "Go2 gaits").

    Raises:
        ValueError: bad parameters (:func:`check_params`) or speeds not ``0 < v_tuned < v_untuned``.
    """
    tuned = apply_params(robot, base, params)
    if speed_schedule_mps is None:
        return tuned
    v0, v1 = (float(v) for v in speed_schedule_mps)
    if not (math.isfinite(v0) and math.isfinite(v1) and 0.0 < v0 < v1):
        raise ValueError(f"speed_schedule_mps needs 0 < v_tuned < v_untuned [m/s], got {list(speed_schedule_mps)}")
    p = check_params(params)
    ref = untuned_values(base)
    levels = []
    for k in range(1, SCHEDULE_LEVELS + 1):
        w = k / SCHEDULE_LEVELS  # 1: the untuned parameters
        blend = {
            name: ref[name] + (x - ref[name]) * (1.0 - w) if _by_name()[name].kind == "value" else x ** (1.0 - w)
            for name, x in p.items()
        }
        speed = v0 + (k - 0.5) / SCHEDULE_LEVELS * (v1 - v0)
        levels.append((speed, base if k == SCHEDULE_LEVELS else apply_params(robot, base, blend)))
    return replace(tuned, speed_schedule=tuple(levels))
