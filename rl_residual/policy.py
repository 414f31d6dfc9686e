"""Exported residual policies: metadata, export, loading with clear errors, and the harness controller.

An exported policy is self-describing: the ONNX file carries its :class:`PolicyMeta` as JSON in
``metadata_props`` (key ``hwbc_policy_meta``) and the TorchScript file in an extra file
(``hwbc_policy_meta.json``). Both take the flat ``policy`` observation (1, obs_dim) float32,
normaliser included, and return the deterministic action (1, nj).

:class:`ResidualPolicyController` runs such a policy in the simulation harness
(:class:`robots.sim.Simulator`): it implements the Controller protocol, calls the classical
controller at its own rate and the policy at the policy rate (50 Hz), building the observation
exactly as the training environment does.
"""

from __future__ import annotations

import json
import warnings
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rl_residual.config import EnvCfg, ObsTermCfg, validate_mode
from rl_residual.core import (
    CLASSICAL_BASES,
    ClassicalFactory,
    compose_command,
    default_classical_factory,
    factory_name,
    residual_joint_mask,
)
from rl_residual.observations import (
    GaitFeatures,
    ObsContext,
    ObservationGroup,
    PrivilegedInfo,
    _takes_time,
    compute_sources,
    source_dims,
)
from robots import JointCommand, Robot
from robots.dataclass_io import from_dict, to_dict
from robots.io import atomic_write_text
from robots.sim import RobotState

__all__ = [
    "META_KEY",
    "LoadedPolicy",
    "ObservationSizeError",
    "PolicyLoadError",
    "PolicyMeta",
    "ResidualPolicyController",
    "check_obs_size",
    "load_policy",
    "make_hybrid_controller",
]

META_KEY = "hwbc_policy_meta"
_META_FILE = "policy_meta.json"
FORMAT_VERSION = 1


class PolicyLoadError(ValueError):
    """A policy file exists but cannot be read as an exported policy or a training checkpoint."""


class ObservationSizeError(ValueError):
    """A policy's input size differs from the observation the environment builds."""


def check_obs_size(policy_dim: int, env_dim: int, source: str, env_desc: str) -> None:
    """Raise :class:`ObservationSizeError` naming both sizes unless they agree."""
    if int(policy_dim) != int(env_dim):
        raise ObservationSizeError(
            f"observation size mismatch: policy {source} expects observations of size {policy_dim}, "
            f"but the environment ({env_desc}) produces size {env_dim}"
        )


@dataclass(frozen=True)
class PolicyMeta:
    """What is needed to rebuild a policy's observation and apply its action.

    Attributes:
        robot: robot name. mode: ``hybrid`` or ``pure_rl``. joint_names: action order.
        policy_dt: policy period [s]. action_scale: [rad] per unit action.
        pure_rl_action_clip, pure_rl_kp, pure_rl_kd, residual_kp, residual_joints: see
            :class:`rl_residual.config.EnvCfg`.
        policy_terms: the policy observation terms (as in the environment for this mode).
        obs_dim, num_actions: flat sizes. classical: name of the classical factory used in training.
        state: what the policy's observations were computed from in training (``EnvCfg.state``):
            ``estimated`` (the sensors and the estimator) or ``truth``; metadata written before the
            estimator (issue 14) has none and was trained on ``truth``. Recorded, not enforced: the
            harness decides what a controller reads (``hwbc compare`` gives every row the estimated state).
    """

    robot: str
    mode: str
    joint_names: tuple[str, ...]
    policy_dt: float
    action_scale: float
    pure_rl_action_clip: float
    pure_rl_kp: float | None
    pure_rl_kd: float | None
    policy_terms: tuple[ObsTermCfg, ...]
    obs_dim: int
    num_actions: int
    classical: str = ""
    residual_kp: float | None = None
    residual_joints: str | None = None
    state: str = "truth"
    format_version: int = FORMAT_VERSION

    def __post_init__(self) -> None:
        validate_mode(self.mode)

    @classmethod
    def from_env(cls, robot: Robot, mode: str, cfg: EnvCfg, obs_dim: int, classical: str = "") -> PolicyMeta:
        return cls(
            robot=robot.config.name,
            mode=mode,
            joint_names=tuple(robot.joint_names),
            policy_dt=cfg.policy_dt,
            action_scale=cfg.action_scale,
            pure_rl_action_clip=cfg.pure_rl_action_clip,
            pure_rl_kp=cfg.pure_rl_kp,
            pure_rl_kd=cfg.pure_rl_kd,
            policy_terms=cfg.terms_for("policy", mode),
            obs_dim=int(obs_dim),
            num_actions=robot.nj,
            classical=classical,
            residual_kp=cfg.residual_kp,
            residual_joints=cfg.residual_joints,
            state=cfg.state,
        )

    def to_json(self) -> str:
        return json.dumps(to_dict(self), indent=1, allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> PolicyMeta:
        """Parse :meth:`to_json` output.

        Raises:
            PolicyLoadError: unreadable metadata or a newer format than this code knows.
        """
        try:
            d = json.loads(text)
            version = int(d.get("format_version", 0))
            if version > FORMAT_VERSION:
                raise PolicyLoadError(
                    f"policy metadata format {version} is newer than this code supports ({FORMAT_VERSION})"
                )
            return from_dict(cls, d, where="policy metadata")
        except PolicyLoadError:
            raise
        except (ValueError, KeyError, TypeError) as e:
            raise PolicyLoadError(f"unreadable policy metadata ({type(e).__name__}: {e})") from e

    def env_cfg(self, base: EnvCfg | None = None) -> EnvCfg:
        """An :class:`EnvCfg` with this policy's observation and action settings."""
        from dataclasses import replace

        return replace(
            base or EnvCfg(),
            policy_dt=self.policy_dt,
            action_scale=self.action_scale,
            pure_rl_action_clip=self.pure_rl_action_clip,
            pure_rl_kp=self.pure_rl_kp,
            pure_rl_kd=self.pure_rl_kd,
            policy_terms=self.policy_terms,
            residual_kp=self.residual_kp,
            residual_joints=self.residual_joints,
            state=self.state,
        )


class LoadedPolicy:
    """A deterministic policy ``obs (B, obs_dim) float32 -> action (B, num_actions)``, from ONNX or TorchScript.

    Attributes:
        path, kind (``"onnx"`` or ``"torchscript"``), obs_dim, num_actions, meta (None if the file has none).
    """

    def __init__(
        self,
        path: Path,
        kind: str,
        fn: Callable[[np.ndarray], np.ndarray],
        obs_dim: int,
        num_actions: int,
        meta: PolicyMeta | None,
    ) -> None:
        self.path, self.kind, self._fn = path, kind, fn
        self.obs_dim, self.num_actions, self.meta = obs_dim, num_actions, meta

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        single = x.ndim == 1
        x = x.reshape(1, -1) if single else x
        check_obs_size(self.obs_dim, x.shape[1], str(self.path), "the given observation")
        y = np.asarray(self._fn(x), dtype=np.float64)
        return y[0] if single else y


def _load_onnx(path: Path) -> LoadedPolicy:
    try:
        import onnx
        import onnxruntime as ort

        model = onnx.load(str(path))
        meta_props = {p.key: p.value for p in model.metadata_props}
        options = ort.SessionOptions()
        # One thread, as for every other library here (hwbc/__init__.py): a tiny network, run beside
        # other processes, and results that must not depend on a thread pool.
        options.intra_op_num_threads = options.inter_op_num_threads = 1
        sess = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    except Exception as e:  # onnx raises DecodeError, ValidationError, InvalidProtobuf, ...
        raise PolicyLoadError(f"cannot load policy {path}: not a valid ONNX model ({type(e).__name__}: {e})") from e
    inp, out = sess.get_inputs()[0], sess.get_outputs()[0]
    obs_dim, num_actions = inp.shape[-1], out.shape[-1]
    meta = PolicyMeta.from_json(meta_props[META_KEY]) if META_KEY in meta_props else None
    if not isinstance(obs_dim, int):
        if meta is None:
            raise PolicyLoadError(f"cannot load policy {path}: its input size is symbolic and it has no metadata")
        obs_dim, num_actions = meta.obs_dim, meta.num_actions
    name = inp.name
    return LoadedPolicy(path, "onnx", lambda x: sess.run(None, {name: x})[0], int(obs_dim), int(num_actions), meta)


def _load_torch(path: Path) -> LoadedPolicy:
    import torch

    extra = {META_KEY + ".json": ""}
    try:
        module = torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
    except Exception as jit_error:
        # Not TorchScript: maybe an rsl_rl training checkpoint (a pickled dict of tensors).
        from rl_residual.training import _checkpoint_problem, load_checkpoint_actor

        ckpt, problem = _checkpoint_problem(path, "cpu")
        if ckpt is None:
            raise PolicyLoadError(
                f"cannot load policy {path}: not TorchScript ({type(jit_error).__name__}), and as a checkpoint: "
                f"{problem}"
            ) from None
        return load_checkpoint_actor(path, ckpt)
    meta = PolicyMeta.from_json(extra[META_KEY + ".json"]) if extra[META_KEY + ".json"] else None
    obs_dim = meta.obs_dim if meta else _jit_input_dim(module)
    num_actions = meta.num_actions if meta else None

    def fn(x: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            return module(torch.from_numpy(x)).numpy()

    if num_actions is None:
        num_actions = fn(np.zeros((1, obs_dim), np.float32)).shape[-1]
    return LoadedPolicy(path, "torchscript", fn, int(obs_dim), int(num_actions), meta)


def _jit_input_dim(module: object) -> int:
    """Input size of a TorchScript MLP: the in_features of its first Linear layer."""
    for _, p in module.named_parameters():
        if p.ndim == 2:
            return int(p.shape[1])
    raise PolicyLoadError("cannot infer the input size of a TorchScript policy without metadata")


def load_policy(path: str | Path) -> LoadedPolicy:
    """Load an exported policy (``.onnx``, TorchScript ``.pt``) or an rsl_rl checkpoint ``model_*.pt``.

    Raises:
        FileNotFoundError: no such file.
        PolicyLoadError: the file is corrupt or not a policy.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"policy file not found: {path}")
    if path.suffix == ".onnx":
        return _load_onnx(path)
    if path.suffix in (".pt", ".pth", ".jit"):
        return _load_torch(path)
    # Unknown suffix: sniff (TorchScript and torch.save files are zip archives).
    return _load_torch(path) if zipfile.is_zipfile(path) else _load_onnx(path)


class ResidualPolicyController:
    """A trained residual (or pure-RL) policy on top of the classical controller, for the harness.

    The classical controller runs at its own ``control_dt``; every ``policy_dt`` (50 Hz) the policy
    observation is built from the current (already noisy, harness-side) :class:`RobotState` and the
    fresh classical command, the policy runs, and its residual is held until the next policy step.

    Args:
        robot: the robot.
        policy_path: exported ``.onnx`` / TorchScript ``.pt`` policy or rsl_rl checkpoint.
        classical_factory: ``robot -> controller`` (default as in training environments).
        env_cfg: observation/action settings; ``None`` = those stored in the policy (else defaults).

    Raises:
        FileNotFoundError, PolicyLoadError: see :func:`load_policy`.
        ObservationSizeError: the policy input size differs from the observation built here.
        ValueError: the policy was trained for another robot or has the wrong number of actions.
    """

    def __init__(
        self,
        robot: Robot,
        policy_path: str | Path,
        classical_factory: ClassicalFactory | None = None,
        env_cfg: EnvCfg | None = None,
    ) -> None:
        self.robot = robot
        self.policy = load_policy(policy_path)
        meta = self.policy.meta
        if meta is not None and meta.robot != robot.config.name:
            raise ValueError(f"policy {policy_path} was trained for robot {meta.robot!r}, not {robot.config.name!r}")
        self.mode = meta.mode if meta is not None else "hybrid"
        if self.mode == "classical":
            raise ValueError("a policy trained in 'classical' mode has no effect; use the classical controller")
        cfg = env_cfg if env_cfg is not None else (meta.env_cfg() if meta is not None else EnvCfg())
        self.cfg = cfg
        self.name = self.mode
        self.group = ObservationGroup("policy", cfg.terms_for("policy", self.mode), source_dims(robot))
        check_obs_size(
            self.policy.obs_dim, self.group.size, str(policy_path), f"robot {robot.config.name}, mode {self.mode}"
        )
        if self.policy.num_actions != robot.nj:
            raise ValueError(
                f"policy {policy_path} outputs {self.policy.num_actions} actions, "
                f"{robot.config.name} has {robot.nj} joints"
            )
        self.classical = None
        if self.mode == "hybrid":
            if classical_factory is None and meta is not None and meta.classical in CLASSICAL_BASES:
                # The base the residual was trained on (recorded in its metadata).
                classical_factory = CLASSICAL_BASES[meta.classical]
            factory = classical_factory or default_classical_factory()
            if meta is not None and meta.classical and meta.classical != factory_name(factory):
                # Legal (a residual may transfer), but the residual was learnt on another base controller.
                warnings.warn(
                    f"policy {policy_path} was trained on top of {meta.classical}, now running on "
                    f"{factory_name(factory)}",
                    stacklevel=2,
                )
            self.classical = factory(robot)
        self.control_dt = self.classical.control_dt if self.classical is not None else cfg.policy_dt
        ratio = cfg.policy_dt / self.control_dt
        self.policy_decimation = int(round(ratio))
        if self.policy_decimation < 1 or abs(ratio - self.policy_decimation) > 1e-6:
            raise ValueError(
                f"the classical control_dt {self.control_dt} s must divide the policy period {cfg.policy_dt} s"
            )
        self.kp = robot.kp_default if cfg.pure_rl_kp is None else np.full(robot.nj, cfg.pure_rl_kp)
        self.kd = robot.kd_default if cfg.pure_rl_kd is None else np.full(robot.nj, cfg.pure_rl_kd)
        self.action_clip = 1.0 if self.mode == "hybrid" else cfg.pure_rl_action_clip
        self.action_mask = residual_joint_mask(cfg, robot.joint_names) if self.mode == "hybrid" else 1.0
        self._sources = set(self.group.sources)
        self._n_feet = len(robot.config.feet)
        self.reset_state()

    def reset_state(self) -> None:
        self.action = np.zeros(self.robot.nj)
        self._calls = 0
        self.policy_steps = 0
        self._first = True

    def reset(self, state: RobotState) -> None:
        if self.classical is not None:
            self.classical.reset(state)
        self.reset_state()

    def _observation(self, state: RobotState, classical: JointCommand | None) -> dict[str, np.ndarray]:
        gait = (
            GaitFeatures.from_controller(self.classical, self._n_feet, state.t, self.robot.contact_foot_index)
            if self.classical is not None
            else GaitFeatures.zeros(self._n_feet)
        )
        ctx = ObsContext(
            state=state,
            q_joints_nominal=self.robot.q_joints_nominal,
            q_des_classical=None if classical is None else classical.q_des,
            gait=gait,
            last_action=self.action,
            privileged=PrivilegedInfo.nominal(self.robot.config.friction),
            mass=self.robot.mass,
        )
        return compute_sources(ctx, self._sources)

    def compute(self, state: RobotState, t: float) -> JointCommand:
        classical = self.classical.compute(state, t) if self.classical is not None else None
        if self._calls % self.policy_decimation == 0:
            values = self._observation(state, classical)
            obs = self.group.reset(values) if self._first else self.group.compute(values)
            self._first = False
            self.action = np.clip(self.policy(obs), -self.action_clip, self.action_clip) * self.action_mask
            self.policy_steps += 1
        self._calls += 1
        cmd, _ = compose_command(
            self.mode,
            classical,
            self.action,
            self.cfg.action_scale,
            self.robot.q_joints_nominal,
            self.kp,
            self.kd,
            self.cfg.pure_rl_action_clip,
            self.cfg.residual_kp,
        )
        return cmd

    def gait_features(self, t: float) -> dict:
        """The classical controller's gait features at time ``t`` [s] ({} if it has none)."""
        fn = getattr(self.classical, "gait_features", None)
        if fn is None:
            return {}
        return fn(t) if _takes_time(fn) else fn()

    def info(self) -> dict:
        info = dict(self.classical.info()) if self.classical is not None else {}
        info["policy_steps"] = self.policy_steps
        info["policy"] = str(self.policy.path)
        if self.policy.meta is not None:
            info["policy_trained_state"] = self.policy.meta.state
        return info


def make_hybrid_controller(
    robot: Robot, policy: str | Path | None = None, gait: str | None = None, **_: object
) -> ResidualPolicyController:
    """Harness factory (``hwbc run --controller hybrid --policy PATH [--gait G]``).

    Raises:
        ValueError: no policy given.
    """
    if not policy:
        raise ValueError("the hybrid controller needs a trained policy: pass --policy PATH (.onnx or .pt)")
    factory = None
    if gait is not None:
        from wbc import ClassicalController  # type: ignore[attr-defined]

        def factory(r: Robot) -> ClassicalController:
            return ClassicalController(r, gait=gait)

    return ResidualPolicyController(robot, policy, classical_factory=factory)


def write_meta_file(meta: PolicyMeta, directory: Path) -> Path:
    """Write ``policy_meta.json`` in ``directory``."""
    return atomic_write_text(Path(directory) / _META_FILE, meta.to_json())


def read_meta_file(directory: Path) -> PolicyMeta | None:
    """``policy_meta.json`` of ``directory``, None if absent."""
    path = Path(directory) / _META_FILE
    return PolicyMeta.from_json(path.read_text()) if path.is_file() else None
