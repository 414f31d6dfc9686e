"""The observation-term and reward-term registries: one contract over every registered term.

Each observation term of :data:`rl_residual.observations.OBS_TERMS` computes an array of its declared
dimension on a real env state of both robots, has a mirror rule that is an involution, and is placed
in the groups its flags say; the tables in the docstrings are the registry's. Each reward term of
:data:`rl_residual.rewards.REWARD_TERMS` has a default weight and a known value on a known state.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

import rl_residual.observations as observations
import rl_residual.rewards as rewards
from hwbc.external_policy import OBSERVATION_TERMS, term_size
from hwbc.policies import POLICIES_DIR
from rl_residual import EnvCfg, ObsTermCfg, PolicyMeta, ResidualEnvCore, RewardCfg, stand_factory
from rl_residual.config import CLASSICAL_OBS_SOURCES, CRITIC_OBS_SOURCES, MODES, POLICY_OBS_SOURCES
from rl_residual.core import compute_reward_diverged, full_rate_classical_factory
from rl_residual.observations import NJ, OBS_TERMS, ObservationGroup, PerRobot, compute_sources, group_size
from rl_residual.rewards import REWARD_TERMS, RewardContext, compute_reward
from rl_residual.symmetry import SOURCE_MIRROR, group_mirror
from robots.symmetry import sagittal_mirror


@pytest.fixture(scope="module")
def contexts(go2, g1):
    """robot name -> (robot, an ObsContext of a real env state, randomised, after two steps; Go2 on the
    classical trot (gait features), G1 on the stand controller (cheaper to build))."""
    out = {}
    for robot, factory in ((go2, full_rate_classical_factory), (g1, stand_factory)):
        cfg = EnvCfg.for_robot(robot.config.name)
        core = ResidualEnvCore(robot, "hybrid", cfg, factory, np.random.default_rng(0))
        core.reset()
        for _ in range(2):
            core.step(np.full(robot.nj, 0.2))
        ctx = replace(core._context(core.observe()), clock_phase=0.3)
        out[robot.config.name] = (robot, ctx)
    return out


@pytest.mark.parametrize("name", list(OBS_TERMS))
def test_every_observation_term_has_its_declared_dimension(name, contexts):
    term = OBS_TERMS[name]
    assert term.name == name and term.doc
    for robot, ctx in contexts.values():
        value = compute_sources(ctx, (name,))[name]
        assert value.dtype == np.float64 and value.shape == (term.dim_for(robot),), (robot.config.name, value.shape)
        assert np.all(np.isfinite(value))
    go2, g1 = contexts["go2"][0], contexts["g1"][0]
    # A per-robot dimension does depend on the robot: joints (12, 29), feet (4, 2), contact points (4, 8).
    if isinstance(term.dim, PerRobot):
        assert term.dim_for(go2) != term.dim_for(g1)


@pytest.mark.parametrize("name", list(OBS_TERMS))
def test_every_mirror_rule_is_an_involution(name, go2, g1):
    term = OBS_TERMS[name]
    assert term.mirror is not None, f"{name} has no mirror rule"
    rng = np.random.default_rng(0)
    for robot in (go2, g1):
        dim = term.dim_for(robot)
        layout = [{"name": name, "dim": dim, "history": 2, "start": 0}]
        m = group_mirror(layout, sagittal_mirror(robot))
        assert m.exact and sorted(m.index) == list(range(2 * dim)) and set(np.abs(m.sign)) == {1.0}
        x = rng.normal(size=(3, 2 * dim))
        np.testing.assert_array_equal(m(m(x)), x)
    assert SOURCE_MIRROR[name] is term.mirror


def test_name_lists_and_groups_derive_from_the_registry():
    assert POLICY_OBS_SOURCES == tuple(n for n, t in OBS_TERMS.items() if not (t.privileged or t.needs_clock))
    assert set(CRITIC_OBS_SOURCES) == {n for n, t in OBS_TERMS.items() if not t.needs_clock}
    assert CLASSICAL_OBS_SOURCES == tuple(n for n, t in OBS_TERMS.items() if t.needs_classical)
    shipped = [
        EnvCfg.from_dict(json.loads((POLICIES_DIR / f"{r}_hybrid/env_cfg.json").read_text())) for r in ("go2", "g1")
    ]
    for cfg in (EnvCfg(), EnvCfg.for_robot("go2"), EnvCfg.for_robot("g1"), *shipped):
        for mode in MODES:
            policy = [OBS_TERMS[t.source] for t in cfg.terms_for("policy", mode)]
            critic = [OBS_TERMS[t.source] for t in cfg.terms_for("critic", mode)]
            assert not any(t.privileged for t in policy)  # privileged terms never in the policy group
            assert any(t.privileged for t in critic)
            if mode == "pure_rl":
                assert not any(t.needs_classical for t in policy + critic)
    with pytest.raises(ValueError, match="critic only"):
        EnvCfg(policy_terms=(ObsTermCfg("lin_vel_body"),))
    with pytest.raises(ValueError, match="needs a gait clock"):
        ObsTermCfg("gait_clock")
    with pytest.raises(ValueError, match="available sources: " + ", ".join(CRITIC_OBS_SOURCES)):
        ObsTermCfg("height_scan")


def test_group_sizes_follow_the_registry(go2, g1):
    for robot in (go2, g1):
        for mode in ("hybrid", "pure_rl"):
            terms = EnvCfg().terms_for("policy", mode)
            group = ObservationGroup("policy", terms, observations.source_dims(robot))
            assert group.size == group_size(terms, robot)
    # Go2 hybrid: 3 x (3 + 3 + 3 + 4 x 12 + 3 x 4) = 207, the shipped policy's input.
    assert group_size(EnvCfg().policy_terms, go2) == 207
    for robot in (go2, g1):  # the shipped policies' metadata loads, and its sizes are the registry's
        meta = PolicyMeta.from_json((POLICIES_DIR / f"{robot.config.name}_hybrid/policy_meta.json").read_text())
        assert group_size(meta.env_cfg().terms_for("policy", meta.mode), robot) == meta.obs_dim


def test_docstring_tables_are_the_registries():
    assert observations.observation_table() in observations.__doc__
    assert rewards.reward_table() in rewards.__doc__
    for name, t in OBS_TERMS.items():
        assert f"\n{name} " in observations.__doc__ and t.doc in observations.__doc__


def test_external_adapter_terms_are_registry_terms():
    # The adapter can only offer terms it can compute without a classical controller, of a size it
    # knows from the number of driven joints.
    for yaml_name, name in OBSERVATION_TERMS.items():
        t = OBS_TERMS[name]
        assert not t.needs_classical and (t.dim is NJ or isinstance(t.dim, int)), yaml_name
    assert OBSERVATION_TERMS["base_ang_vel"] == "ang_vel_body"
    assert OBSERVATION_TERMS["gait_phase_sin_cos"] == "gait_clock"
    # unitree_rl_gym's G1 layout: 3 + 3 + 3 + 12 + 12 + 12 + 2 = 47 inputs.
    sizes = [term_size(n, 12) for n in ("base_ang_vel", "projected_gravity", "command", "joint_pos_rel")]
    assert sizes == [3, 3, 3, 12] and term_size("gait_phase_sin_cos", 12) == 2


def test_every_reward_term_has_a_default_weight_and_a_known_value(go2):
    assert RewardCfg().weights == tuple((n, t.weight) for n, t in REWARD_TERMS.items() if t.in_defaults)
    assert all(isinstance(t.weight, float) and t.name == n and t.doc for n, t in REWARD_TERMS.items())
    nj = go2.nj
    state = ResidualEnvCore(go2, "pure_rl", EnvCfg(), None, np.random.default_rng(0))
    state.reset()
    s = replace(
        state.observe(),
        command=np.array([0.5, -0.1, 0.2]),
        v_base_body=np.array([0.1, 0.2, -0.3]),
        w_base_body=np.array([0.4, -0.5, 0.6]),
        gravity_body=np.array([0.6, 0.0, -0.8]),
        p_base_world=np.array([1.0, 2.0, 0.25]),
    )
    action, last = np.full(nj, 0.5), np.zeros(nj)
    last[0] = 1.5
    ctx = RewardContext(
        s, action, last, np.full(nj, 0.1), 7.0, np.array([1.0, 2.0, 3.0, 4.0]), np.array([True, False, True, False]),
        True, 0.3, 0.25, np.array([0.0, 0.1, 0.5]),
        qd_prev=s.qd_joints - 0.02 * np.arange(nj), policy_dt=0.02,
        feet_touchdown_air_time=np.array([0.0, 0.7, 0.2, 0.0]), feet_air_time_target=0.5,
        air_time_min_command=0.1, q_soft_min=s.q_joints - 0.1, q_soft_max=s.q_joints + 0.1, collision_count=2,
    )  # fmt: skip
    lo, hi = ctx.q_soft_min.copy(), ctx.q_soft_max.copy()
    lo[0], hi[1] = s.q_joints[0] + 0.3, s.q_joints[1] - 0.2  # joint 0 0.3 rad below, joint 1 0.2 rad above
    ctx = replace(ctx, q_soft_min=lo, q_soft_max=hi)
    raw = {
        "track_lin_vel": np.exp(-(0.4**2 + 0.3**2) / 0.25),
        "track_ang_vel": np.exp(-(0.4**2) / 0.25),
        "lin_vel_error": 0.4**2 + 0.3**2,
        "yaw_rate_error": 0.4**2,
        "lin_vel_oscillation": 0.1**2 + 0.1**2,
        "yaw_rate_oscillation": 0.1**2,
        "lin_vel_z": 0.09,
        "ang_vel_xy": 0.16 + 0.25,
        "orientation": 0.36,
        "base_height": 0.05**2,
        "torques": 7.0,
        "action_rate": 1.0 + (nj - 1) * 0.25,
        "residual": nj * 0.01,
        "foot_slip": 1.0 + 3.0,
        "termination": 1.0,
        "dof_acc": float(np.sum(np.arange(nj) ** 2)),  # (qd - qd_prev) / dt = 0, 1, ..., nj - 1 rad/s^2
        "dof_vel": float(s.qd_joints @ s.qd_joints),
        "feet_air_time": (0.7 - 0.5) + (0.2 - 0.5),  # two touchdowns, one long and one short step
        "dof_pos_limits": 0.3 + 0.2,
        "collision": 2.0,
    }
    assert set(raw) == set(REWARD_TERMS)
    cfg = RewardCfg(weights=tuple((n, -1.0 - i) for i, n in enumerate(REWARD_TERMS)))
    reward, terms = compute_reward(ctx, cfg, 0.02)
    expected = {n: w * raw[n] * 0.02 for n, w in cfg.weights}
    assert terms == pytest.approx(expected, rel=1e-12)
    assert reward == pytest.approx(sum(expected.values()), rel=1e-12)


def test_diverged_step_reward_is_the_termination_term():
    cfg = EnvCfg(rewards=RewardCfg().with_weights(termination=-50.0, lin_vel_error=-3.0))
    reward, terms = compute_reward_diverged(cfg)
    assert terms["termination"] == -50.0 * cfg.policy_dt and reward == terms["termination"]
    assert set(terms) == set(cfg.rewards.names) and all(v == 0.0 for n, v in terms.items() if n != "termination")
