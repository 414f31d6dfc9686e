"""External-policy adapter: a TorchScript or ONNX locomotion policy trained elsewhere, run as a Controller.

A small YAML file describes the policy's contract (see ``hwbc/policies/unitree_g1.yaml``):

* ``policy_path``: the exported policy (``.pt`` TorchScript or ``.onnx``). A relative path resolves against
  the YAML file's folder; ``~`` and ``$VARS`` are expanded; the caller can override it.
* ``control_dt`` [s] and ``gait_period_s`` [s] (the clock of the ``gait_phase`` term).
* ``action``: the joints the policy drives, **by name and in the policy's output order**, with
  ``default_angles`` [rad], ``scale`` (``q_target = default_angles + scale * action``), ``kp``/``kd``.
* ``held``: how every other joint of the robot is held: PD (``kp``/``kd`` regex tables) toward ``pose``
  (``zero``, ``nominal`` or a ``{joint: angle}`` map, missing joints at 0).
* ``observation``: the observation terms **in order**, each ``{term: name, scale: s}`` with ``s`` a number
  or one number per element. The names are listed in :data:`OBSERVATION_TERMS`, each one a term of the
  residual-RL environment's registry (:data:`rl_residual.observations.OBS_TERMS`), so the two read the
  state through the same functions; the YAML's order and scales stay data.

The adapter resolves joint names to indices once, checks the observation size against the policy's input
(an error names both sizes) and its action size against the driven joints.
"""

from __future__ import annotations

import os
import re
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np
import yaml

from hwbc.policies import POLICIES_DIR
from rl_residual.observations import NJ, OBS_TERMS, GaitFeatures, ObsContext, PrivilegedInfo
from robots import JointCommand, Robot
from robots.profiles import get_profile
from robots.sim import RobotState

__all__ = [
    "OBSERVATION_TERMS",
    "ExternalPolicyController",
    "ExternalPolicySpec",
    "ObsTermSpec",
    "ObservationSizeError",
    "external_factory",
    "load_policy_spec",
    "make_external_controller",
    "term_size",
]

_POLICY_DIR = POLICIES_DIR  # bundled specs: a bare name resolves to hwbc/policies/<name>.yaml


class ObservationSizeError(ValueError):
    """The YAML observation terms do not add up to the policy's input size."""


# ---------------------------------------------------------------------------------------------- observation terms
#: YAML term name -> the observation term of :data:`rl_residual.observations.OBS_TERMS` it is: unitree_rl_gym's
#: names, and the registry's own names of the same terms. Function, size and meaning come from the registry;
#: a per-joint term (registry dimension ``nj``) is taken at the driven joints, in the policy's order, and
#: ``gait_clock``'s phase is ``(t mod gait_period_s) / gait_period_s``, t the time since reset.
OBSERVATION_TERMS: Mapping[str, str] = MappingProxyType(
    {
        "base_lin_vel": "lin_vel_body",
        "base_ang_vel": "ang_vel_body",
        "gait_phase_sin_cos": "gait_clock",
        **{
            n: n
            for n in (
                "lin_vel_body",
                "ang_vel_body",
                "projected_gravity",
                "command",
                "joint_pos_rel",
                "joint_vel",
                "last_action",
                "gait_clock",
            )
        },
    }
)


def term_size(term: str, n_actions: int) -> int:
    """Size of the YAML term ``term`` for a policy driving ``n_actions`` joints."""
    t = OBS_TERMS[OBSERVATION_TERMS[term]]
    return n_actions if t.dim is NJ else int(t.dim)


# ---------------------------------------------------------------------------------------------- spec
@dataclass(frozen=True)
class ObsTermSpec:
    """One observation term in the policy's input: ``scale * term(ctx)``; ``scale`` is (1,) or (size,)."""

    term: str
    scale: tuple[float, ...] = (1.0,)

    def __post_init__(self) -> None:
        if self.term not in OBSERVATION_TERMS:
            raise ValueError(
                f"unknown observation term {self.term!r}; available terms: {', '.join(sorted(OBSERVATION_TERMS))}"
            )


@dataclass(frozen=True)
class ExternalPolicySpec:
    """An external policy's contract (see the module docstring for the YAML layout).

    Attributes:
        name: controller name reported in results.
        policy_path: the exported policy file (absolute after loading).
        control_dt: policy period [s]. gait_period_s: gait clock period [s].
        action_joints: joint names, in policy output order. action_scale: action -> radians.
        default_angles, kp, kd: per action joint [rad], [N m/rad], [N m s/rad].
        held_pose: ``"zero"``, ``"nominal"`` or joint -> angle [rad] for the joints the policy does not drive.
        held_kp, held_kd: regex on joint name -> gain, first match wins, for the held joints.
        observation: the terms in input order.
        action_clip: clip the raw action to ``[-clip, clip]`` (None: no clipping).
        observation_clip: clip the scaled observation (None: none).
        recurrent: the policy keeps a hidden state, cleared at reset.
    """

    name: str
    policy_path: Path
    control_dt: float
    gait_period_s: float
    action_joints: tuple[str, ...]
    action_scale: float
    default_angles: tuple[float, ...]
    kp: tuple[float, ...]
    kd: tuple[float, ...]
    held_pose: str | tuple[tuple[str, float], ...]
    held_kp: tuple[tuple[str, float], ...]
    held_kd: tuple[tuple[str, float], ...]
    observation: tuple[ObsTermSpec, ...]
    action_clip: float | None = None
    observation_clip: float | None = None
    recurrent: bool = False

    def __post_init__(self) -> None:
        na = len(self.action_joints)
        for field_name in ("default_angles", "kp", "kd"):
            if len(getattr(self, field_name)) != na:
                raise ValueError(
                    f"{self.name}: action.{field_name} has {len(getattr(self, field_name))} values "
                    f"for {na} action joints"
                )
        if len(set(self.action_joints)) != na:
            raise ValueError(f"{self.name}: action joints are not unique")
        if not self.control_dt > 0.0 or not self.gait_period_s > 0.0:
            raise ValueError(f"{self.name}: control_dt and gait_period_s must be positive")
        if isinstance(self.held_pose, str) and self.held_pose not in ("zero", "nominal"):
            raise ValueError(f"{self.name}: held.pose must be 'zero', 'nominal' or a joint -> angle map")
        for t in self.observation:
            size = term_size(t.term, na)
            if len(t.scale) not in (1, size):
                raise ValueError(f"{self.name}: term {t.term!r} has {len(t.scale)} scales for {size} values")

    @property
    def observation_size(self) -> int:
        """Length of the observation vector the terms build."""
        na = len(self.action_joints)
        return sum(term_size(t.term, na) for t in self.observation)

    def observation_layout(self) -> list[tuple[str, slice]]:
        """(term, slice into the observation vector), in order: named access to the vector."""
        na, start, out = len(self.action_joints), 0, []
        for t in self.observation:
            n = term_size(t.term, na)
            out.append((t.term, slice(start, start + n)))
            start += n
        return out


class _SpecReader:
    """Typed access to a policy-spec YAML: every wrong type or non-finite number is a ValueError naming the
    file and the key (``action.kp[3]``)."""

    _MISSING = object()

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, key: str, what: str, value: object) -> ValueError:
        return ValueError(f"{self.path}: {key}: must be {what}, got {value!r}")

    def get(self, d: dict, key: str, where: str = "", default: object = _MISSING) -> object:
        if key not in d:
            if default is self._MISSING:
                raise ValueError(f"{self.path}: missing key {where + key!r} in the policy spec")
            return default
        return d[key]

    def mapping(self, value: object, key: str) -> dict:
        if not isinstance(value, dict):
            raise self.fail(key, "a mapping", value)
        return value

    def number(self, value: object, key: str, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
            raise self.fail(key, "a finite number", value)
        if positive and not value > 0.0:
            raise self.fail(key, "a positive number", value)
        return float(value)

    def numbers(self, value: object, key: str) -> tuple[float, ...]:
        if not isinstance(value, list | tuple):
            raise self.fail(key, "a list of numbers", value)
        return tuple(self.number(x, f"{key}[{i}]") for i, x in enumerate(value))

    def string(self, value: object, key: str) -> str:
        if not isinstance(value, str):
            raise self.fail(key, "a string", value)
        return value

    def strings(self, value: object, key: str) -> tuple[str, ...]:
        if not isinstance(value, list | tuple):
            raise self.fail(key, "a list of names", value)
        return tuple(self.string(x, f"{key}[{i}]") for i, x in enumerate(value))

    def gain_table(self, entries: object, key: str) -> tuple[tuple[str, float], ...]:
        """``[{pattern: regex, value: x}, ...]`` or ``{regex: x}`` -> ((regex, x), ...), regexes compiled."""
        if entries is None:
            return ()
        if isinstance(entries, dict):
            table = tuple((self.string(k, key), self.number(v, f"{key}[{k!r}]")) for k, v in entries.items())
        elif isinstance(entries, list):
            table = []
            for i, e in enumerate(entries):
                if not isinstance(e, dict) or "pattern" not in e or "value" not in e:
                    raise self.fail(f"{key}[{i}]", "a {pattern, value} mapping", e)
                table.append((self.string(e["pattern"], f"{key}[{i}].pattern"), self.number(e["value"], f"{key}[{i}]")))
            table = tuple(table)
        else:
            raise self.fail(key, "a list of {pattern, value} or a {regex: value} map", entries)
        for pattern, _ in table:
            try:
                re.compile(pattern)
            except re.error as exc:
                raise self.fail(key, "valid regular expressions", pattern) from exc
        return table


def _anchor_dirs() -> list[Path]:
    """Where unitree_rl_gym's files may sit when not next to the YAML: ``$HWBC_UNITREE_RL_GYM``, then
    ``shared/anchors/unitree_rl_gym`` beside the checkout (this project's development layout)."""
    dirs = [Path(os.environ["HWBC_UNITREE_RL_GYM"])] if os.environ.get("HWBC_UNITREE_RL_GYM") else []
    dirs.append(Path(__file__).resolve().parents[2] / "shared" / "anchors" / "unitree_rl_gym")
    return dirs


def _resolve_policy_path(raw: str | os.PathLike, base_dir: Path, search_anchors: bool = False) -> Path:
    p = Path(os.path.expandvars(os.path.expanduser(str(raw))))
    resolved = p if p.is_absolute() else (base_dir / p).resolve()
    if search_anchors and not resolved.exists() and not p.is_absolute():
        for d in _anchor_dirs():
            if (d / p).is_file():
                return (d / p).resolve()
    return resolved


def load_policy_spec(path: str | os.PathLike, policy_path: str | os.PathLike | None = None) -> ExternalPolicySpec:
    """Read an external-policy YAML.

    Args:
        path: the YAML file; a bare name (``"unitree_g1"``) is looked up in ``hwbc/policies/``.
        policy_path: overrides the YAML's ``policy_path`` (relative to the current folder).
    """
    p = Path(path)
    if not p.exists() and not p.suffix and (_POLICY_DIR / f"{p}.yaml").exists():
        p = _POLICY_DIR / f"{p}.yaml"
    if not p.exists():
        raise FileNotFoundError(f"policy spec {str(path)!r} not found (bundled specs: {_bundled_specs()})")
    r = _SpecReader(p)
    try:
        raw = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise ValueError(f"{p}: not valid YAML ({getattr(exc, 'problem', None) or type(exc).__name__}{at})") from None
    try:
        raw = r.mapping(raw, "the policy spec")
        action = r.mapping(r.get(raw, "action"), "action")
        held = r.mapping(r.get(raw, "held", default=None) or {}, "held")
        obs = r.get(raw, "observation")
        if not isinstance(obs, list):
            raise r.fail("observation", "a list of terms", obs)
        if policy_path is not None:
            resolved = _resolve_policy_path(policy_path, Path.cwd())
        else:
            resolved = _resolve_policy_path(r.string(r.get(raw, "policy_path"), "policy_path"), p.parent, True)
        pose = r.get(held, "pose", default="zero")
        if not isinstance(pose, str):
            pose = tuple(
                (r.string(k, "held.pose"), r.number(v, f"held.pose.{k}"))
                for k, v in r.mapping(pose, "held.pose").items()
            )
        terms = []
        for i, entry in enumerate(obs):
            key = f"observation[{i}]"
            entry = {"term": entry} if isinstance(entry, str) else r.mapping(entry, key)
            scale = entry.get("scale", 1.0)
            scales = r.numbers(scale, f"{key}.scale") if isinstance(scale, list) else (r.number(scale, f"{key}.scale"),)
            terms.append(ObsTermSpec(r.string(r.get(entry, "term", f"{key}."), f"{key}.term"), scales))
        clip, obs_clip = action.get("clip"), raw.get("observation_clip")
        recurrent = raw.get("recurrent", False)
        if not isinstance(recurrent, bool):
            raise r.fail("recurrent", "true or false", recurrent)
        return ExternalPolicySpec(
            name=r.string(raw.get("name", p.stem), "name"),
            policy_path=resolved,
            control_dt=r.number(r.get(raw, "control_dt"), "control_dt", positive=True),
            gait_period_s=r.number(raw.get("gait_period_s", 1.0), "gait_period_s", positive=True),
            action_joints=r.strings(r.get(action, "joints", "action."), "action.joints"),
            action_scale=r.number(r.get(action, "scale", "action."), "action.scale"),
            default_angles=r.numbers(r.get(action, "default_angles", "action."), "action.default_angles"),
            kp=r.numbers(r.get(action, "kp", "action."), "action.kp"),
            kd=r.numbers(r.get(action, "kd", "action."), "action.kd"),
            held_pose=pose,
            held_kp=r.gain_table(held.get("kp"), "held.kp"),
            held_kd=r.gain_table(held.get("kd"), "held.kd"),
            observation=tuple(terms),
            action_clip=None if clip is None else r.number(clip, "action.clip", positive=True),
            observation_clip=None if obs_clip is None else r.number(obs_clip, "observation_clip", positive=True),
            recurrent=recurrent,
        )
    except ValueError as exc:
        msg = str(exc)
        raise ValueError(msg if msg.startswith(str(p)) else f"{p}: {msg}") from None


def _bundled_specs() -> str:
    return ", ".join(sorted(f.stem for f in _POLICY_DIR.glob("*.yaml"))) or "none"


# ---------------------------------------------------------------------------------------------- policy backends
class _TorchScriptPolicy:
    """A TorchScript module called with a (1, n_obs) float32 tensor, returning (1, n_act)."""

    def __init__(self, path: Path) -> None:
        import torch

        self._torch = torch
        with warnings.catch_warnings():
            # torch >= 2.10 deprecates TorchScript loading, but TorchScript is what legged_gym-style
            # pipelines (unitree_rl_gym included) export.
            warnings.simplefilter("ignore", DeprecationWarning)
            self.module = torch.jit.load(str(path), map_location="cpu")
        self.module.eval()

    @property
    def input_size(self) -> int | None:
        """The policy's observation size, read from its first layer (None if it cannot be told)."""
        params = dict(self.module.named_parameters())
        # A recurrent policy sees the observation first through its RNN, whatever the module order.
        for name, w in params.items():
            if name.endswith("weight_ih_l0"):
                return int(w.shape[1])
        for w in params.values():
            if w.ndim == 2:
                return int(w.shape[1])
        return None

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        with self._torch.no_grad():
            out = self.module(self._torch.from_numpy(obs.astype(np.float32)).unsqueeze(0))
        return out.numpy().reshape(-1).astype(float)

    @property
    def can_reset(self) -> bool:
        """The module clears its hidden state with ``reset_memory()`` (rsl_rl's recurrent exporter)."""
        return hasattr(self.module, "reset_memory")

    def reset(self) -> None:
        if self.can_reset:
            self.module.reset_memory()


class _OnnxPolicy:
    """An ONNX model: the first input is the observation; further inputs are recurrent states fed back from
    the outputs after the first, in order (the usual ``obs, h, c -> action, h', c'`` export)."""

    def __init__(self, path: Path) -> None:
        import onnxruntime as ort

        options = ort.SessionOptions()
        # One thread: episodes run in parallel processes, and results must not depend on threading.
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        inputs = self.session.get_inputs()
        self._obs_name = inputs[0].name
        self._state_inputs = [(i.name, [d if isinstance(d, int) else 1 for d in i.shape]) for i in inputs[1:]]
        self._states: list[np.ndarray] = []
        self.reset()

    @property
    def input_size(self) -> int | None:
        last = self.session.get_inputs()[0].shape[-1]
        return int(last) if isinstance(last, int) else None

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        feeds = {self._obs_name: obs.astype(np.float32)[None, :]}
        feeds.update({name: s for (name, _), s in zip(self._state_inputs, self._states)})
        outs = self.session.run(None, feeds)
        if self._state_inputs:
            self._states = [np.asarray(o, dtype=np.float32) for o in outs[1 : 1 + len(self._state_inputs)]]
        return np.asarray(outs[0], dtype=float).reshape(-1)

    @property
    def can_reset(self) -> bool:
        """Recurrent state, if any, is fed from outside: zeroing it is a reset."""
        return bool(self._state_inputs)

    def reset(self) -> None:
        self._states = [np.zeros(shape, dtype=np.float32) for _, shape in self._state_inputs]


def _load_policy(path: Path) -> _TorchScriptPolicy | _OnnxPolicy:
    if not path.exists():
        raise FileNotFoundError(
            f"policy file {str(path)!r} not found; pass its path (policy_path= / --policy), e.g. unitree_rl_gym's "
            "deploy/pre_train/g1/motion.pt for unitree_g1.yaml"
        )
    try:
        return _OnnxPolicy(path) if path.suffix == ".onnx" else _TorchScriptPolicy(path)
    except Exception as exc:  # onnxruntime and torch.jit raise their own types for a corrupt file
        kind = "ONNX" if path.suffix == ".onnx" else "TorchScript"
        raise ValueError(f"cannot load policy {path}: not a valid {kind} model ({type(exc).__name__})") from exc


# ---------------------------------------------------------------------------------------------- controller
class ExternalPolicyController:
    """Runs an external policy as a :class:`robots.sim.Controller`.

    Every ``control_dt`` it builds the observation from the named terms, calls the policy and sends
    ``q_des = default_angles + action_scale * action`` with the spec's PD gains on the driven joints; the
    other joints get PD toward the held pose. No feed-forward torque (as in the policy's training).

    Args:
        robot: the robot (joint names are resolved against ``robot.joint_names``).
        spec: the policy contract.
    """

    def __init__(self, robot: Robot, spec: ExternalPolicySpec) -> None:
        self.robot = robot
        self.spec = spec
        self.name = "external"
        self.policy_name = spec.name
        self.control_dt = spec.control_dt
        names = list(robot.joint_names)
        missing = [j for j in spec.action_joints if j not in names]
        if missing:
            raise ValueError(f"{spec.name}: joints {missing} are not joints of {robot.config.name} ({names})")
        self.action_idx = np.array([names.index(j) for j in spec.action_joints])  # (na,)
        self.held_idx = np.array([i for i in range(robot.nj) if i not in set(self.action_idx.tolist())], dtype=int)
        self.q_default = np.array(spec.default_angles)  # (na,)

        # Full-robot PD command, built once: held joints never change.
        self.q_des = self._held_pose()  # (nj,)
        self.kp = np.zeros(robot.nj)
        self.kd = np.zeros(robot.nj)
        for i in self.held_idx:
            self.kp[i] = robot.config.gain_for(spec.held_kp, names[i]) if spec.held_kp else robot.kp_default[i]
            self.kd[i] = robot.config.gain_for(spec.held_kd, names[i]) if spec.held_kd else robot.kd_default[i]
        self.kp[self.action_idx] = spec.kp
        self.kd[self.action_idx] = spec.kd
        self.q_des[self.action_idx] = self.q_default

        self._scales = [np.asarray(t.scale, float) for t in spec.observation]
        self._terms = [OBS_TERMS[OBSERVATION_TERMS[t.term]] for t in spec.observation]
        self._per_joint = [t.dim is NJ for t in self._terms]
        # The registry's terms read full-robot vectors: the driven joints' default angles within the
        # nominal pose, the last action within zeros; per-joint terms are picked at action_idx.
        self._q_reference = robot.q_joints_nominal.copy()  # (nj,)
        self._q_reference[self.action_idx] = self.q_default
        self._gait = GaitFeatures.zeros(len(robot.config.feet))
        self._privileged = PrivilegedInfo.nominal(robot.config.friction)
        self.policy = _load_policy(spec.policy_path)
        if spec.recurrent and not self.policy.can_reset:
            raise ValueError(
                f"{spec.name}: the spec says recurrent but {spec.policy_path.name} has no way to clear its hidden "
                "state (TorchScript: a reset_memory() method; ONNX: state inputs): episodes would leak into each other"
            )
        self._check_sizes()
        self.last_action = np.zeros(len(self.action_idx))
        self._t0 = 0.0
        self.calls = 0

    def _held_pose(self) -> np.ndarray:
        pose = self.spec.held_pose
        if pose == "nominal":
            return self.robot.q_joints_nominal
        if pose == "zero":
            return np.zeros(self.robot.nj)
        return self.robot.joint_vector(dict(pose))

    def _check_sizes(self) -> None:
        n_obs, na = self.spec.observation_size, len(self.action_idx)
        terms = " + ".join(f"{t.term}({term_size(t.term, na)})" for t in self.spec.observation)
        expected = self.policy.input_size
        if expected is not None and expected != n_obs:
            raise ObservationSizeError(
                f"{self.spec.name}: the YAML observation terms give {n_obs} values ({terms}) but the policy "
                f"{self.spec.policy_path.name} expects {expected} inputs"
            )
        try:
            out = self.policy(np.zeros(n_obs))
            # TorchScript optimises its graph over the first calls (tens of ms each): warm it up here so
            # the compute-time metrics measure the steady state.
            for _ in range(2):
                self.policy(np.zeros(n_obs))
        except Exception as exc:  # the backend's own error says little about which side is wrong
            raise ObservationSizeError(
                f"{self.spec.name}: the policy {self.spec.policy_path.name} rejects an observation of {n_obs} values "
                f"({terms}): {exc}"
            ) from exc
        finally:
            self.policy.reset()
        if out.shape != (na,):
            raise ValueError(
                f"{self.spec.name}: the policy returns {out.size} actions but the YAML lists {na} action joints"
            )

    # ------------------------------------------------------------------ Controller protocol
    def reset(self, state: RobotState) -> None:
        self.policy.reset()
        self.last_action = np.zeros(len(self.action_idx))
        self._t0 = float(state.t)
        self.calls = 0

    def observation(self, state: RobotState, t: float) -> np.ndarray:
        """(n_obs,) the policy input for ``state`` at time ``t`` [s] (uses the last action)."""
        last_action = np.zeros(self.robot.nj)
        last_action[self.action_idx] = self.last_action
        ctx = ObsContext(
            state=state,
            q_joints_nominal=self._q_reference,
            q_des_classical=None,
            gait=self._gait,
            last_action=last_action,
            privileged=self._privileged,
            mass=self.robot.mass,
            # unitree_rl_gym: phase = (t mod period) / period with t the time since the start of the run.
            clock_phase=((t - self._t0) % self.spec.gait_period_s) / self.spec.gait_period_s,
        )
        parts = []
        for term, s, per_joint in zip(self._terms, self._scales, self._per_joint, strict=True):
            value = np.asarray(term.fn(ctx), float)
            parts.append(s * (value[self.action_idx] if per_joint else value))
        obs = np.concatenate(parts)
        if self.spec.observation_clip is not None:
            obs = np.clip(obs, -self.spec.observation_clip, self.spec.observation_clip)
        return obs

    def compute(self, state: RobotState, t: float) -> JointCommand:
        action = self.policy(self.observation(state, t))
        if self.spec.action_clip is not None:
            action = np.clip(action, -self.spec.action_clip, self.spec.action_clip)
        self.last_action = action
        self.calls += 1
        q_des = self.q_des.copy()
        q_des[self.action_idx] = self.q_default + self.spec.action_scale * action
        nj = self.robot.nj
        return JointCommand(q_des, np.zeros(nj), np.zeros(nj), self.kp.copy(), self.kd.copy())

    def info(self) -> dict:
        return {"policy": self.spec.name, "policy_calls": self.calls}


def make_external_controller(
    robot: Robot, spec_path: str | os.PathLike, policy_path: str | os.PathLike | None = None
) -> ExternalPolicyController:
    """Factory for the ``external`` controller: ``spec_path`` is the YAML (or a bundled name such as
    ``"unitree_g1"``); ``policy_path`` overrides the policy file it names."""
    return ExternalPolicyController(robot, load_policy_spec(spec_path, policy_path))


def external_factory(
    robot: Robot,
    spec: str | os.PathLike | None = None,
    policy_path: str | os.PathLike | None = None,
    policy: str | os.PathLike | None = None,
    **_: object,
) -> ExternalPolicyController:
    """Registry factory for ``external`` (``hwbc.runner.CONTROLLERS``), taking the harness options.

    Args:
        spec: the policy YAML or a bundled name; default: the robot profile's ``external_policy_spec``
            (G1: ``unitree_g1``).
        policy_path: overrides the policy file the YAML names; ``policy`` (the CLI's ``--policy``) is
            accepted as the same thing.
    """
    if spec is None:
        spec = get_profile(robot.config.name).external_policy_spec
        if spec is None:
            raise ValueError(
                f"the external controller needs a policy spec YAML for {robot.config.name} "
                f"(pure_rl_policy_spec=, --policy-spec; bundled specs: {_bundled_specs()})"
            )
    return make_external_controller(robot, spec, policy_path=policy_path if policy_path is not None else policy)
