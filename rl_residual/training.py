"""PPO or SAC training of residual (or pure-RL) policies with rsl_rl, and export to ONNX / TorchScript.

rsl_rl is the ``rsl-rl-lib`` package, 6.1 (the version used and tested; ``pyproject.toml`` bounds it).
``algorithm="ppo"`` (default) runs its ``OnPolicyRunner`` with :class:`TrainCfg`; ``"sac"`` its
``OffPolicyRunner`` (SAC, a replay buffer, two Q critics) with :class:`SacCfg`, on the same environment,
observations and rewards. Both export the same deployable policy (``action = f(normalise(obs))``, for SAC
``f`` ends in the squash ``bound * tanh``). The PPO-then-SAC practice (fine-tune a PPO policy off-policy)
is ``--algorithm sac --resume <PPO checkpoint or exported policy.onnx>``: the actor's weights carry over
(:func:`ppo_actor_to_sac`), its critics start fresh.

Layout of ``out_dir`` after :func:`train`::

    out_dir/
      model_<it>.pt          rsl_rl checkpoints (actor, critic, optimiser, iteration)
      events.out.tfevents.*  TensorBoard logs (rsl_rl's Logger)
      env_cfg.json           the environment config
      train_cfg.json         the rsl_rl train_cfg dict
      ppo_cfg.json           the TrainCfg (PPO runs) or
      sac_cfg.json           the SacCfg (SAC runs)
      policy_meta.json       :class:`rl_residual.policy.PolicyMeta`
      exported/policy.onnx   actor (+ normaliser), metadata in the file
      exported/policy.pt     the same as TorchScript
"""

from __future__ import annotations

import copy
import json
import os
import pickle
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from rsl_rl.runners import OffPolicyRunner, OnPolicyRunner
from tensordict import TensorDict

from rl_residual.config import EnvCfg, SacCfg, TrainCfg, validate_algorithm, validate_mode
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
from robots.cluster import BACKENDS, ray_session
from robots.io import atomic_write_json, check_output_dir, check_output_file, ignore_sigint, staged_dir

__all__ = [
    "TrainResult",
    "checkpoint_algorithm",
    "export_checkpoint",
    "export_policy",
    "latest_checkpoint",
    "load_checkpoint_actor",
    "load_checkpoint_dict",
    "load_into_runner",
    "make_runner",
    "onnx_actor_checkpoint",
    "ppo_actor_to_sac",
    "train",
]


#: What a run folder holds: ``overwrite`` replaces only a folder with one of these (or an empty one).
RUN_MARKERS = ("policy_meta.json", "train_cfg.json", "model_*.pt")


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


def _zero_mean_head(actor: torch.nn.Module, num_actions: int) -> None:
    """SAC's equivalent of :func:`_zero_last_layer`: zero the mean rows of the output layer.

    The squashed Gaussian's MLP outputs (2, num_actions): mean, then raw log std. With the mean rows at
    0 the deterministic action ``bound * tanh(0)`` is exactly 0 (a symmetric range); the std rows keep
    rsl_rl's ``init_std`` initialisation.
    """
    last = [m for m in actor.mlp.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight[:num_actions].zero_()
        last.bias[:num_actions].zero_()


def make_runner(
    env: ResidualVecEnv, train_cfg: TrainCfg | SacCfg, log_dir: str | Path | None, device: str = "cpu"
) -> OnPolicyRunner:
    """An rsl_rl ``OnPolicyRunner`` (PPO, ``train_cfg`` a :class:`TrainCfg`) or ``OffPolicyRunner`` (SAC,
    a :class:`SacCfg`) on ``env`` (hybrid: zero-mean residual at start).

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
    runner_cls = OffPolicyRunner if isinstance(train_cfg, SacCfg) else OnPolicyRunner
    runner = runner_cls(
        env, train_cfg.to_rsl_rl(env.mode), log_dir=None if log_dir is None else str(log_dir), device=device
    )
    if env.mode == "hybrid" and train_cfg.zero_init_residual:
        actor = runner.alg.get_policy()
        if isinstance(train_cfg, SacCfg):
            _zero_mean_head(actor, env.num_actions)
            # rsl_rl's SAC explores with uniform random actions until its warm-up is collected, unless an
            # actor was loaded: +-1 random residuals would start a residual far from the classical base.
            # Loading the (zero-mean) actor itself marks it loaded, through rsl_rl's public load.
            runner.alg.load({"actor_state_dict": actor.state_dict()}, {"actor": True}, strict=True)
        else:
            _zero_last_layer(actor)
    return runner


def checkpoint_algorithm(ckpt: dict) -> str:
    """``"sac"`` or ``"ppo"``: the algorithm whose ``save()`` wrote ``ckpt`` (SAC's holds its entropy
    temperature ``log_alpha``; an actor-only dict from :func:`onnx_actor_checkpoint` counts as PPO's)."""
    return "sac" if "log_alpha" in ckpt else "ppo"


def ppo_actor_to_sac(ppo_actor_sd: dict, sac_actor: torch.nn.Module, num_actions: int) -> dict:
    """A state dict for the SAC actor ``sac_actor`` carrying a PPO actor's weights (PPO-then-SAC).

    Kept exactly: the observation normaliser and every hidden layer. The output layer's mean rows are
    PPO's divided by the action bound ``b`` (rows of ``W``, ``b_out``: ``m = (W h + b_out) / b``), so the
    SAC mean action ``b * tanh(m)`` equals PPO's ``W h + b_out`` to first order: within ``|u|^3 / (3 b^2)``
    for a PPO action ``u`` (2 % of ``u`` at ``|u| = b / 4``). rsl_rl's squashed Gaussian has no linear
    output head, so this is as close as the carry can be; the std rows keep the fresh SAC init
    (``init_std``), PPO's state-independent std does not carry.

    Raises:
        PolicyLoadError: the networks differ (hidden sizes, observation size, action count).
    """
    sac_sd = sac_actor.state_dict()
    linear = sorted(
        {k.rsplit(".", 1)[0] for k in sac_sd if k.startswith("mlp.") and k.endswith(".weight")},
        key=lambda k: int(k.split(".")[1]),
    )
    out = {k: v.clone() for k, v in sac_sd.items()}
    for k in [k for k in sac_sd if k.startswith("obs_normalizer.")] + [
        f"{n}.{p}" for n in linear for p in ("weight", "bias")
    ]:
        if k not in ppo_actor_sd:
            raise PolicyLoadError(f"the PPO actor has no {k} (another network layout?)")
    bound = sac_actor.distribution.range_scale
    for name in linear:
        for p in ("weight", "bias"):
            src, dst = ppo_actor_sd[f"{name}.{p}"], sac_sd[f"{name}.{p}"]
            if name == linear[-1]:
                if src.shape[0] != num_actions or src.shape[1:] != dst.shape[1:]:
                    raise PolicyLoadError(
                        f"the PPO actor's output layer {tuple(src.shape)} does not fit {num_actions} actions of "
                        f"this SAC actor {tuple(dst.shape)}"
                    )
                scale = bound.reshape(-1, *([1] * (src.ndim - 1)))
                out[f"{name}.{p}"][:num_actions] = src / scale
            elif src.shape != dst.shape:
                raise PolicyLoadError(
                    f"the PPO actor's layer {name}.{p} is {tuple(src.shape)}, this SAC actor's {tuple(dst.shape)} "
                    "(hidden_dims must be the same)"
                )
            else:
                out[f"{name}.{p}"] = src.clone()
    for k in sac_sd:
        if k.startswith("obs_normalizer."):
            if ppo_actor_sd[k].shape != sac_sd[k].shape:
                raise PolicyLoadError(
                    f"the PPO actor observes {tuple(ppo_actor_sd[k].shape)}, this one {tuple(sac_sd[k].shape)}"
                )
            out[k] = ppo_actor_sd[k].clone()
    return out


def onnx_actor_checkpoint(path: str | Path) -> dict:
    """An actor-only checkpoint dict (``{"actor_state_dict", "iter": None}``) from a PPO ``policy.onnx``
    exported by :func:`export_policy`: the shipped policies keep no rsl_rl checkpoint, and this is how one
    is fine-tuned (``--resume policy.onnx``; its critic starts fresh).

    The weights are read as data (``onnx.numpy_helper``): nothing in the file is executed. The normaliser's
    ``std + eps`` (the graph's divisor) is turned back into ``std`` with rsl_rl's ``eps``; its sample
    ``count`` is set large (1e6), so the continued running mean and std move slowly, as they would have.

    Raises:
        FileNotFoundError: no such file.
        PolicyLoadError: not an ONNX file, or not the graph of a PPO MLP actor
            (``Sub, Div, (Gemm, activation)*, Gemm``; a SAC export ends in a squash).
    """
    import onnx
    from onnx import numpy_helper
    from rsl_rl.modules import EmpiricalNormalization

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"policy not found: {path}")
    try:
        model = onnx.load(str(path))
    except Exception as e:
        raise PolicyLoadError(f"cannot load {path}: not a valid ONNX model ({type(e).__name__})") from None
    ops = [n.op_type for n in model.graph.node]
    weights = {t.name: torch.from_numpy(numpy_helper.to_array(t).copy()) for t in model.graph.initializer}
    if ops[:2] != ["Sub", "Div"] or ops[-1] != "Gemm" or "obs_normalizer._mean" not in weights:
        raise PolicyLoadError(
            f"{path} is not a PPO actor exported by hwbc train (graph {' '.join(ops[:4])} ... "
            f"{ops[-1] if ops else ''}; "
            "a SAC export ends in a tanh squash: fine-tune that one from its checkpoint)"
        )
    divisor_name = next(n.input[1] for n in model.graph.node if n.op_type == "Div")
    if divisor_name not in weights:
        raise PolicyLoadError(f"{path}: the normaliser's divisor {divisor_name!r} is not a stored tensor")
    eps = EmpiricalNormalization(1).eps
    std = (weights.pop(divisor_name) - eps).clamp_min(0.0)
    actor = {k: v for k, v in weights.items() if k.startswith("mlp.") or k == "obs_normalizer._mean"}
    actor.update({"obs_normalizer._std": std, "obs_normalizer._var": std.square()})
    actor["obs_normalizer.count"] = torch.tensor(1_000_000, dtype=torch.long)
    return {"actor_state_dict": actor, "iter": None}


def load_resume(path: str | Path, map_location: str = "cpu") -> dict:
    """A checkpoint to resume from: an rsl_rl ``model_<it>.pt`` (:func:`load_checkpoint_dict`) or an
    exported PPO ``policy.onnx`` (:func:`onnx_actor_checkpoint`, actor only)."""
    path = Path(path)
    if path.suffix == ".onnx":
        return onnx_actor_checkpoint(path)
    return load_checkpoint_dict(path, map_location=map_location)


def _checkpoint_obs_dim(ckpt: dict) -> int | None:
    """Input size of the actor in an rsl_rl checkpoint (normaliser mean, else the first Linear)."""
    sd = ckpt.get("actor_state_dict", {})
    if "obs_normalizer._mean" in sd:
        return int(sd["obs_normalizer._mean"].shape[-1])
    weights = [v for k, v in sd.items() if k.startswith("mlp.") and k.endswith("weight")]
    return int(weights[0].shape[1]) if weights else None


def _checkpoint_problem(path: Path, map_location: str) -> tuple[dict | None, str]:
    """(checkpoint dict, "") or (None, why it cannot be used)."""
    try:
        # weights_only: tensors and plain containers only. A checkpoint is data: a full unpickle would
        # run whatever code a crafted file names (rsl_rl's own runner.load unpickles in full).
        ckpt = torch.load(str(path), map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as e:
        if "weights only" in str(e).lower():
            return None, (
                "it holds objects other than tensors and plain containers, and loading those could run code "
                "(refused; only weights-only checkpoints are read)"
            )
        return None, f"corrupt or not a torch file ({type(e).__name__})"
    except Exception as e:
        return None, f"corrupt or not a torch file ({type(e).__name__})"
    if not isinstance(ckpt, dict) or "actor_state_dict" not in ckpt:
        return None, "a torch file, but not an rsl_rl checkpoint (no actor_state_dict)"
    return ckpt, ""


def load_checkpoint_dict(path: str | Path, map_location: str = "cpu") -> dict:
    """An rsl_rl checkpoint ``model_<it>.pt`` as a dict of state dicts, read with ``weights_only=True``.

    Raises:
        FileNotFoundError: no such file.
        PolicyLoadError: corrupt, not a checkpoint, or holding anything but tensors and plain containers
            (a pickle that could run code is refused, never unpickled in full).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    ckpt, problem = _checkpoint_problem(path, map_location)
    if ckpt is None:
        raise PolicyLoadError(f"cannot load checkpoint {path}: {problem}")
    return ckpt


def load_into_runner(runner: OnPolicyRunner, ckpt: dict, source: str = "the checkpoint") -> None:
    """``runner.load`` on an already loaded (weights-only) checkpoint dict.

    rsl_rl's ``OnPolicyRunner.load(path)`` calls ``torch.load(path, weights_only=False)``; this does the
    rest of what it does (models, optimiser, iteration) without unpickling anything.

    Across algorithms: a PPO checkpoint into a SAC runner carries the actor (:func:`ppo_actor_to_sac`;
    critics, temperature and optimisers start fresh) and continues the iteration count; an actor-only
    dict (:func:`onnx_actor_checkpoint`) loads the actor alone (PPO: its std from ``init_std``). A SAC
    checkpoint into a PPO runner is refused: a tanh-squashed actor with a state-dependent std has no
    PPO (linear-output Gaussian) equivalent.

    Raises:
        PolicyLoadError: the state dicts do not fit the runner's networks (``source`` names the file), or
            a SAC checkpoint for a PPO runner.
    """
    is_sac = isinstance(runner, OffPolicyRunner)
    kind = checkpoint_algorithm(ckpt)
    if kind == "sac" and not is_sac:
        raise PolicyLoadError(
            f"{source} is a SAC checkpoint: resume it with --algorithm sac "
            "(a squashed SAC actor does not carry into PPO)"
        )
    load_cfg = None
    if (is_sac and kind == "ppo") or "critic_state_dict" not in ckpt:
        load_cfg = {"actor": True}
        actor = runner.alg.get_policy()
        try:
            if is_sac:
                state = ppo_actor_to_sac(ckpt["actor_state_dict"], actor, runner.env.num_actions)
            else:  # actor only: the keys it lacks (PPO's std) keep the fresh runner's values
                state = {**actor.state_dict(), **ckpt["actor_state_dict"]}
        except PolicyLoadError as e:
            raise PolicyLoadError(f"{source}: {e}") from None
        ckpt = {"actor_state_dict": state, "iter": ckpt.get("iter")}
    try:
        loaded_iteration = runner.alg.load(ckpt, load_cfg, True)
    except (RuntimeError, KeyError) as e:  # load_state_dict: other layer sizes or names
        lines = [line.strip() for line in str(e).splitlines() if line.strip()][:2]
        raise PolicyLoadError(
            f"{source} does not fit these networks (another train config?): {' '.join(lines) or type(e).__name__}"
        ) from None
    if loaded_iteration:
        runner.current_learning_iteration = int(ckpt["iter"])
    elif load_cfg is not None and ckpt.get("iter") is not None:
        runner.current_learning_iteration = int(ckpt["iter"])  # PPO-then-SAC: the count goes on


def export_policy(runner: OnPolicyRunner, directory: str | Path, meta: PolicyMeta) -> tuple[Path, Path]:
    """Write ``policy.onnx`` and ``policy.pt`` (TorchScript) with the metadata embedded.

    Both compute ``action = mlp(normalise(obs))`` for ``obs`` (1, obs_dim) float32. Each file is written
    under a temporary name and moved into place (``os.replace``): never a half-written policy.
    """
    import onnx

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    onnx_path, jit_path = directory / "policy.onnx", directory / "policy.pt"
    tmp_onnx = directory / ".policy.onnx.tmp"
    runner.export_policy_to_onnx(str(directory), tmp_onnx.name)
    model = onnx.load(str(tmp_onnx))
    prop = model.metadata_props.add()
    prop.key, prop.value = META_KEY, meta.to_json()
    # Saved as one self-contained file (the exporter may have written the weights to a side file).
    onnx.save(model, str(tmp_onnx), save_as_external_data=False)
    side = tmp_onnx.with_name(tmp_onnx.name + ".data")
    if side.exists():
        side.unlink()
    os.replace(tmp_onnx, onnx_path)
    scripted = torch.jit.script(runner.alg.get_policy().as_jit().to("cpu"))
    tmp_jit = directory / ".policy.pt.tmp"
    scripted.save(str(tmp_jit), _extra_files={META_KEY + ".json": meta.to_json()})
    os.replace(tmp_jit, jit_path)
    write_meta_file(meta, directory)
    return onnx_path, jit_path


def load_checkpoint_actor(path: str | Path, ckpt: dict | None = None) -> LoadedPolicy:
    """The deterministic actor of an rsl_rl checkpoint written by :func:`train`.

    Needs ``train_cfg.json`` and ``policy_meta.json`` next to the checkpoint (written by :func:`train`).
    """
    from rsl_rl.models import MLPModel
    from rsl_rl.utils import resolve_class

    path = Path(path)
    ckpt = ckpt if ckpt is not None else load_checkpoint_dict(path)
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
    overwrite: bool = False,
    backend: str = "local",
    ray_address: str | None = None,
    algorithm: str = "ppo",
) -> TrainResult:
    """Train a policy with rsl_rl PPO or SAC; write checkpoints, TensorBoard logs and the exported actor.

    Args:
        robot: robot or registered name. mode: ``hybrid`` or ``pure_rl``.
        iterations: iterations (each ``train_cfg.num_steps_per_env`` steps of every env, then the updates).
        num_envs, num_workers: environments and worker processes (0 = in-process).
        out_dir: run folder (see module docstring). resume: checkpoint to continue from (``model_<it>.pt``
            of either algorithm, see :func:`load_into_runner`, or an exported PPO ``policy.onnx``).
        seed: seeds the environments and (inside a forked torch RNG state) the network init.
        env_cfg, train_cfg, classical_factory, device: see :class:`EnvCfg`, :class:`TrainCfg` (PPO) or
            :class:`SacCfg` (SAC), :class:`ResidualVecEnv`.
        algorithm: ``ppo`` (``OnPolicyRunner``) or ``sac`` (``OffPolicyRunner``).
        torch_threads: torch intra-op threads during training (restored afterwards); ``None`` keeps
            torch's setting. 1 by default: the networks are small and the worker processes need the
            cores; more threads oversubscribe the CPU and slow PPO updates down (docs/results/notes.md).
        overwrite: replace a non-empty ``out_dir`` that holds an earlier run (:data:`RUN_MARKERS`), as a
            whole, once this run has finished.
        backend: ``local`` (worker processes here) or ``ray``: the ``num_workers`` env workers are Ray
            actors (:class:`rl_residual.ray_vec_env.RayResidualVecEnv`, same observations and rewards), on
            the cluster at ``ray_address`` or on a Ray instance started here (None); PPO runs here.

    The run is written to a staging folder beside ``out_dir`` that replaces ``out_dir`` when training and
    export are done, so ``out_dir`` holds either the previous run or this one. On a KeyboardInterrupt the
    complete checkpoints so far are kept in ``<out_dir>.interrupted`` (the exception's ``staged``
    attribute; None when there were none).

    Raises:
        OutputError: ``out_dir`` is not empty and ``overwrite`` is False, or cannot be written.
        ValueError: bad mode / iterations / backend / algorithm (or a ``train_cfg`` of the other one), or
            Ray not installed.
        FileNotFoundError, PolicyLoadError: bad ``resume``.
        ObservationSizeError: ``resume`` has another observation size than this environment.
    """
    validate_algorithm(algorithm)
    if train_cfg is not None and isinstance(train_cfg, SacCfg) != (algorithm == "sac"):
        raise ValueError(f"algorithm {algorithm!r} takes a {'SacCfg' if algorithm == 'sac' else 'TrainCfg'} train_cfg")
    args = (robot, mode, iterations, num_envs, num_workers, out_dir, resume, seed, env_cfg, train_cfg, algorithm)
    kwargs = {"classical_factory": classical_factory, "device": device, "torch_threads": torch_threads}
    if backend == "local":
        return _train(*args, **kwargs, overwrite=overwrite, env_cls=ResidualVecEnv)
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; available backends: {', '.join(BACKENDS)}")

    if num_workers < 1:
        raise ValueError("backend 'ray' needs num_workers >= 1 (the Ray actors that step the environments)")
    with ray_session(ray_address, num_cpus=num_workers):  # Ray lives as long as the training: its actors
        from rl_residual.ray_vec_env import RayResidualVecEnv

        return _train(*args, **kwargs, overwrite=overwrite, env_cls=RayResidualVecEnv)


def _train(
    robot: Robot | str,
    mode: str,
    iterations: int,
    num_envs: int,
    num_workers: int,
    out_dir: str | Path,
    resume: str | Path | None,
    seed: int,
    env_cfg: EnvCfg | None,
    train_cfg: TrainCfg | SacCfg | None,
    algorithm: str,
    *,
    classical_factory: ClassicalFactory | None,
    device: str,
    torch_threads: int | None,
    overwrite: bool,
    env_cls: type[ResidualVecEnv],
) -> TrainResult:
    """:func:`train` with the environment class of its backend."""
    if validate_mode(mode) == "classical":
        raise ValueError("nothing to train in 'classical' mode (the action is ignored); use 'hybrid' or 'pure_rl'")
    if iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    robot = load_robot(robot) if isinstance(robot, str) else robot
    env_cfg = env_cfg or EnvCfg.for_robot(robot.config.name)
    cfg_cls = SacCfg if algorithm == "sac" else TrainCfg
    train_cfg = train_cfg or cfg_cls.for_robot(robot.config.name)
    out_dir = Path(out_dir)
    ckpt = load_resume(Path(resume), map_location=device) if resume is not None else None
    if ckpt is not None and checkpoint_algorithm(ckpt) == "sac" and algorithm != "sac":
        raise PolicyLoadError(
            f"checkpoint {resume} is a SAC checkpoint: resume it with --algorithm sac (a squashed SAC actor does "
            "not carry into PPO)"
        )
    check_output_dir(out_dir, "training run folder", overwrite=overwrite, markers=RUN_MARKERS)
    # Worker processes inherit an ignored SIGINT: a Ctrl-C then reaches the trainer alone (one clean
    # stop, not a traceback per worker).
    with ignore_sigint():
        env = env_cls(robot, num_envs, mode, env_cfg, num_workers, classical_factory, seed=seed, device=device)
    threads = torch.get_num_threads()
    if torch_threads is not None:
        torch.set_num_threads(torch_threads)
    try:
        if ckpt is not None:
            ckpt_dim = _checkpoint_obs_dim(ckpt)
            if ckpt_dim is not None:
                check_obs_size(ckpt_dim, env.obs_dims["policy"], str(resume), f"robot {robot.config.name}, mode {mode}")
        meta = PolicyMeta.from_env(robot, mode, env_cfg, env.obs_dims["policy"], env.classical_name)
        try:
            # The run is written to a fresh folder beside out_dir that replaces it at the end: earlier
            # checkpoints in out_dir are never mixed with (or reported as) this run's.
            with staged_dir(out_dir, overwrite=overwrite, keep_on_interrupt=True, markers=RUN_MARKERS) as stage:
                atomic_write_json(stage / "env_cfg.json", env_cfg.to_dict())
                atomic_write_json(stage / "train_cfg.json", train_cfg.to_rsl_rl(mode))
                atomic_write_json(stage / f"{algorithm}_cfg.json", train_cfg.to_dict())
                write_meta_file(meta, stage)
                # rsl_rl initialises its networks from torch's global generator: fork it, so that training
                # is reproducible from `seed` without changing the caller's random state.
                with torch.random.fork_rng(devices=[]):
                    torch.manual_seed(seed)
                    runner = make_runner(env, train_cfg, stage, device)
                    # rsl_rl stores the git state (commit, status, diff) of these repositories in out_dir/git.
                    runner.add_git_repo_to_log(__file__)
                    if ckpt is not None:
                        load_into_runner(runner, ckpt, f"checkpoint {resume}")
                    runner.learn(num_learning_iterations=iterations, init_at_random_ep_len=resume is None)
                _close_writer(runner)
                export_policy(runner, stage / "exported", meta)
                name = f"model_{runner.current_learning_iteration}.pt"
                if not (stage / name).is_file():
                    raise RuntimeError(f"rsl_rl did not write its final checkpoint {name}")
        except KeyboardInterrupt as e:
            with ignore_sigint():  # a second Ctrl-C must not cut the clean-up short
                _keep_interrupted_run(e, out_dir)
            raise
        exported = out_dir / "exported"
        return TrainResult(
            out_dir, out_dir / name, exported / "policy.onnx", exported / "policy.pt", runner.current_learning_iteration
        )
    finally:
        env.close()
        torch.set_num_threads(threads)


def _close_writer(runner: OnPolicyRunner) -> None:  # OffPolicyRunner is an OnPolicyRunner
    """Close rsl_rl's TensorBoard writer (its files are complete before the run folder is moved)."""
    writer = getattr(getattr(runner, "logger", None), "writer", None)
    if writer is not None and hasattr(writer, "close"):
        writer.close()


def _keep_interrupted_run(e: KeyboardInterrupt, out_dir: Path) -> None:
    """A stopped run keeps its complete checkpoints (to export, see :func:`export_checkpoint`) in
    ``<out_dir>.interrupted``; a checkpoint cut short by the Ctrl-C is removed, ``out_dir`` is untouched."""
    stage = getattr(e, "staged", None)
    if stage is None:
        return
    for f in Path(stage).glob("model_*.pt"):
        if _checkpoint_problem(f, "cpu")[0] is None:
            f.unlink()
    if not any(Path(stage).glob("model_*.pt")):
        shutil.rmtree(stage, ignore_errors=True)
        e.staged = None  # type: ignore[attr-defined]
        return
    kept = out_dir.with_name(out_dir.name + ".interrupted")
    i = 1
    while kept.exists():
        kept, i = out_dir.with_name(f"{out_dir.name}.interrupted-{i}"), i + 1
    os.replace(stage, kept)
    e.staged = kept  # type: ignore[attr-defined]


def export_checkpoint(
    checkpoint: str | Path,
    out_dir: str | Path | None = None,
    train_cfg: TrainCfg | SacCfg | None = None,
    env_cfg: EnvCfg | None = None,
    overwrite: bool = False,
) -> tuple[Path, Path]:
    """Export the actor of a checkpoint written by :func:`train` (e.g. a run stopped early) to
    ``policy.onnx`` + ``policy.pt``, as :func:`train` does at its end.

    Needs ``policy_meta.json`` (robot, mode) next to the checkpoint; ``env_cfg`` / ``train_cfg`` must be
    the ones of the run (default: the run's ``env_cfg.json`` / ``ppo_cfg.json`` or ``sac_cfg.json`` (after
    the checkpoint's algorithm) written by :func:`train`, else the robot's defaults); ``out_dir`` defaults
    to ``<run>/exported``; policy files already there are replaced only with ``overwrite``.

    Raises:
        FileNotFoundError, PolicyLoadError: see :func:`load_checkpoint_dict`.
        OutputError: ``policy.onnx`` / ``policy.pt`` exist in ``out_dir`` and ``overwrite`` is False.
    """
    checkpoint = Path(checkpoint)
    target = Path(out_dir) if out_dir else checkpoint.parent / "exported"
    for name in ("policy.onnx", "policy.pt"):
        check_output_file(target / name, "exported policy", overwrite=overwrite)
    ckpt = load_checkpoint_dict(checkpoint)  # weights only; clear errors for a missing or corrupt file
    meta = read_meta_file(checkpoint.parent)
    if meta is None:
        raise PolicyLoadError(f"policy_meta.json missing next to {checkpoint}: cannot rebuild its environment")
    run = checkpoint.parent
    if env_cfg is None:
        saved = run / "env_cfg.json"
        env_cfg = EnvCfg.from_dict(json.loads(saved.read_text())) if saved.is_file() else EnvCfg.for_robot(meta.robot)
    algorithm = checkpoint_algorithm(ckpt)
    cfg_cls = SacCfg if algorithm == "sac" else TrainCfg
    if train_cfg is None:
        saved, base = run / f"{algorithm}_cfg.json", cfg_cls.for_robot(meta.robot)
        train_cfg = cfg_cls.from_dict(json.loads(saved.read_text()), base) if saved.is_file() else base
    elif not isinstance(train_cfg, cfg_cls):
        raise PolicyLoadError(f"checkpoint {checkpoint} is a {algorithm.upper()} checkpoint; pass a {cfg_cls.__name__}")
    env = ResidualVecEnv(load_robot(meta.robot), 1, meta.mode, env_cfg, num_workers=0)
    try:
        check_obs_size(meta.obs_dim, env.obs_dims["policy"], str(checkpoint), f"robot {meta.robot}, mode {meta.mode}")
        runner = make_runner(env, train_cfg, None)
        load_into_runner(runner, ckpt, f"checkpoint {checkpoint}")
        return export_policy(runner, target, meta)
    finally:
        env.close()


def default_train_cfg_dict(mode: str, algorithm: str = "ppo") -> dict:
    """The rsl_rl train_cfg dict of the default :class:`TrainCfg` (``ppo``) or :class:`SacCfg` (``sac``),
    for inspection / YAML."""
    cfg = SacCfg() if validate_algorithm(algorithm) == "sac" else TrainCfg()
    return copy.deepcopy(cfg.to_rsl_rl(mode))
