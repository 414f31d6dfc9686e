"""Residual-RL environments: the rsl_rl VecEnv contract, determinism, equivalence with the harness."""

from __future__ import annotations

from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from rsl_rl.env import VecEnv

import rl_residual
from rl_residual import CommandCfg, DomainRandCfg, EnvCfg, ObsTermCfg, ResidualEnvCore, RewardCfg, stand_factory
from rl_residual.config import REWARD_TERMS
from rl_residual.core import EpisodeParams, observe_state, rl_classical_factory
from rl_residual.rewards import RewardContext, compute_reward
from rl_residual.vec_env import ResidualVecEnv, split_envs
from robots.sim import Perturbations, Simulator, constant_command

#: No randomisation, no initial-state noise, zero command: the harness's nominal run.
NOMINAL = EnvCfg(
    domain_rand=DomainRandCfg.nominal(), commands=CommandCfg.fixed(), init_joint_noise=0.0, init_base_vel=0.0
)


@pytest.fixture(scope="module")
def short_env(go2):
    # 0.2 s episodes: a time-out every 10 steps.
    env = ResidualVecEnv(go2, 3, "hybrid", EnvCfg(episode_length_s=0.2), num_workers=0, classical_factory=stand_factory)
    yield env
    env.close()


def test_vec_env_contract(short_env):
    env = short_env
    assert isinstance(env, VecEnv)
    assert env.num_actions == 12 and env.max_episode_length == 10
    obs = env.get_observations()
    assert set(obs.keys()) == {"policy", "critic"} and obs.batch_size == torch.Size([3])
    for group in ("policy", "critic"):
        assert obs[group].shape == (3, env.obs_dims[group]) and obs[group].dtype == torch.float32
    # History >= 3 on the policy terms, named access.
    assert all(t["history"] >= 3 for t in env.obs_layout["policy"])
    gen = torch.Generator().manual_seed(0)
    saw_timeout = False
    for k in range(12):
        actions = torch.rand(3, 12, generator=gen) * 2.0 - 1.0
        obs, rewards, dones, extras = env.step(actions)
        assert rewards.shape == (3,) and rewards.dtype == torch.float32
        assert dones.shape == (3,) and extras["time_outs"].shape == (3,) and extras["time_outs"].dtype == torch.bool
        for group in ("policy", "critic"):
            assert torch.isfinite(obs[group]).all()
        assert torch.isfinite(rewards).all()
        assert {f"/reward/{n}" for n in RewardCfg().names} <= set(extras["log"])
        if k == 9:
            # Step 10 of a 10-step episode: a time-out, auto-reset, the new episode's observation.
            assert extras["time_outs"].all() and (dones == 1).all()
            assert (env.episode_length_buf == 0).all()
            assert "/episode/length_s" in extras["log"]
            # The last action of a fresh episode is zero.
            assert (env.obs_term(obs, "policy", "last_action") == 0).all()
            saw_timeout = True
    assert saw_timeout
    assert (env.obs_term(obs, "policy", "last_action") == actions.clamp(-1, 1)).all()


def _rollout_rewards(robot, cfg: EnvCfg, actions: np.ndarray) -> tuple[list, list]:
    """The states (reset included) and the step results of a seeded rollout."""
    core = ResidualEnvCore(robot, "hybrid", cfg, stand_factory, np.random.default_rng(3))
    core.reset()
    states, results = [core.observe()], []
    for a in actions:
        results.append(core.step(a))
        states.append(core.observe())
    return states, results


def test_reward_equals_the_terms_recomputed_by_hand(go2):
    # Every term weighted, a moving command. Each term that the end-of-step state gives is recomputed
    # from it with its formula written out here (the oscillation window from the previous steps'
    # states). Torques and foot slip are read inside the substeps: each is the difference to a second
    # rollout with the same seed and that one weight at 0 (the dynamics do not depend on the weights).
    # The legged_gym terms (not in the defaults) are checked in tests/test_pure_rl_rewards.py.
    weights = {n: (t.weight or 0.7) for n, t in REWARD_TERMS.items() if t.in_defaults}
    rewards = RewardCfg(weights=tuple(weights.items()), tracking_sigma=0.2, oscillation_window_s=0.06)
    cfg = replace(NOMINAL, commands=CommandCfg.fixed(0.4, -0.1, 0.3), rewards=rewards, init_base_vel=0.2)
    actions = np.random.default_rng(4).uniform(-1.5, 1.5, (5, go2.nj))  # beyond the clip of 1
    states, results = _rollout_rewards(go2, cfg, actions)
    _, no_torques = _rollout_rewards(go2, replace(cfg, rewards=rewards.with_weights(torques=0.0)), actions)
    _, no_slip = _rollout_rewards(go2, replace(cfg, rewards=rewards.with_weights(foot_slip=0.0)), actions)
    dt, sigma, window = cfg.policy_dt, 0.2, 3
    planar = [np.array([s.v_base_body[0], s.v_base_body[1], s.w_base_body[2]]) for s in states]
    planar = [planar[0]] * (window - 1) + planar  # the window starts full of the initial state
    for k, (res, state) in enumerate(zip(results, states[1:], strict=True)):
        cmd, v, w, g = state.command, state.v_base_body, state.w_base_body, state.gravity_body
        a, a_prev = np.clip(actions[k], -1, 1), np.clip(actions[k - 1], -1, 1) if k else np.zeros(go2.nj)
        mean = np.mean(planar[k + 1 : k + 1 + window], axis=0)
        raw = {
            "track_lin_vel": np.exp(-((cmd[0] - v[0]) ** 2 + (cmd[1] - v[1]) ** 2) / sigma),
            "track_ang_vel": np.exp(-((cmd[2] - w[2]) ** 2) / sigma),
            "lin_vel_error": (cmd[0] - v[0]) ** 2 + (cmd[1] - v[1]) ** 2,
            "yaw_rate_error": (cmd[2] - w[2]) ** 2,
            "lin_vel_oscillation": (v[0] - mean[0]) ** 2 + (v[1] - mean[1]) ** 2,
            "yaw_rate_oscillation": (w[2] - mean[2]) ** 2,
            "lin_vel_z": v[2] ** 2,
            "ang_vel_xy": w[0] ** 2 + w[1] ** 2,
            "orientation": g[0] ** 2 + g[1] ** 2,
            "base_height": (state.p_base_world[2] - go2.q_nominal[2]) ** 2,
            "action_rate": np.sum((a - a_prev) ** 2),
            "residual": np.sum((cfg.action_scale * a) ** 2),
            "termination": 0.0,
        }
        expected = {n: weights[n] * raw[n] * dt for n in raw}
        for n, value in expected.items():
            assert res.terms[n] == pytest.approx(value, rel=1e-9, abs=1e-15), (k, n)
        torques, slip = res.reward - no_torques[k].reward, res.reward - no_slip[k].reward
        assert res.reward == pytest.approx(sum(expected.values()) + torques + slip, rel=0, abs=1e-12)
        # Both are penalties here (the legs hold the robot up; the randomised residual makes the feet slip).
        assert torques < 0.0 and slip < 0.0 and not res.terminated and state.point_contact.any()
    assert np.ptp(np.array(planar)[:, 2]) > 0.05  # the oscillation terms saw the yaw rate change


def test_quadratic_tracking_and_oscillation_terms_have_known_values(go2):
    # Base velocity (0.1, 0.2, .) and yaw rate 0.3 against a command (0.5, -0.1, 0.0), dt 0.02; the
    # trailing one-cycle mean of (vx, vy, wz) is (0.0, 0.2, 0.1).
    core = ResidualEnvCore(go2, "hybrid", NOMINAL, stand_factory, np.random.default_rng(0))
    core.reset()
    state = replace(
        core.observe(),
        command=np.array([0.5, -0.1, 0.0]),
        v_base_body=np.array([0.1, 0.2, 0.0]),
        w_base_body=np.array([0.0, 0.0, 0.3]),
    )
    nj = go2.nj
    zeros = np.zeros(nj)
    ctx = RewardContext(
        state, zeros, zeros, zeros, 0.0, np.zeros(4), np.zeros(4, bool), False, 0.3, 0.05, np.array([0.0, 0.2, 0.1])
    )
    cfg = RewardCfg(
        weights=(
            ("lin_vel_error", -2.0),
            ("yaw_rate_error", -3.0),
            ("track_ang_vel", 1.0),
            ("lin_vel_oscillation", -4.0),
            ("yaw_rate_oscillation", -5.0),
        )
    )
    reward, terms = compute_reward(ctx, cfg, 0.02)
    assert terms["lin_vel_error"] == pytest.approx(-2.0 * (0.4**2 + 0.3**2) * 0.02)
    assert terms["yaw_rate_error"] == pytest.approx(-3.0 * 0.3**2 * 0.02)
    assert terms["track_ang_vel"] == pytest.approx(np.exp(-(0.3**2) / 0.05) * 0.02)
    assert terms["lin_vel_oscillation"] == pytest.approx(-4.0 * 0.1**2 * 0.02)
    assert terms["yaw_rate_oscillation"] == pytest.approx(-5.0 * 0.2**2 * 0.02)
    assert reward == pytest.approx(sum(terms.values()))


def test_same_seed_same_rollout_any_worker_count(go2):
    def rollout(num_workers: int, seed: int) -> list[torch.Tensor]:
        env = ResidualVecEnv(go2, 3, "hybrid", num_workers=num_workers, classical_factory=stand_factory, seed=seed)
        gen = torch.Generator().manual_seed(1)
        out = [env.get_observations()["critic"].clone()]
        for _ in range(5):
            obs, rew, _, _ = env.step(torch.rand(3, 12, generator=gen) - 0.5)
            out += [obs["policy"].clone(), obs["critic"].clone(), rew.clone()]
        env.close()
        return out

    a, b, c = rollout(0, 7), rollout(2, 7), rollout(0, 8)
    assert all(torch.equal(x, y) for x, y in zip(a, b))
    assert not torch.equal(a[0], c[0])


def test_zero_residual_is_the_classical_controller(go2):
    # With full randomisation (noise, pushes, latency): hybrid + zero action == classical mode.
    cfg = EnvCfg(domain_rand=replace(DomainRandCfg(), push_interval_s=(0.05, 0.1)))
    hybrid = ResidualVecEnv(go2, 2, "hybrid", cfg, classical_factory=stand_factory, seed=3)
    classical = ResidualVecEnv(go2, 2, "classical", cfg, classical_factory=stand_factory, seed=3)
    for _ in range(15):
        oh, _, _, _ = hybrid.step(torch.zeros(2, 12))
        oc, _, _, _ = classical.step(torch.rand(2, 12))  # ignored
        for name in ("joint_pos_rel", "joint_vel", "lin_vel_body", "contact_forces", "push_force"):
            assert torch.equal(hybrid.obs_term(oh, "critic", name), classical.obs_term(oc, "critic", name)), name
    assert hybrid.obs_term(oh, "critic", "push_force").abs().sum() > 0  # the pushes did happen


def test_core_reproduces_the_harness(go2):
    # Classical mode without randomisation steps exactly like robots.sim.Simulator.
    core = ResidualEnvCore(go2, "classical", replace(NOMINAL, state="truth"), stand_factory, np.random.default_rng(0))
    core.reset()
    sim = Simulator(go2, stand_factory(go2), command=constant_command())
    assert_states_equal(observe_state(go2, core.model, core.data, np.zeros(3)), sim.observe())
    log = sim.run(0.5)
    for k in range(24):
        core.step(np.zeros(12))
        i = core.decimation * (k + 1)
        np.testing.assert_allclose(core.data.qpos[go2.mj_qpos_idx], log.q_joints[i], atol=1e-12)
        np.testing.assert_allclose(core.data.qpos[:3], log.p_base_world[i], atol=1e-12)


def test_core_reproduces_the_harness_on_the_estimated_state(go2):
    # Ideal sensors draw no noise: the env's sensors + estimator and the harness's give the same run.
    from estimation import EstimatedStateSource
    from robots.sensors import sensor_model

    cfg = replace(NOMINAL, state="estimated", sensors="ideal")
    core = ResidualEnvCore(go2, "classical", cfg, rl_classical_factory, np.random.default_rng(0))
    core.reset()
    source = EstimatedStateSource(go2, sensor_model("go2", "ideal", go2.dt), np.random.default_rng(1))
    sim = Simulator(go2, rl_classical_factory(go2), command=constant_command(), state_source=source)
    log = sim.run(0.5)
    for k in range(24):
        core.step(np.zeros(12))
        i = core.decimation * (k + 1)
        np.testing.assert_allclose(core.data.qpos[go2.mj_qpos_idx], log.q_joints[i], atol=1e-12)
        np.testing.assert_allclose(core.data.qpos[:3], log.p_base_world[i], atol=1e-12)


def test_policy_reads_the_sensors_and_the_estimator_critic_the_truth(go2):
    # Realistic sensors, a trot command: the policy's velocity, angular velocity and joints are the
    # estimator's / IMU's / encoders' (not the truth), the critic's velocity is the truth.
    terms = (*EnvCfg().policy_terms, ObsTermCfg("lin_vel_estimated"))
    cfg = replace(NOMINAL, commands=CommandCfg.fixed(0.5), policy_terms=terms)
    assert cfg.state == "estimated"  # the default
    runs = []
    for _ in range(2):
        core = ResidualEnvCore(go2, "hybrid", cfg, stand_factory, np.random.default_rng(4))
        core.reset()
        obs = [core.step(np.zeros(12)) for _ in range(15)][-1]
        runs.append(obs)
        truth = core.observe()
        est = core.measured_state(truth)
        pg, cg = core.policy_group, core.critic_group
        newest = {n: obs.obs_policy[pg.slice_of(n)][: pg.slots[n].dim] for n in pg.slots}
        np.testing.assert_allclose(newest["lin_vel_estimated"], est.v_base_body, atol=1e-6)
        np.testing.assert_allclose(newest["ang_vel_body"] / 0.25, est.w_base_body, atol=1e-5)
        np.testing.assert_allclose(newest["joint_pos_rel"], est.q_joints - go2.q_joints_nominal, atol=1e-6)
        assert np.array_equal(est.w_base_body, core.state_source.estimator._last.gyro_body)
        # The sensors are not the truth: gyro noise and bias, encoder quantisation, the filter's error.
        assert np.abs(est.w_base_body - truth.w_base_body).max() > 1e-4
        assert 1e-4 < np.linalg.norm(est.v_base_body - truth.v_base_body) < 0.2
        np.testing.assert_allclose(obs.obs_critic[cg.slice_of("lin_vel_body")] / 2.0, truth.v_base_body, atol=1e-6)
    # Same seed, same observations (the sensor noise comes from the environment's generator).
    assert np.array_equal(runs[0].obs_policy, runs[1].obs_policy)
    assert np.array_equal(runs[0].obs_critic, runs[1].obs_critic)
    with pytest.raises(ValueError, match="lin_vel_estimated needs state 'estimated'"):
        replace(cfg, state="truth")


def assert_states_equal(a, b) -> None:
    for name in (
        "p_base_world",
        "quat_base_wxyz",
        "v_base_body",
        "w_base_body",
        "gravity_body",
        "q_joints",
        "qd_joints",
        "foot_contact",
        "point_contact",
        "f_contact_world",
    ):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=1e-12, err_msg=name)


def test_domain_randomisation_in_ranges(go2):
    dr = DomainRandCfg()
    base = go2.mj_base_body
    mass0, ipos0 = go2.mj_model.body_mass[base], go2.mj_model.body_ipos[base].copy()
    core = ResidualEnvCore(go2, "hybrid", EnvCfg(domain_rand=dr), stand_factory, np.random.default_rng(5))
    seen_push = False
    for _ in range(20):
        _, obs_c = core.reset()
        p = core.params.perturbations
        friction = p.friction_scale * go2.config.friction
        assert dr.friction[0] <= friction <= dr.friction[1]
        assert dr.payload_kg[0] <= p.payload_kg <= dr.payload_kg[1]
        assert 0 <= core.plant.latency_steps * go2.dt <= dr.latency_s[1] + 1e-9
        for lo_hi, v in ((dr.motor_strength, p.motor_strength), (dr.kp_scale, p.kp_scale), (dr.kd_scale, p.kd_scale)):
            assert lo_hi[0] <= v <= lo_hi[1]
        assert core.model.body_mass[base] == pytest.approx(mass0 + p.payload_kg)
        # The payload sits in the box around the nominal CoM: the new CoM is in it too.
        assert np.all(np.abs(np.asarray(p.payload_com_body) - ipos0) <= np.asarray(dr.payload_com_m) + 1e-12)
        assert np.all(np.abs(core.model.body_ipos[base] - ipos0) <= np.asarray(dr.payload_com_m) + 1e-12)
        np.testing.assert_allclose(core.model.geom_friction[go2.mj_floor_geom, 0], friction)
        assert obs_c[core.critic_group.slice_of("friction")] == pytest.approx(friction, rel=1e-6)
        seen_push |= bool(p.pushes)
        for push in p.pushes:
            # On the physics-step grid: [(k0 - 1/2) dt, (k0 + n - 1/2) dt) holds the steps k0 .. k0 + n - 1.
            k0, n = push.start_s / go2.dt + 0.5, push.duration_s / go2.dt
            assert k0 == pytest.approx(round(k0), abs=1e-6) and n == pytest.approx(round(n), abs=1e-6) and n >= 1
            lo, hi = dr.push_duration_s
            assert lo - go2.dt / 2 <= push.duration_s <= hi + go2.dt / 2
            assert push.force[2] == 0.0
            total_mass = go2.mass + p.payload_kg
            assert np.hypot(*push.force[:2]) <= total_mass * dr.push_delta_v[1] / lo + 1e-9
        assert -0.5 <= core.params.command[0] <= 1.0
    assert seen_push
    # The robot's own model is untouched.
    assert go2.mj_model.body_mass[base] == mass0
    np.testing.assert_array_equal(go2.mj_model.body_ipos[base], ipos0)


def test_observation_history_and_pure_rl_terms(go2):
    core = ResidualEnvCore(go2, "pure_rl", NOMINAL, None, np.random.default_rng(0))
    core.reset()
    assert "classical_q_des_rel" not in core.policy_group.slots and core.controller is None
    first = core.step(np.full(12, 0.5)).obs_policy
    second = core.step(np.zeros(12)).obs_policy
    s = core.policy_group.slots["joint_pos_rel"]
    # Block 1 of the newer observation is block 0 of the older one.
    np.testing.assert_array_equal(second[s.start + s.dim : s.start + 2 * s.dim], first[s.start : s.start + s.dim])


class FlakyController:
    """A classical controller that raises on its 7th call."""

    name = "flaky"
    control_dt = 0.02

    def __init__(self, robot):
        self.inner, self.calls = stand_factory(robot), 0

    def reset(self, state):
        self.inner.reset(state)

    def compute(self, state, t):
        self.calls += 1
        if self.calls == 7:
            raise RuntimeError("QP exploded")
        return self.inner.compute(state, t)

    def info(self):
        return {}


def test_classical_controller_failure_truncates_the_episode(go2):
    core = ResidualEnvCore(go2, "hybrid", NOMINAL, FlakyController, np.random.default_rng(0))
    core.reset()
    with pytest.warns(UserWarning, match="QP exploded"):
        results = [core.step(np.zeros(12)) for _ in range(6)]
    assert [r.truncated for r in results] == [False] * 5 + [True]
    assert not any(r.terminated for r in results) and core.controller_errors == 1


def test_nonfinite_state_skips_the_classical_controller(go2):
    # As the harness: a state with a NaN (here the command) never reaches the classical controller;
    # the damped stand holds, the skip is counted, and the episode ends as a time-out.
    class Counting(FlakyController):
        def compute(self, state, t):
            self.calls += 1
            return self.inner.compute(state, t)

    controller = None

    def factory(robot):
        nonlocal controller
        controller = Counting(robot)
        return controller

    core = ResidualEnvCore(go2, "hybrid", NOMINAL, factory, np.random.default_rng(0))
    with pytest.warns(UserWarning, match="non-finite state"):
        core.reset(EpisodeParams(np.array([np.nan, 0.0, 0.0]), Perturbations()))
        result = core.step(np.zeros(12))
    assert controller.calls == 0 and core.nonfinite_states == 2 and core.controller_errors == 0
    assert result.truncated and not result.terminated and result.info["nonfinite_states"] == 2
    np.testing.assert_array_equal(core.plant.applied_command.q_des, go2.q_joints_nominal)
    np.testing.assert_array_equal(core.plant.applied_command.tau_ff, 0.0)


def test_config_errors_list_valid_names():
    with pytest.raises(ValueError, match="available modes"):
        ResidualEnvCore(None, "residual", EnvCfg(), None, np.random.default_rng())
    with pytest.raises(ValueError, match="available sources"):
        ObsTermCfg("joint_torque")
    with pytest.raises(ValueError, match="available terms"):
        RewardCfg().with_weights(feet_stumble=1.0)
    with pytest.raises(ValueError, match="critic only"):
        EnvCfg(policy_terms=(ObsTermCfg("friction"),))
    assert split_envs(5, 2) == (3, 2) and split_envs(3, 0) == (3,)


def test_gym_env_passes_check_env():
    assert "hwbc/Go2Hybrid-v0" in gym.registry and rl_residual.GYM_IDS["hwbc/Go2Hybrid-v0"] == ("go2", "hybrid")
    env = gym.make("hwbc/Go2Hybrid-v0", classical_factory=stand_factory)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs) and env.action_space.shape == (12,)
    obs, reward, _, _, info = env.step(env.action_space.sample())
    assert reward == pytest.approx(sum(info["reward_terms"].values()), abs=1e-12)
    assert obs.shape == env.observation_space.shape
    env.close()


def test_throughput_benchmark_runs():
    from benchmarks.env_throughput import bench_env

    r = bench_env("go2", "hybrid", 2, 0, steps=3, max_seconds=1.0, factory=stand_factory)
    assert r["steps_per_s"] > 0 and r["timed_steps"] >= 3 and r["physics_us"] > 0 and r["classical_us"] > 0


def test_envs_per_worker_option(go2):
    env = ResidualVecEnv(go2, None, "pure_rl", num_workers=2, envs_per_worker=2)
    assert env.num_envs == 4 and env.envs_per_worker == (2, 2)
    obs, *_ = env.step(torch.zeros(4, 12))
    assert obs["policy"].shape[0] == 4
    env.close()
    with pytest.raises(ValueError, match="contradicts"):
        ResidualVecEnv(go2, 5, "pure_rl", num_workers=2, envs_per_worker=2)


def test_residual_kp_sets_the_residual_authority():
    # At q = q_des, qd = qd_des the actuator law gives tau_ff + kp * residual; with residual_kp the
    # residual's torque is residual_kp * residual whatever the classical kp (stance 5, swing 30 Nm/rad).
    from rl_residual.core import compose_command
    from robots import JointCommand, apply_actuator_law

    rng = np.random.default_rng(0)
    nj = 12
    classical = JointCommand(
        rng.normal(size=nj), rng.normal(size=nj), rng.normal(size=nj), np.full(nj, 5.0), np.ones(nj)
    )
    action = rng.uniform(-1.5, 1.5, nj)
    args = (classical, action, 0.25, np.zeros(nj), np.zeros(nj), np.zeros(nj), 100.0)
    for kp_res, expected_gain in ((None, 5.0), (20.0, 20.0), (0.0, 0.0)):
        cmd, residual = compose_command("hybrid", *args, residual_kp=kp_res)
        np.testing.assert_allclose(residual, 0.25 * np.clip(action, -1.0, 1.0))
        np.testing.assert_allclose(cmd.q_des, classical.q_des + residual)
        tau = apply_actuator_law(cmd, classical.q_des, classical.qd_des, np.full(nj, 1e3), 1.0)
        np.testing.assert_allclose(tau, classical.tau_ff + expected_gain * residual, atol=1e-12)
    with pytest.raises(ValueError, match="residual_kp"):
        EnvCfg(residual_kp=-1.0)


def test_classical_bases_by_name(go2):
    from rl_residual.core import CLASSICAL_BASES, classical_base, factory_name

    for name, factory in CLASSICAL_BASES.items():
        assert factory_name(factory) == name  # the name stored in policy metadata resolves back
    assert (
        classical_base("full_rate_classical_factory")(go2).control_dt
        < classical_base("rl_classical_factory")(go2).control_dt
    )
    with pytest.raises(ValueError, match="available"):
        classical_base("mpc_only")


def test_tuned_base_is_the_classical_tuned_row(go2):
    """``hwbc train --base classical_tuned``: the residual sits on the comparison's ``classical_tuned``
    controller (the Go2's default), so a zero residual is that row. The G1's keeps the residual bases'
    box pyramids and no start shift."""
    from rl_residual.core import classical_base, full_rate_tuned_classical_factory
    from robots import load_robot
    from wbc.search_space import classical_config

    base = classical_base("full_rate_tuned_classical_factory")(go2)
    assert base.config == classical_config(go2, "tuned") != classical_config(go2, "untuned")
    assert base.config.speed_schedule  # the tuned file's speed schedule comes with it
    g1_robot = load_robot("g1")
    g1, tuned, untuned = (
        full_rate_tuned_classical_factory(g1_robot).config,
        classical_config(g1_robot, "tuned"),
        classical_config(g1_robot, "untuned"),
    )
    assert not g1.start_shift.enabled and g1.mpc.pyramid == g1.wbc.pyramid == "box"
    assert not g1.slip_friction.enabled
    # The tuned MPC weights (the G1 search tunes no WBC gain), not the profile's.
    assert g1.mpc.state_weights == tuned.mpc.state_weights
    assert g1.mpc.state_weights != untuned.mpc.state_weights


def test_residual_joints_mask_the_action(go2):
    # Actions on joints outside residual_joints have no effect: same rollout as with them zeroed.
    cfg = replace(NOMINAL, residual_joints=r"calf")
    calf = np.array(["calf" in j for j in go2.joint_names])
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.0, 1.0, (10, 12))
    runs = []
    for acts in (actions, actions * calf):
        core = ResidualEnvCore(go2, "hybrid", cfg, stand_factory, np.random.default_rng(0))
        core.reset()
        for a in acts:
            core.step(a)
        runs.append((core.data.qpos.copy(), core.action.copy()))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], actions[-1] * calf)  # last_action holds the applied one
    with pytest.raises(ValueError, match="matches none"):
        ResidualEnvCore(
            go2, "hybrid", replace(NOMINAL, residual_joints="wrist"), stand_factory, np.random.default_rng()
        )
    with pytest.raises(ValueError, match="regular expression"):
        EnvCfg(residual_joints="(hip")
    with pytest.raises(ValueError, match="one regular expression over joint names"):
        EnvCfg(residual_joints=["FL_calf_joint", "FR_calf_joint"])  # a list, as a JSON file might give


def test_env_cfg_json_round_trip(tmp_path):
    import json

    for name in ("go2", "g1"):
        cfg = EnvCfg.for_robot(name)
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps(cfg.to_dict()))
        assert EnvCfg.from_dict(json.loads(path.read_text())) == cfg
    sharp = EnvCfg.from_dict({"rewards": {"tracking_sigma": 0.05}, "residual_kp": 10.0})
    assert sharp.rewards.tracking_sigma == 0.05 and sharp.residual_kp == 10.0 and sharp.commands == CommandCfg()
    with pytest.raises(ValueError, match="unknown RewardCfg keys"):
        EnvCfg.from_dict({"rewards": {"sigma": 1.0}})
    with pytest.raises(ValueError, match="unknown EnvCfg keys"):
        EnvCfg.from_dict({"action_scaling": 1.0})


def test_train_cfg_json_round_trip_and_overrides():
    import json

    from rl_residual import TrainCfg

    g1 = TrainCfg.for_robot("g1")
    assert TrainCfg.from_dict(json.loads(json.dumps(g1.to_dict()))) == g1
    tuned = TrainCfg.from_dict({"entropy_coef": 0.0, "desired_kl": 0.005}, base=g1)
    assert (tuned.entropy_coef, tuned.desired_kl, tuned.init_std) == (0.0, 0.005, g1.init_std)
    assert tuned.to_rsl_rl("hybrid")["algorithm"]["entropy_coef"] == 0.0
    with pytest.raises(ValueError, match="unknown TrainCfg keys"):
        TrainCfg.from_dict({"entropy": 0.0})
    with pytest.raises(ValueError, match="schedule"):
        TrainCfg.from_dict({"schedule": "cosine"})
    with pytest.raises(ValueError, match="JSON object"):
        TrainCfg.from_dict([0.0])
