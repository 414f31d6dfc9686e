"""The estimator-free ``pure_rl`` environment (``EnvCfg.estimator`` false, :mod:`rl_residual.sensor_state`).

Its policy reads the sensors directly, one reading per policy step: on ideal sensors the observations,
rewards and physics are those of the estimated-state path exactly (the same readings of the same
states); on the realistic ones a reading has the sensor rate's per-sample noise and delay; no estimator
is built or stepped; the observation layout (and so an existing policy's metadata) is unchanged.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from estimation import EstimatedStateSource
from rl_residual import CommandCfg, DomainRandCfg, EnvCfg, ObsTermCfg, PolicyMeta, ResidualEnvCore
from rl_residual.sensor_state import SensorStateSource, policy_rate_sensor_model
from robots.sensors import sensor_model

ROOT = Path(__file__).resolve().parents[1]
STAGE1 = ROOT / "examples" / "train" / "go2_pure_rl_stage1.json"
STAGE1B = ROOT / "examples" / "train" / "go2_pure_rl_stage1b.json"

NOMINAL = EnvCfg(domain_rand=DomainRandCfg.nominal(), commands=CommandCfg.fixed(0.3), init_base_vel=0.0)


def _rollout(go2, cfg: EnvCfg, steps: int, seed: int = 3):
    """(core, [StepResult]) of ``steps`` policy steps with seeded random actions in mode pure_rl."""
    core = ResidualEnvCore(go2, "pure_rl", cfg, None, np.random.default_rng(seed))
    first = core.reset()
    actions = np.random.default_rng(seed + 100).uniform(-0.5, 0.5, (steps, go2.nj))
    return core, first, [core.step(a) for a in actions]


def test_ideal_sensors_give_the_estimated_paths_observations_exactly(go2):
    # Ideal sensors: no noise, no delay, the physics rate. Both paths read the same sensor sample of the
    # same state at the end of each policy step, so the policy and critic observations, the rewards and
    # the physics are identical; only the estimator-free one skips the filter.
    cfg = replace(NOMINAL, sensors="ideal")
    with_est, first_a, runs_a = _rollout(go2, cfg, 30)
    without, first_b, runs_b = _rollout(go2, replace(cfg, estimator=False), 30)
    assert isinstance(with_est.state_source, EstimatedStateSource)
    assert isinstance(without.state_source, SensorStateSource)
    assert np.array_equal(first_a[0], first_b[0]) and np.array_equal(first_a[1], first_b[1])
    for a, b in zip(runs_a, runs_b, strict=True):
        assert np.array_equal(a.obs_policy, b.obs_policy)
        assert np.array_equal(a.obs_critic, b.obs_critic)
        assert a.reward == b.reward and a.terminated == b.terminated
    assert np.array_equal(with_est.data.qpos, without.data.qpos)
    # One sample per policy step (and one at the reset), not one per physics step.
    assert without.state_source.samples == 30 + 1
    # The state it builds has no base position or velocity: NaN, never a made-up number.
    measured = without.measured_state(without.observe())
    assert np.isnan(measured.v_base_body).all() and np.isnan(measured.p_base_world).all()
    assert np.isfinite(measured.w_base_body).all() and np.isfinite(measured.q_joints).all()


def test_realistic_reading_has_the_sensor_rates_delay_and_noise(go2):
    # Realistic Go2 sensors: 500 Hz, a 2 ms delay. The policy's reading is the sample of the physics step
    # one before the policy step's end, with the 500 Hz per-sample gyro noise (density * sqrt(500 Hz)).
    base = sensor_model("go2", "realistic", go2.dt)
    cfg = replace(NOMINAL, commands=CommandCfg.fixed(0.0), estimator=False)
    core = ResidualEnvCore(go2, "pure_rl", cfg, None, np.random.default_rng(7))
    core.reset()
    src = core.state_source
    assert src.delay_steps == round(base.delay_s / go2.dt) == 1
    gyro_err = []
    for _ in range(300):
        core.step(np.zeros(go2.nj))
        assert src.reading.t == pytest.approx(core.data.time - base.delay_s, abs=1e-9)
        # The truth of the sampled instant is not kept; standing still, the angular velocity is ~0 and
        # changes little in 2 ms: the reading minus the truth now is the sensor error.
        gyro_err.append(src.reading.gyro_body - core.observe().w_base_body)
    err = np.asarray(gyro_err)[100:]  # after the first 2 s, once the robot has settled from its reset
    white = err - err.mean(axis=0)  # the bias is constant over an episode (its walk: ~1e-6 rad/s here)
    expected = base.gyro_noise_density * math.sqrt(base.rate_hz)
    assert np.std(white) == pytest.approx(expected, rel=0.15)


def test_policy_rate_model_keeps_the_per_sample_statistics(go2):
    base = sensor_model("go2", "realistic", go2.dt)
    rated = policy_rate_sensor_model(base, go2.dt, 0.02)
    assert rated.rate_hz == pytest.approx(50.0)
    # White noise: the same std per sample.
    for name in ("gyro_noise_density", "acc_noise_density"):
        assert getattr(rated, name) * math.sqrt(rated.rate_hz) == pytest.approx(
            getattr(base, name) * math.sqrt(base.rate_hz)
        )
    # Bias random walks: one 20 ms increment has the std of ten 2 ms increments summed.
    for name in ("gyro_bias_random_walk", "acc_bias_random_walk"):
        assert getattr(rated, name) * math.sqrt(1 / rated.rate_hz) == pytest.approx(
            math.sqrt(10) * getattr(base, name) * math.sqrt(1 / base.rate_hz)
        )
    # Per-sample noises do not depend on the rate.
    for name in ("orientation_noise_rad", "joint_velocity_noise", "foot_force_noise_n", "delay_s"):
        assert getattr(rated, name) == getattr(base, name)


def test_estimator_false_is_refused_where_something_needs_the_estimate(go2):
    with pytest.raises(ValueError, match="estimator false is for state 'estimated'"):
        EnvCfg(state="truth", estimator=False)
    with pytest.raises(ValueError, match="lin_vel_estimated needs the state estimator"):
        EnvCfg(estimator=False, policy_terms=(*EnvCfg().policy_terms, ObsTermCfg("lin_vel_estimated")))
    with pytest.raises(ValueError, match="estimator must be true or false"):
        EnvCfg(estimator="no")
    from rl_residual.core import stand_factory

    with pytest.raises(ValueError, match="estimator false is for mode pure_rl"):
        ResidualEnvCore(go2, "hybrid", replace(NOMINAL, estimator=False), stand_factory, np.random.default_rng(0))


def test_vec_env_builds_and_steps_no_estimator(go2):
    import torch

    from rl_residual.vec_env import ResidualVecEnv

    cfg = replace(EnvCfg.from_dict(json.loads(STAGE1.read_text())), estimator=False)
    env = ResidualVecEnv(go2, 4, "pure_rl", cfg, 0, None, seed=2)
    try:
        block = env._local
        assert block.estimator is None  # no BatchedStateEstimator
        assert all(type(c.state_source) is SensorStateSource for c in block.cores)
        before = [c.state_source.samples for c in block.cores]
        for _ in range(5):
            obs, rew, _, _ = env.step(torch.zeros(4, go2.nj))
        assert torch.isfinite(obs["policy"]).all() and torch.isfinite(rew).all()
        # Five policy steps: five samples each (plus one per episode that ended and reset; none here).
        assert [c.state_source.samples - b for c, b in zip(block.cores, before, strict=True)] == [5] * 4
    finally:
        env.close()


def test_the_observation_layout_and_an_existing_policys_metadata_are_unchanged(go2):
    # A policy trained with the estimator (the session-8 stage 1 run) keeps its observation: its metadata,
    # written then, loads, and an estimator-free env has the same terms and size, so its checkpoints load.
    old_cfg = EnvCfg.from_dict(json.loads(STAGE1.read_text()))
    assert old_cfg.estimator  # configs without the key keep the filter
    old = ResidualEnvCore(go2, "pure_rl", old_cfg, None, np.random.default_rng(0))
    meta = PolicyMeta.from_json(PolicyMeta.from_env(go2, "pure_rl", old_cfg, old.policy_group.size).to_json())
    assert meta.obs_dim == 135  # 3-step history of ang vel, gravity, command, q, qd, last action
    new_cfg = replace(old_cfg, estimator=False)
    new = ResidualEnvCore(go2, "pure_rl", new_cfg, None, np.random.default_rng(0))
    assert new.policy_group.size == meta.obs_dim
    assert new_cfg.terms_for("policy", "pure_rl") == meta.policy_terms
    assert new.critic_group.size == old.critic_group.size
    # The metadata's env config (the harness's) keeps the estimator.
    assert meta.env_cfg().estimator


def test_stage1b_is_stage1_with_the_documented_changes():
    # docs/results/go2_pure_rl_training.md, "Stage 1b": exactly these keys differ from stage 1.
    s1, s1b = json.loads(STAGE1.read_text()), json.loads(STAGE1B.read_text())
    w1, w1b = dict(s1["rewards"].pop("weights")), dict(s1b["rewards"].pop("weights"))
    changed_weights = {k: (w1[k], w1b[k]) for k in w1 if w1[k] != w1b[k]}
    assert set(w1) == set(w1b)
    assert changed_weights == {"track_lin_vel": (1.0, 1.5), "track_ang_vel": (0.5, 0.75), "base_height": (0.0, -10.0)}
    r1, r1b = s1.pop("rewards"), s1b.pop("rewards")
    assert {k: r1b[k] for k in r1b if r1.get(k) != r1b[k]} == {"feet_air_time_target": 0.2, "base_height_target": 0.3}
    assert {k: s1b[k] for k in s1b if s1.get(k) != s1b[k]} == {
        "pure_rl_kp": 40.0,
        "pure_rl_kd": 1.0,
        "estimator": False,
    }
    ppo = json.loads((ROOT / "examples" / "train" / "go2_pure_rl_ppo.json").read_text())
    ppo_b = json.loads((ROOT / "examples" / "train" / "go2_pure_rl_ppo_stage1b.json").read_text())
    assert {k: ppo_b[k] for k in ppo_b if ppo.get(k) != ppo_b[k]} == {"num_steps_per_env": 48}
    cfg = EnvCfg.from_dict(json.loads(STAGE1B.read_text()))
    assert cfg.state == "estimated" and not cfg.estimator
    assert not any(t.source == "lin_vel_estimated" for t in cfg.terms_for("policy", "pure_rl"))
