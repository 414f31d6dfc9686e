"""``CommandCfg.resample_interval_s``: new velocity commands within an episode (legged_gym's resampling).

Off by default (one command per episode, the draws unchanged); on, the command changes after each drawn
interval and only then, the policy observes the new one and the reward tracks it, reproducibly per seed.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from rl_residual import CommandCfg, DomainRandCfg, EnvCfg, ResidualEnvCore

CFG = EnvCfg(domain_rand=DomainRandCfg.nominal(), state="truth", init_base_vel=0.0)


def _commands(go2, cfg: EnvCfg, steps: int, seed: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """(steps, 3) the command of each policy step and (steps, 3) the policy's observed (unscaled) command."""
    core = ResidualEnvCore(go2, "pure_rl", cfg, None, np.random.default_rng(seed))
    core.reset()
    scale = np.array([2.0, 2.0, 0.25])  # the default command term's scale
    cmds, seen = [], []
    for _ in range(steps):
        res = core.step(np.zeros(go2.nj))
        cmds.append(core.params.command.copy())
        sl = core.policy_group.slice_of("command")
        seen.append(res.obs_policy[sl][:3] / scale)
    return np.asarray(cmds), np.asarray(seen)


def test_default_is_one_command_per_episode(go2):
    cmds, _ = _commands(go2, CFG, 120)
    assert (cmds == cmds[0]).all()
    # The episode's draws are those of CommandCfg.sample on the env's generator (unchanged by the option).
    rng = np.random.default_rng(5)
    assert np.array_equal(cmds[0], CFG.commands.sample(rng))


def test_commands_change_after_each_interval_only(go2):
    cfg = replace(CFG, commands=replace(CFG.commands, resample_interval_s=(1.0, 1.0), standing_prob=0.0))
    cmds, seen = _commands(go2, cfg, 160)  # 3.2 s at 50 Hz
    changes = np.flatnonzero(np.any(np.diff(cmds, axis=0) != 0.0, axis=1)) + 1
    # Every 1.0 s = 50 policy steps: the command of step k (0-based, ending at (k + 1) * 0.02 s) is new at
    # k = 49, 99, 149 (t = 1.0, 2.0, 3.0 s).
    assert changes.tolist() == [49, 99, 149]
    lo = np.array([r[0] for r in (cfg.commands.lin_vel_x, cfg.commands.lin_vel_y, cfg.commands.yaw_rate)])
    hi = np.array([r[1] for r in (cfg.commands.lin_vel_x, cfg.commands.lin_vel_y, cfg.commands.yaw_rate)])
    assert ((cmds >= lo) & (cmds <= hi)).all()
    # The policy observes the command in force (float32 observation).
    np.testing.assert_allclose(seen, cmds, atol=1e-6)
    # Reproducible per seed, different across seeds.
    again, _ = _commands(go2, cfg, 160)
    assert np.array_equal(again, cmds)
    other, _ = _commands(go2, cfg, 160, seed=6)
    assert not np.array_equal(other, cmds)


def test_resample_interval_is_validated():
    with pytest.raises(ValueError, match="resample_interval_s"):
        CommandCfg(resample_interval_s=(2.0, 1.0))
    with pytest.raises(ValueError, match="resample_interval_s"):
        CommandCfg(resample_interval_s=(0.0, 1.0))
