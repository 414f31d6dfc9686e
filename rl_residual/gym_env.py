"""The residual-RL environment as one Gymnasium environment (``hwbc/Go2Hybrid-v0``, ...).

The observation is the flat ``policy`` group (float32, bounded by each term's clip); the critic
group is in ``info["critic_obs"]`` and the reward terms in ``info["reward_terms"]``. The action is
the joint-target action of the mode (``(nj,)`` in [-1, 1] for ``hybrid``; bounded by
``pure_rl_action_clip`` for ``pure_rl``). Stable-Baselines3 can train on it unchanged.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from rl_residual.config import EnvCfg, validate_mode
from rl_residual.core import ClassicalFactory, ResidualEnvCore
from robots import Robot, load_robot

__all__ = ["GYM_IDS", "ResidualGymEnv", "register_envs"]

#: Registered ids -> (robot, mode).
GYM_IDS: dict[str, tuple[str, str]] = {
    "hwbc/Go2Hybrid-v0": ("go2", "hybrid"),
    "hwbc/Go2PureRL-v0": ("go2", "pure_rl"),
    "hwbc/G1Hybrid-v0": ("g1", "hybrid"),
}


class ResidualGymEnv(gym.Env):
    """One residual-RL environment (:class:`rl_residual.core.ResidualEnvCore`) behind the Gymnasium API.

    Args:
        robot: a :class:`Robot` or a registered name. mode: ``hybrid``, ``pure_rl`` or ``classical``.
        cfg: environment config. classical_factory: ``robot -> controller`` (default as in
            :class:`rl_residual.vec_env.ResidualVecEnv`).
        render_mode: ``None`` or ``"rgb_array"`` (offscreen MuJoCo render of the scene).
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        robot: Robot | str = "go2",
        mode: str = "hybrid",
        cfg: EnvCfg | None = None,
        classical_factory: ClassicalFactory | None = None,
        render_mode: str | None = None,
    ) -> None:
        super().__init__()
        self.robot = load_robot(robot) if isinstance(robot, str) else robot
        self.mode = validate_mode(mode)
        self.env_cfg = cfg or EnvCfg()
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.core = ResidualEnvCore(self.robot, mode, self.env_cfg, classical_factory, np.random.default_rng(0))
        low, high = self.core.policy_group.bounds()
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        clip = np.float32(self.core.action_clip)
        self.action_space = gym.spaces.Box(-clip, clip, shape=(self.robot.nj,), dtype=np.float32)
        self._renderer = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        # The core draws everything from the Gymnasium-seeded generator.
        self.core.rng = self.np_random
        obs_p, obs_c = self.core.reset()
        return obs_p, {"critic_obs": obs_c}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        res = self.core.step(np.asarray(action, dtype=float))
        info = {"critic_obs": res.obs_critic, "reward_terms": res.terms, **res.info}
        return res.obs_policy, float(res.reward), bool(res.terminated), bool(res.truncated), info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        import mujoco

        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.core.model, height=240, width=320)
        self._renderer.update_scene(self.core.data)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def register_envs() -> None:
    """Register :data:`GYM_IDS` with Gymnasium (idempotent; done on ``import rl_residual``)."""
    for env_id, (robot, mode) in GYM_IDS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point="rl_residual.gym_env:ResidualGymEnv",
                kwargs={"robot": robot, "mode": mode},
                max_episode_steps=None,  # the environment truncates at its own time limit
            )
