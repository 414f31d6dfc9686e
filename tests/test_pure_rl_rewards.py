"""The legged_gym reward terms of the Go2 pure-RL policy and its stage config.

The swing clocks of ``feet_air_time`` follow legged_gym's ``_reward_feet_air_time`` step by step;
``collision`` counts the penalised bodies that touch the floor in MuJoCo's contacts (robot lowered onto
the floor); ``dof_pos_limits`` uses soft limits at 0.9 of each range; ``only_positive_rewards`` clips
as legged_gym does. The hybrid's defaults and the shipped hybrid configs do not change.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest

from hwbc.policies import POLICIES_DIR
from rl_residual import DomainRandCfg, EnvCfg, ResidualEnvCore, RewardCfg
from rl_residual.rewards import REWARD_TERMS, compute_reward, compute_reward_diverged

ROOT = Path(__file__).resolve().parents[1]
STAGE1 = ROOT / "examples" / "train" / "go2_pure_rl_stage1.json"
PPO = ROOT / "examples" / "train" / "go2_pure_rl_ppo.json"

#: The reward weights before the legged_gym terms were added (session 8): the defaults must stay these.
DEFAULTS_BEFORE = (
    ("track_lin_vel", 1.0),
    ("track_ang_vel", 0.5),
    ("lin_vel_error", 0.0),
    ("yaw_rate_error", 0.0),
    ("lin_vel_oscillation", 0.0),
    ("yaw_rate_oscillation", 0.0),
    ("lin_vel_z", -2.0),
    ("ang_vel_xy", -0.05),
    ("orientation", -1.0),
    ("base_height", -10.0),
    ("torques", -2e-4),
    ("action_rate", -0.01),
    ("residual", -0.1),
    ("foot_slip", -0.25),
    ("termination", -200.0),
)
LEGGED_GYM_TERMS = ("dof_acc", "dof_vel", "feet_air_time", "dof_pos_limits", "collision")


def _core(go2, **rewards) -> ResidualEnvCore:
    cfg = EnvCfg(domain_rand=DomainRandCfg.nominal(), state="truth", rewards=RewardCfg(**rewards))
    core = ResidualEnvCore(go2, "pure_rl", cfg, None, np.random.default_rng(0))
    core.reset()
    return core


def test_hybrid_defaults_and_shipped_configs_unchanged():
    assert RewardCfg().weights == DEFAULTS_BEFORE
    assert not RewardCfg().only_positive_rewards and RewardCfg().collision_bodies is None
    for robot in ("go2", "g1"):
        assert EnvCfg.for_robot(robot).rewards == RewardCfg()
        shipped = EnvCfg.from_dict(json.loads((POLICIES_DIR / f"{robot}_hybrid" / "env_cfg.json").read_text()))
        assert not set(shipped.rewards.names) & set(LEGGED_GYM_TERMS)
        assert not shipped.rewards.only_positive_rewards
    assert all(not REWARD_TERMS[n].in_defaults and REWARD_TERMS[n].weight == 0.0 for n in LEGGED_GYM_TERMS)


def test_feet_air_time_clock_is_legged_gym(go2):
    core = _core(go2, weights=(("feet_air_time", 1.0),))
    s0 = core.observe()
    # From a stand on all four feet (the reset's joint noise may lift one): the clocks at 0.
    core._last_foot_contact[:] = True
    core._air_time[:] = 0.0
    dt = core.cfg.policy_dt
    # Foot 0 swings for 4 policy steps and lands; legged_gym's one-step contact filter drops the first
    # airborne step and the touchdown step counts: 4 * dt in the air at the touchdown.
    swing = [False, False, False, False, True, True]
    touchdowns = []
    for c in swing:
        contact = np.array([c, True, True, True])
        touchdowns.append(core._update_air_time(replace(s0, foot_contact=contact)))
    touchdowns = np.array(touchdowns)
    assert touchdowns[4, 0] == pytest.approx(4 * dt, abs=1e-12)
    assert np.count_nonzero(touchdowns) == 1  # one touchdown, feet 1-3 never left the floor
    # The term on that touchdown: (0.08 - 0.5) s below the target, only while the command asks to walk.
    ctx = _ctx(core, replace(s0, command=np.array([0.5, 0.0, 0.0])), feet_touchdown_air_time=touchdowns[4])
    assert REWARD_TERMS["feet_air_time"].fn(ctx) == pytest.approx(4 * dt - 0.5, abs=1e-12)
    ctx = _ctx(core, replace(s0, command=np.array([0.05, 0.05, 0.5])), feet_touchdown_air_time=touchdowns[4])
    assert REWARD_TERMS["feet_air_time"].fn(ctx) == 0.0  # |v_xy_cmd| <= 0.1 m/s: standing


def _ctx(core: ResidualEnvCore, state, **fields):
    from rl_residual.rewards import RewardContext

    nj, nc = core.nj, len(state.point_contact)
    base = RewardContext(
        state, np.zeros(nj), np.zeros(nj), np.zeros(nj), 0.0, np.zeros(nc), state.point_contact, False, 0.3, 0.25
    )
    return replace(base, **fields)


def test_collision_counts_thighs_and_calves_on_the_floor(go2):
    core = _core(go2, weights=(("collision", -1.0),), collision_bodies="_(thigh|calf)$")
    m, d = core.model, core.data
    mujoco.mj_forward(m, d)
    assert core._collision_count() == 0  # standing: only the feet touch
    counts = {}
    for z, pattern in ((0.2, "_(thigh|calf)$"), (0.15, "_(thigh|calf)$"), (0.15, "_thigh$"), (0.1, "_calf$")):
        core._collision_geoms = _geoms(m, pattern)
        d.qpos[2] = z
        mujoco.mj_forward(m, d)
        counts[(z, pattern)] = core._collision_count()
    # Lowered to 0.2 m the four calves reach the floor, at 0.15 m the thighs too (the base at 0.1 m is
    # not counted: it is not a collision body).
    assert counts == {(0.2, "_(thigh|calf)$"): 4, (0.15, "_(thigh|calf)$"): 8, (0.15, "_thigh$"): 4, (0.1, "_calf$"): 4}


def _geoms(model, pattern):
    from rl_residual.core import collision_geom_bodies

    return collision_geom_bodies(model, pattern)


def test_collision_bodies_errors(go2):
    from rl_residual.core import collision_geom_bodies

    with pytest.raises(ValueError, match="matches no body"):
        collision_geom_bodies(go2.mj_model, "^no_such_body$")
    with pytest.raises(ValueError, match="not a regular expression"):
        RewardCfg(collision_bodies="(thigh")


def test_dof_pos_limits_soft_limits(go2):
    core = _core(go2, weights=(("dof_pos_limits", -10.0),))
    lo, hi = go2.limits.q_min, go2.limits.q_max
    assert np.allclose(core._q_soft_max - core._q_soft_min, 0.9 * (hi - lo))
    s = core.observe()
    at_limits = replace(s, q_joints=np.where(np.arange(go2.nj) % 2 == 0, lo, hi))
    ctx = _ctx(core, at_limits, q_soft_min=core._q_soft_min, q_soft_max=core._q_soft_max)
    # At its hard limit a joint is 0.05 of its range beyond the soft one; at the nominal pose none is.
    assert REWARD_TERMS["dof_pos_limits"].fn(ctx) == pytest.approx(0.05 * np.sum(hi - lo), rel=1e-12)
    assert REWARD_TERMS["dof_pos_limits"].fn(replace(ctx, state=s)) == 0.0


def test_only_positive_rewards_clips_before_termination(go2):
    core = _core(go2)
    s = replace(core.observe(), command=np.array([1.0, 0.0, 0.0]), v_base_body=np.array([0.0, 0.0, 0.5]))
    ctx = replace(_ctx(core, s), terminated=True)
    weights = (("track_lin_vel", 1.0), ("lin_vel_z", -2.0), ("termination", -10.0))
    dt = 0.02
    _, terms = compute_reward(ctx, RewardCfg(weights=weights), dt)
    rest = terms["track_lin_vel"] + terms["lin_vel_z"]  # exp(-1 / 0.25) - 2 * 0.25 < 0
    assert rest < 0.0
    clipped, terms_c = compute_reward(ctx, RewardCfg(weights=weights, only_positive_rewards=True), dt)
    assert terms_c == terms and clipped == pytest.approx(-10.0 * dt, rel=1e-12)
    plain, _ = compute_reward(ctx, RewardCfg(weights=weights), dt)
    assert plain == pytest.approx(rest - 10.0 * dt, rel=1e-12)
    reward, _ = compute_reward_diverged(RewardCfg(weights=weights, only_positive_rewards=True), dt)
    assert reward == pytest.approx(-10.0 * dt, rel=1e-12)


def test_stage1_config_is_the_legged_gym_go2_recipe(go2):
    cfg = EnvCfg.from_dict(json.loads(STAGE1.read_text()), where=str(STAGE1))
    w = dict(cfg.rewards.weights)
    # legged_gym's Go2 scales (go2_config.py over the base config), orientation added (no height scan here).
    assert w == {
        "track_lin_vel": 1.0, "track_ang_vel": 0.5, "lin_vel_z": -2.0, "ang_vel_xy": -0.05, "orientation": -1.0,
        "base_height": 0.0, "torques": -2e-4, "dof_acc": -2.5e-7, "action_rate": -0.01, "feet_air_time": 1.0,
        "collision": -1.0, "dof_pos_limits": -10.0, "termination": 0.0,
    }  # fmt: skip
    assert cfg.rewards.only_positive_rewards and cfg.rewards.tracking_sigma == 0.25
    assert (cfg.pure_rl_kp, cfg.pure_rl_kd, cfg.action_scale, cfg.policy_dt) == (20.0, 0.5, 0.25, 0.02)
    assert cfg.commands.yaw_rate == (-1.0, 1.0)  # turning in training
    from rl_residual import TrainCfg

    train = TrainCfg.from_dict(json.loads(PPO.read_text()))
    assert train.resolved_init_std("pure_rl") == 1.0 and train.save_interval == 50
    # A rollout on the stage config: every weighted term is logged and finite, the reward clipped at 0.
    core = ResidualEnvCore(go2, "pure_rl", cfg, None, np.random.default_rng(3))
    core.reset()
    for _ in range(10):
        res = core.step(np.zeros(go2.nj))
        assert set(res.terms) == set(w) and all(np.isfinite(v) for v in res.terms.values())
        assert res.reward >= 0.0 or res.terminated  # only positive rewards


def test_stage2_config_adds_the_plant_realism_randomisation():
    s1 = EnvCfg.from_dict(json.loads(STAGE1.read_text()))
    s2 = EnvCfg.from_dict(json.loads((STAGE1.parent / "go2_pure_rl_stage2.json").read_text()))
    # The same task and rewards; the residual's randomisation plus joint friction / damping and model mismatch.
    assert s2.rewards == s1.rewards and s2.commands == s1.commands and s2.pure_rl_kp == s1.pure_rl_kp
    dr = s2.domain_rand
    assert dr.friction == EnvCfg.for_robot("go2").domain_rand.friction and dr.payload_kg == (-1.0, 3.0)
    assert dr.joint_damping[1] >= 2.0 and dr.joint_friction[1] >= 0.3 and dr.link_mass_scale is not None


def test_stage2c_config_is_stage1c_with_the_stage2_randomisation():
    """Stage 2c continues the walking stage-1c policy (docs/results/go2_pure_rl_training.md): its task, rewards,
    gains and observation unchanged, only the randomisation widened to stage 2's."""
    s1c = EnvCfg.from_dict(json.loads((STAGE1.parent / "go2_pure_rl_stage1c.json").read_text()))
    s2 = EnvCfg.from_dict(json.loads((STAGE1.parent / "go2_pure_rl_stage2.json").read_text()))
    s2c = EnvCfg.from_dict(json.loads((STAGE1.parent / "go2_pure_rl_stage2c.json").read_text()))
    assert s2c.domain_rand == s2.domain_rand and s2c.domain_rand != s1c.domain_rand
    assert replace(s2c, domain_rand=s1c.domain_rand) == s1c
