"""PPO training of residual (or pure-RL) policies with rsl_rl, and export to ONNX / TorchScript.

rsl_rl is the ``rsl-rl-lib`` package, 6.1 (the version used and tested; ``pyproject.toml`` bounds it).

Layout of ``out_dir`` after :func:`train`::

    out_dir/
      model_<it>.pt          rsl_rl checkpoints (actor, critic, optimiser, iteration)
      events.out.tfevents.*  TensorBoard logs (rsl_rl's Logger)
      env_cfg.json           the environment config
      train_cfg.json         the rsl_rl train_cfg dict
      policy_meta.json       :class:`rl_residual.policy.PolicyMeta`
      exported/policy.onnx   actor (+ normaliser), metadata in the file
      exported/policy.pt     the same as TorchScript
"""

from __future__ import annotations

import copy
import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from rsl_rl.runners import OnPolicyRunner
from tensordict import TensorDict

from rl_residual.config import EnvCfg, TrainCfg, validate_mode
from rl_residual.core import ClassicalFactory
from rl_residual.policy import (
    META_KEY,
    LoadedPolicy,
    PolicyLoadError,
    PolicyMeta,
    check_obs_size,
    read_meta_file,
    write_meta_file,
)
from rl_residual.vec_env import ResidualVecEnv
from robots import Robot, load_robot

__all__ = [
    "TrainResult",
    "export_checkpoint",
    "export_policy",
    "latest_checkpoint",
    "load_checkpoint_actor",
    "make_runner",
    "train",
]


@dataclass(frozen=True)
class TrainResult:
    """Paths written by :func:`train`."""

    out_dir: Path
    checkpoint: Path
    onnx: Path
    torchscript: Path
    iterations: int


def latest_checkpoint(directory: str | Path) -> Path:
    """The ``model_<it>.pt`` with the largest ``it`` in ``directory``."""
    directory = Path(directory)
    found = [
        (int(m.group(1)), p) for p in directory.glob("model_*.pt") if (m := re.fullmatch(r"model_(\d+)\.pt", p.name))
    ]
    if not found:
        raise FileNotFoundError(f"no rsl_rl checkpoint model_<it>.pt in {directory}")
    return max(found)[1]


def _zero_last_layer(actor: torch.nn.Module) -> None:
    """Zero the actor's output layer: the initial mean residual is exactly 0 (Residual Policy Learning).

    Only the last layer's weights then get gradients at first; the hidden layers start learning
    once they are non-zero, which keeps the early policy at the classical controller.
    """
    last = [m for m in actor.mlp.modules() if isinstance(m, torch.nn.Linear)][-1]
    torch.nn.init.zeros_(last.weight)
    torch.nn.init.zeros_(last.bias)


def make_runner(
    env: ResidualVecEnv, train_cfg: TrainCfg, log_dir: str | Path | None, device: str = "cpu"
) -> OnPolicyRunner:
    """An rsl_rl ``OnPolicyRunner`` on ``env`` (hybrid: zero-mean residual at start).

    Raises:
        ValueError: a mirror loss is asked for, but the robot is not left-right symmetric or the
            actor observes a term that has no mirror (:mod:`rl_residual.symmetry`).
    """
    if train_cfg.mirror_loss_coeff > 0.0:
        actor_mirror = env.mirror.groups["policy"]
        if not actor_mirror.exact:
            raise ValueError(
                f"mirror loss: the actor observes terms with no left-right mirror: {', '.join(actor_mirror.unmirrored)}"
            )
    runner = OnPolicyRunner(
        env, train_cfg.to_rsl_rl(env.mode), log_dir=None if log_dir is None else str(log_dir), device=device
    )
    if env.mode == "hybrid" and train_cfg.zero_init_residual:
        _zero_last_layer(runner.alg.get_policy())
    return runner


def _checkpoint_obs_dim(ckpt: dict) -> int | None:
    """Input size of the actor in an rsl_rl checkpoint (normaliser mean, else the first Linear)."""
    sd = ckpt.get("actor_state_dict", {})
    if "obs_normalizer._mean" in sd:
        return int(sd["obs_normalizer._mean"].shape[-1])
    weights = [v for k, v in sd.items() if k.startswith("mlp.") and k.endswith("weight")]
    return int(weights[0].shape[1]) if weights else None


def _load_checkpoint_dict(path: Path) -> dict:
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        ckpt = torch.load(str(path), map_location="cpu", weights_only=False)
    except Exception as e:
        raise PolicyLoadError(
            f"cannot load checkpoint {path}: corrupt or not a torch file ({type(e).__name__}: {e})"
        ) from e
    if not isinstance(ckpt, dict) or "actor_state_dict" not in ckpt:
        raise PolicyLoadError(f"cannot load checkpoint {path}: not an rsl_rl checkpoint (no actor_state_dict)")
    return ckpt


def export_policy(runner: OnPolicyRunner, directory: str | Path, meta: PolicyMeta) -> tuple[Path, Path]:
    """Write ``policy.onnx`` and ``policy.pt`` (TorchScript) with the metadata embedded.

    Both compute ``action = mlp(normalise(obs))`` for ``obs`` (1, obs_dim) float32.
    """
    import onnx

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    onnx_path, jit_path = directory / "policy.onnx", directory / "policy.pt"
    runner.export_policy_to_onnx(str(directory), onnx_path.name)
    model = onnx.load(str(onnx_path))
    prop = model.metadata_props.add()
    prop.key, prop.value = META_KEY, meta.to_json()
    # Saved as one self-contained file (the exporter may have written the weights to a side file).
    onnx.save(model, str(onnx_path), save_as_external_data=False)
    side = onnx_path.with_name(onnx_path.name + ".data")
    if side.exists():
        side.unlink()
    scripted = torch.jit.script(runner.alg.get_policy().as_jit().to("cpu"))
    scripted.save(str(jit_path), _extra_files={META_KEY + ".json": meta.to_json()})
    write_meta_file(meta, directory)
    return onnx_path, jit_path


def load_checkpoint_actor(path: str | Path, ckpt: dict | None = None) -> LoadedPolicy:
    """The deterministic actor of an rsl_rl checkpoint written by :func:`train`.

    Needs ``train_cfg.json`` and ``policy_meta.json`` next to the checkpoint (written by :func:`train`).
    """
    from rsl_rl.models import MLPModel
    from rsl_rl.utils import resolve_class

    path = Path(path)
    ckpt = ckpt if ckpt is not None else _load_checkpoint_dict(path)
    meta = read_meta_file(path.parent)
    cfg_file = path.parent / "train_cfg.json"
    if meta is None or not cfg_file.is_file():
        raise PolicyLoadError(
            f"cannot rebuild the actor of checkpoint {path}: policy_meta.json / train_cfg.json missing next to it "
            "(use the exported policy.onnx / policy.pt instead)"
        )
    actor_cls, actor_cfg = resolve_class(json.loads(cfg_file.read_text())["actor"])
    dummy = TensorDict({"policy": torch.zeros(1, meta.obs_dim)}, batch_size=[1])
    actor: MLPModel = actor_cls(dummy, {"actor": ["policy"]}, "actor", meta.num_actions, **actor_cfg)
    ckpt_dim = _checkpoint_obs_dim(ckpt)
    if ckpt_dim is not None:
        check_obs_size(ckpt_dim, meta.obs_dim, str(path), "its policy_meta.json")
    try:
        actor.load_state_dict(ckpt["actor_state_dict"])
    except RuntimeError as e:
        raise PolicyLoadError(f"checkpoint {path} does not match its train_cfg.json actor: {e}") from e
    actor.eval()

    def fn(x: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            return actor(TensorDict({"policy": torch.from_numpy(x)}, batch_size=[x.shape[0]])).numpy()

    policy = LoadedPolicy(path, "checkpoint", fn, meta.obs_dim, meta.num_actions, meta)
    policy.module = actor
    return policy


def train(
    robot: Robot | str,
    mode: str = "hybrid",
    iterations: int = 1500,
    num_envs: int = 64,
    num_workers: int = 2,
    out_dir: str | Path = "runs/residual",
    resume: str | Path | None = None,
    seed: int = 0,
    *,
    env_cfg: EnvCfg | None = None,
    train_cfg: TrainCfg | None = None,
    classical_factory: ClassicalFactory | None = None,
    device: str = "cpu",
    torch_threads: int | None = 1,
) -> TrainResult:
    """Train a policy with rsl_rl PPO; write checkpoints, TensorBoard logs and the exported actor.

    Args:
        robot: robot or registered name. mode: ``hybrid`` or ``pure_rl``.
        iterations: PPO iterations (each ``train_cfg.num_steps_per_env`` steps of every env).
        num_envs, num_workers: environments and worker processes (0 = in-process).
        out_dir: run folder (see module docstring). resume: checkpoint to continue from.
        seed: seeds the environments and (inside a forked torch RNG state) the network init.
        env_cfg, train_cfg, classical_factory, device: see :class:`EnvCfg`, :class:`TrainCfg`,
            :class:`ResidualVecEnv`.
        torch_threads: torch intra-op threads during training (restored afterwards); ``None`` keeps
            torch's setting. 1 by default: the networks are small and the worker processes need the
            cores; more threads oversubscribe the CPU and made PPO updates 10x slower here.

    Raises:
        ValueError: bad mode / iterations. FileNotFoundError, PolicyLoadError: bad ``resume``.
        ObservationSizeError: ``resume`` has another observation size than this environment.
    """
    if validate_mode(mode) == "classical":
        raise ValueError("nothing to train in 'classical' mode (the action is ignored); use 'hybrid' or 'pure_rl'")
    if iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    robot = load_robot(robot) if isinstance(robot, str) else robot
    env_cfg = env_cfg or EnvCfg.for_robot(robot.config.name)
    train_cfg = train_cfg or TrainCfg.for_robot(robot.config.name)
    out_dir = Path(out_dir)
    ckpt = _load_checkpoint_dict(Path(resume)) if resume is not None else None
    env = ResidualVecEnv(robot, num_envs, mode, env_cfg, num_workers, classical_factory, seed=seed, device=device)
    threads = torch.get_num_threads()
    if torch_threads is not None:
        torch.set_num_threads(torch_threads)
    try:
        if ckpt is not None:
            ckpt_dim = _checkpoint_obs_dim(ckpt)
            if ckpt_dim is not None:
                check_obs_size(ckpt_dim, env.obs_dims["policy"], str(resume), f"robot {robot.config.name}, mode {mode}")
        out_dir.mkdir(parents=True, exist_ok=True)
        meta = PolicyMeta.from_env(robot, mode, env_cfg, env.obs_dims["policy"], env.classical_name)
        (out_dir / "env_cfg.json").write_text(json.dumps(env_cfg.to_dict(), indent=1))
        (out_dir / "train_cfg.json").write_text(json.dumps(train_cfg.to_rsl_rl(mode), indent=1))
        (out_dir / "ppo_cfg.json").write_text(json.dumps(train_cfg.to_dict(), indent=1))
        write_meta_file(meta, out_dir)
        # rsl_rl initialises its networks from torch's global generator: fork it, so that training is
        # reproducible from `seed` without changing the caller's random state.
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            runner = make_runner(env, train_cfg, out_dir, device)
            # rsl_rl stores the git state (commit, status, diff) of these repositories in out_dir/git.
            runner.add_git_repo_to_log(__file__)
            if resume is not None:
                runner.load(str(resume), map_location=device)
            runner.learn(num_learning_iterations=iterations, init_at_random_ep_len=resume is None)
        onnx_path, jit_path = export_policy(runner, out_dir / "exported", meta)
        return TrainResult(out_dir, latest_checkpoint(out_dir), onnx_path, jit_path, runner.current_learning_iteration)
    finally:
        env.close()
        torch.set_num_threads(threads)


def export_checkpoint(
    checkpoint: str | Path,
    out_dir: str | Path | None = None,
    train_cfg: TrainCfg | None = None,
    env_cfg: EnvCfg | None = None,
) -> tuple[Path, Path]:
    """Export the actor of a checkpoint written by :func:`train` (e.g. a run stopped early) to
    ``policy.onnx`` + ``policy.pt``, as :func:`train` does at its end.

    Needs ``policy_meta.json`` (robot, mode) next to the checkpoint; ``env_cfg`` / ``train_cfg`` must be
    the ones of the run (default: the defaults, as ``hwbc train`` uses); ``out_dir`` defaults to
    ``<run>/exported``.
    """
    checkpoint = Path(checkpoint)
    _load_checkpoint_dict(checkpoint)  # clear errors for a missing or corrupt file
    meta = read_meta_file(checkpoint.parent)
    if meta is None:
        raise PolicyLoadError(f"policy_meta.json missing next to {checkpoint}: cannot rebuild its environment")
    env = ResidualVecEnv(load_robot(meta.robot), 1, meta.mode, env_cfg or EnvCfg.for_robot(meta.robot), num_workers=0)
    try:
        check_obs_size(meta.obs_dim, env.obs_dims["policy"], str(checkpoint), f"robot {meta.robot}, mode {meta.mode}")
        runner = make_runner(env, train_cfg or TrainCfg(), None)
        runner.load(str(checkpoint), map_location="cpu")
        return export_policy(runner, Path(out_dir) if out_dir else checkpoint.parent / "exported", meta)
    finally:
        env.close()


def default_train_cfg_dict(mode: str) -> dict:
    """The rsl_rl train_cfg dict of the default :class:`TrainCfg` (for inspection / YAML)."""
    return copy.deepcopy(TrainCfg().to_rsl_rl(mode))
