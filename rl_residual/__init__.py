"""Residual RL on top of the classical controller: environments, PPO training (rsl_rl), policies.

Importing the package registers the Gymnasium environments (``hwbc/Go2Hybrid-v0``, ...).

Main entry points:

* :class:`ResidualVecEnv` -- rsl_rl ``VecEnv`` of N MuJoCo simulations in worker processes.
* :class:`ResidualGymEnv` -- one environment behind the Gymnasium API.
* :func:`train` -- PPO with rsl_rl's ``OnPolicyRunner``, checkpoints, TensorBoard, ONNX/TorchScript export.
* :class:`ResidualPolicyController` / :func:`make_hybrid_controller` -- a trained policy in the harness.
"""

from rl_residual.config import CommandCfg, DomainRandCfg, EnvCfg, ObsTermCfg, RewardCfg, TrainCfg
from rl_residual.core import ResidualEnvCore, default_classical_factory, stand_factory
from rl_residual.gym_env import GYM_IDS, ResidualGymEnv, register_envs
from rl_residual.policy import (
    ObservationSizeError,
    PolicyLoadError,
    PolicyMeta,
    ResidualPolicyController,
    load_policy,
    make_hybrid_controller,
)

register_envs()


def __getattr__(name: str):
    # torch / rsl_rl are imported only when the vectorised env or training is used.
    if name == "ResidualVecEnv":
        from rl_residual.vec_env import ResidualVecEnv

        return ResidualVecEnv
    if name in ("train", "TrainResult", "export_checkpoint", "export_policy", "latest_checkpoint"):
        from rl_residual import training as _train

        return getattr(_train, name)
    raise AttributeError(f"module 'rl_residual' has no attribute {name!r}")


__all__ = [
    "GYM_IDS",
    "CommandCfg",
    "DomainRandCfg",
    "EnvCfg",
    "ObsTermCfg",
    "ObservationSizeError",
    "PolicyLoadError",
    "PolicyMeta",
    "ResidualEnvCore",
    "ResidualGymEnv",
    "ResidualPolicyController",
    "ResidualVecEnv",
    "RewardCfg",
    "TrainCfg",
    "TrainResult",
    "default_classical_factory",
    "export_checkpoint",
    "export_policy",
    "latest_checkpoint",
    "load_policy",
    "make_hybrid_controller",
    "register_envs",
    "stand_factory",
    "train",
]
