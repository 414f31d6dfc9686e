"""The batched classical controller returns what independent controllers return (closed loop, both robots),
and the RL env with its batched base rolls out as with a controller per environment."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from rl_residual import EnvCfg
from rl_residual.config import DomainRandCfg
from rl_residual.core import full_rate_classical_factory
from rl_residual.vec_env import ResidualVecEnv
from robots.plant import Perturbations, Plant, Push
from wbc import ClassicalController, default_classical_config
from wbc.batched import BatchedClassicalController

FIELDS = ("q_des", "qd_des", "tau_ff", "kp", "kd")


def _closed_loop(robot, qp: str, duration_s: float, seed: int, friction: bool = False, config=None):
    """N = 4 robots driven by the batched controller (different commands, pushes, one reset mid-way);
    independent controllers read the same states. ``friction``: robots 0 and 1 on plants with joint
    friction (their friction observers' gates open). Returns (max |command difference|, stance masks seen
    in one step together, the batched controller)."""
    rng = np.random.default_rng(seed)
    n = 4
    cmds = [np.array([0.4, 0.0, 0.0]), np.array([0.2, 0.1, 0.3]), np.zeros(3), np.array([-0.2, 0.0, -0.2])]
    plants = []
    for i in range(n):
        f = rng.uniform(-40.0, 40.0, 2)
        joint = {"joint_damping": 2.0, "joint_friction": 0.3} if friction and i < 2 else {}
        plants.append(Plant(robot, Perturbations(pushes=(Push(0.1 + 0.1 * i, 0.1, (f[0], f[1], 0.0)),), **joint)))
    batched = BatchedClassicalController(robot, n, qp=qp, config=config)
    independent = [ClassicalController(robot, config=config) for _ in range(n)]
    for i in range(n):
        s = plants[i].observe(cmds[i])
        batched.reset(i, s)
        independent[i].reset(s)
    dec = int(round(batched.control_dt / robot.dt))
    k_reset = int(round(0.5 * duration_s / robot.dt / dec)) * dec
    diff, mixed = 0.0, 0
    for k in range(int(round(duration_s / robot.dt))):
        if k % dec == 0:
            if k == k_reset:  # robot 2 starts a new episode from rest, with robot 1's command
                plants[2].reset(Perturbations())
                cmds[2] = cmds[1]
                s = plants[2].observe(cmds[2])
                batched.reset(2, s)
                independent[2].reset(s)
            states = [p.observe(c) for p, c in zip(plants, cmds, strict=True)]
            # Every step but one steps all robots; every 5th step a subset (as the env's resets do).
            robots = [0, 2, 3] if k > 0 and k % (5 * dec) == 0 else [0, 1, 2, 3]
            out = batched.compute([states[i] for i in robots], [states[i].t for i in robots], robots=robots)
            ref = [independent[i].compute(states[i], states[i].t) for i in robots]
            for a, b in zip(out, ref, strict=True):
                for f in FIELDS:
                    diff = max(diff, float(np.abs(getattr(a, f) - getattr(b, f)).max()))
            contacts = {independent[i]._contact_eff.tobytes() for i in robots}
            mixed = max(mixed, len(contacts))
            for i, cmd in zip(robots, out, strict=True):
                plants[i].set_command(cmd)
        for p in plants:
            p.step()
    assert not any(p.fallen() for p in plants)
    return diff, mixed, batched


@pytest.mark.parametrize("qp", ["sequential", "pool"])
def test_batched_go2_equals_independent_controllers(go2, qp):
    diff, mixed, _ = _closed_loop(go2, qp, duration_s=0.8, seed=0)
    assert mixed >= 2, "the robots must be in different contact states at some step"
    assert diff <= 1e-8


def test_batched_friction_observers_equal_independent_ones(go2):
    # Two of the four robots walk on joint friction: their observers' gates open (the estimate is fed
    # forward) while the others' stay shut, all rows of one observer updated together.
    diff, _, batched = _closed_loop(go2, "sequential", duration_s=0.8, seed=2, friction=True)
    opened = [c.info()["friction_gate_opened_at_s"] for c in batched.controllers]
    assert opened[0] is not None and opened[1] is not None and opened[3] is None
    assert diff <= 1e-8


def test_batched_speed_scheduled_controllers_equal_independent_ones(go2):
    # A speed schedule at low speeds: the robots' commands (0 to 0.45 m/s) ramp through different levels,
    # so robots in one stance group run different WBC gains, weights and pyramids in the same step.
    from wbc.search_space import scheduled_config

    base = default_classical_config(go2)
    params = {"wbc_mu_ratio": 0.8, "raibert_gain": 0.4, "wbc_w_swing": 2.0, "kp_stance": 1.3, "mpc_alpha": 2.0}
    diff, _, batched = _closed_loop(
        go2, "sequential", 0.8, seed=3, config=scheduled_config(go2, base, params, (0.05, 0.4))
    )
    levels = {c._level for c in batched.controllers}
    assert len(levels) >= 2, levels
    assert diff <= 1e-8


def test_batched_g1_equals_independent_controllers(g1):
    diff, mixed, _ = _closed_loop(g1, "sequential", duration_s=0.8, seed=1)
    assert mixed >= 2
    assert diff <= 1e-8


def test_batched_controller_rejects_mixed_configs(go2):
    a = ClassicalController(go2)
    b = ClassicalController(go2, config=replace(a.config, kp_swing=20.0))
    with pytest.raises(ValueError, match="same config"):
        BatchedClassicalController(go2, controllers=[a, b])
    with pytest.raises(ValueError, match="n must be"):
        BatchedClassicalController(go2, 0)


def test_env_with_batched_base_equals_per_env_base(go2):
    """Same seeds, random residual actions, pushes and resets (short episodes): identical rollouts."""
    cfg = EnvCfg(episode_length_s=0.3, domain_rand=replace(DomainRandCfg(), push_interval_s=(0.05, 0.15)))
    rng = np.random.default_rng(4)
    actions = rng.uniform(-1.0, 1.0, (25, 3, go2.nj))
    rolls = []
    for batch in (True, False):
        env = ResidualVecEnv(
            go2, 3, "hybrid", cfg, num_workers=0, classical_factory=full_rate_classical_factory, seed=7,
            batch_classical=batch,
        )  # fmt: skip
        assert (env._local.batched is not None) == batch
        out = []
        for a in actions:
            obs, rew, done, _ = env.step(torch.from_numpy(a))
            out.append(np.concatenate([obs["critic"].numpy().ravel(), rew.numpy(), done.numpy()]))
        rolls.append(np.array(out))
        env.close()
    assert np.abs(rolls[0] - rolls[1]).max() <= 1e-8
    assert rolls[0][:, -3:].sum() >= 1, "some episode must end (and reset) within the rollout"
