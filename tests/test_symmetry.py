"""Left-right mirror symmetry: of the robot models (kinematics, dynamics) and of the RL observations."""

from __future__ import annotations

import copy
import json
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest
import torch

from rl_residual import CommandCfg, DomainRandCfg, EnvCfg, ObsTermCfg, ResidualEnvCore, TrainCfg
from rl_residual.config import CRITIC_OBS_SOURCES
from rl_residual.core import full_rate_classical_factory
from rl_residual.observations import (
    OBS_TERMS,
    GaitFeatures,
    ObsContext,
    ObservationGroup,
    PrivilegedInfo,
    compute_sources,
    source_dims,
)
from rl_residual.symmetry import SOURCE_MIRROR, group_mirror, mirror_augmentation
from rl_residual.training import make_runner
from rl_residual.vec_env import ResidualVecEnv
from robots.sim import contact_point_of_geom, observe_state
from robots.symmetry import POLAR_SIGN, PSEUDO_SIGN, sagittal_mirror, twin_name

ROOT = Path(__file__).resolve().parents[1]


def _random_state(robot, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    q = robot.q_nominal.copy()
    q[:3] += rng.normal(scale=0.2, size=3)
    quat = rng.normal(size=4)
    q[3:7] = quat / np.linalg.norm(quat)
    q[7:] += rng.normal(scale=0.3, size=robot.nj)
    return q, rng.normal(size=robot.nv)


def test_twin_names():
    assert twin_name("FL_hip_joint") == "FR_hip_joint" and twin_name("RR_calf_joint") == "RL_calf_joint"
    assert twin_name("left_knee_joint") == "right_knee_joint" and twin_name("waist_yaw_joint") == "waist_yaw_joint"


def test_joint_signs_follow_the_axes(go2, g1):
    m = sagittal_mirror(go2)
    signs = dict(zip(go2.joint_names, m.joint_sign, strict=True))
    # Hip abduction (roll) flips; thigh and calf (pitch) keep their sign.
    assert signs["FL_hip_joint"] == -1 and signs["FL_thigh_joint"] == 1 and signs["RR_calf_joint"] == 1
    m = sagittal_mirror(g1)
    signs = dict(zip(g1.joint_names, m.joint_sign, strict=True))
    assert signs["waist_yaw_joint"] == -1 and signs["waist_roll_joint"] == -1 and signs["waist_pitch_joint"] == 1
    assert signs["left_hip_pitch_joint"] == 1 and signs["left_knee_joint"] == 1


def test_mirrored_configuration_mirrors_the_contact_points(robot):
    m = sagittal_mirror(robot)
    q, _ = _random_state(robot, 0)
    p = robot.contact_positions(q)
    p_mirror = robot.contact_positions(m.configuration(q))
    np.testing.assert_allclose(p_mirror, POLAR_SIGN * p[m.contact_perm], atol=1e-9)
    # Not trivially true: the reflection without the left-right swap is another configuration.
    assert np.abs(p_mirror - POLAR_SIGN * p).max() > 0.05
    np.testing.assert_allclose(m.configuration(m.configuration(q)), q, atol=1e-12)


def test_mirrored_state_mirrors_foot_velocities_and_dynamics(robot):
    # Pinocchio: foot velocities are polar vectors, joint torques of the bias forces mirror as joints,
    # the base wrench as (force, torque) = (polar, pseudo).
    m = sagittal_mirror(robot)
    q, v = _random_state(robot, 1)
    qm, vm = m.configuration(q), m.velocity(v)
    model, data = robot.model, robot.model.createData()

    def foot_velocities(q_, v_):
        pin.forwardKinematics(model, data, q_, v_)
        pin.updateFramePlacements(model, data)
        return np.array(
            [pin.getFrameVelocity(model, data, f, pin.LOCAL_WORLD_ALIGNED).linear for f in robot.contact_frame_ids]
        )

    np.testing.assert_allclose(foot_velocities(qm, vm), POLAR_SIGN * foot_velocities(q, v)[m.contact_perm], atol=1e-9)
    nle = pin.rnea(model, data, q, v, np.zeros(robot.nv)).copy()
    nle_m = pin.rnea(model, data, qm, vm, np.zeros(robot.nv)).copy()
    expected = np.concatenate([POLAR_SIGN * nle[:3], PSEUDO_SIGN * nle[3:6], m.joints(nle[6:])])
    # The URDF inertias are mirrored to ~0.1 % (G1); the joint and base parts agree to 1 % of their scale.
    np.testing.assert_allclose(nle_m, expected, atol=1e-2 * np.abs(nle).max())


def test_asymmetric_nominal_pose_is_a_clear_error(go2):
    bent = copy.copy(go2)
    bent.q_nominal = go2.q_nominal.copy()
    bent.q_nominal[7] += 0.2  # FL hip only
    with pytest.raises(ValueError, match=r"nominal pose is not mirror-symmetric.*FL_hip_joint"):
        sagittal_mirror(bent)


def test_every_observation_source_has_a_mirror_rule():
    assert set(CRITIC_OBS_SOURCES) <= set(SOURCE_MIRROR) == {n for n, t in OBS_TERMS.items() if t.mirror is not None}


def test_observations_of_a_mirrored_mujoco_state_are_the_mirrored_observations(go2):
    # A walking, turning state with feet in contact; mirror it in MuJoCo (qpos, qvel), re-run
    # mj_forward (contact forces from the solver), observe both: every source's mirror rule must map
    # the one's observation onto the other's, contact forces included.
    m = sagittal_mirror(go2)
    cfg = EnvCfg(
        domain_rand=DomainRandCfg.nominal(),
        commands=CommandCfg.fixed(0.3, 0.1, 0.3),
        init_joint_noise=0.0,
        init_base_vel=0.0,
    )
    core = ResidualEnvCore(go2, "hybrid", cfg, full_rate_classical_factory, np.random.default_rng(0))
    core.reset()
    for _ in range(60):
        core.step(np.zeros(go2.nj))
    q, v = go2.mj_to_pin(core.data.qpos, core.data.qvel)
    geom_to_point = contact_point_of_geom(go2)

    def observe(q_: np.ndarray, v_: np.ndarray, command: np.ndarray):
        d = mujoco.MjData(core.model)
        d.qpos[:], d.qvel[:] = go2.pin_to_mj(q_, v_)
        mujoco.mj_forward(core.model, d)
        return observe_state(go2, core.model, d, command, geom_to_point)

    command = np.array([0.3, 0.1, 0.3])
    state, state_m = observe(q, v, command), observe(m.configuration(q), m.velocity(v), command * [1, -1, -1])
    assert state.point_contact.any() and not np.array_equal(state.point_contact, state_m.point_contact)
    rng = np.random.default_rng(1)
    action, dq = rng.normal(size=go2.nj), rng.normal(size=go2.nj)
    phase = rng.uniform(-1, 1, size=(3, 4))
    privileged = PrivilegedInfo(0.7, 1.5, np.array([0.02, 0.03, 0.01]), np.array([10.0, 5.0, 0.0]), np.ones(3))
    privileged_m = PrivilegedInfo(0.7, 1.5, np.array([0.02, -0.03, 0.01]), np.array([10.0, -5.0, 0.0]), np.ones(3))
    q_nom = go2.q_joints_nominal
    ctx = ObsContext(state, q_nom, q_nom + dq, GaitFeatures(*phase), action, privileged, go2.mass)
    ctx_m = ObsContext(
        state_m, q_nom, q_nom + m.joints(dq), GaitFeatures(*m.feet(phase)), m.joints(action), privileged_m, go2.mass
    )
    terms = tuple(ObsTermCfg(source, history=2) for source in CRITIC_OBS_SOURCES)
    group = ObservationGroup("all", terms, source_dims(go2))
    obs = group.reset(compute_sources(ctx, group.sources))
    obs_m = group.reset(compute_sources(ctx_m, group.sources))
    mirror = group_mirror(group.layout(), m, terms)
    assert mirror.exact
    np.testing.assert_allclose(mirror(obs), obs_m, atol=1e-5)
    assert np.abs(obs - obs_m).max() > 0.1  # the two states do differ


def test_mirror_twins_with_different_scales_make_a_group_inexact(go2):
    scale = np.ones(go2.nj)
    scale[0] = 2.0  # FL hip only
    terms = (ObsTermCfg("joint_pos_rel", scale=tuple(scale)), ObsTermCfg("joint_vel"))
    group = ObservationGroup("policy", terms, source_dims(go2))
    mirror = group_mirror(group.layout(), sagittal_mirror(go2), terms)
    assert not mirror.exact and mirror.unmirrored == ("joint_pos_rel",)


@pytest.fixture(scope="module")
def shipped_cfg() -> EnvCfg:
    return EnvCfg.from_dict(json.loads((ROOT / "hwbc/policies/go2_hybrid/env_cfg.json").read_text()))


def test_observation_mirror_is_an_involution(go2, shipped_cfg):
    env = ResidualVecEnv(go2, 2, "hybrid", shipped_cfg, num_workers=0, classical_factory=full_rate_classical_factory)
    try:
        for _ in range(5):
            obs, *_ = env.step(torch.randn(2, 12))
        assert env.mirror.groups["policy"].exact and env.mirror.groups["critic"].exact
        aug, act = mirror_augmentation(env, obs, torch.randn(2, 12))
        assert aug.batch_size == torch.Size([4]) and act.shape == (4, 12)
        assert torch.equal(aug[:2]["policy"], obs["policy"])
        twice, _ = mirror_augmentation(env, aug[2:])
        torch.testing.assert_close(twice[2:]["policy"], obs["policy"])
        torch.testing.assert_close(twice[2:]["critic"], obs["critic"])
        # The command term: vy and the yaw rate flip.
        cmd, cmd_m = env.obs_term(obs, "policy", "command"), env.obs_term(aug[2:], "policy", "command")
        torch.testing.assert_close(cmd_m, cmd * torch.tensor([1.0, -1.0, -1.0]))
    finally:
        env.close()


def test_classical_trot_is_mirror_symmetric_half_a_cycle_later(go2):
    # Walking straight, the classical trot half a gait period (0.25 s) later is the mirror image of
    # now: a check of the observation maps against the physics (a wrong sign or swap breaks it).
    cfg = EnvCfg(
        state="truth",  # the sensors' biases and noise are not mirror-symmetric
        policy_dt=0.01,
        domain_rand=DomainRandCfg.nominal(),
        commands=CommandCfg.fixed(vx=0.4),
        init_joint_noise=0.0,
        init_base_vel=0.0,
        policy_terms=tuple(
            ObsTermCfg(s)
            for s in (
                "ang_vel_body",
                "projected_gravity",
                "joint_pos_rel",
                "joint_vel",
                "classical_q_des_rel",
                "gait_phase_sin",
                "contact_plan",
            )
        ),
    )
    env = ResidualVecEnv(go2, 1, "hybrid", cfg, num_workers=0, classical_factory=full_rate_classical_factory)
    try:
        obs = []
        for _ in range(350):
            o, *_ = env.step(torch.zeros(1, 12))
            obs.append(o[0:1])
        obs = torch.cat(obs)[-100:]  # the last second: steady walking
        now, later = obs[:-25], obs[25:]
        mirrored, _ = mirror_augmentation(env, now)
        mirrored = mirrored[len(now) :]
        for term in (
            "joint_pos_rel",
            "joint_vel",
            "classical_q_des_rel",
            "gait_phase_sin",
            "contact_plan",
            "ang_vel_body",
        ):
            a, b = env.obs_term(later, "policy", term), env.obs_term(mirrored, "policy", term)
            unmirrored = env.obs_term(now, "policy", term)
            err, err_plain = (a - b).abs().mean(), (a - unmirrored).abs().mean()
            # Measured: joint terms ~3 % of the unmirrored difference, gait features exact, IMU rates 22 %.
            assert err < 0.35 * err_plain, (term, float(err), float(err_plain))
    finally:
        env.close()


def test_mirror_loss_config_and_errors(go2, monkeypatch):
    assert TrainCfg().to_rsl_rl("hybrid")["algorithm"]["symmetry_cfg"] is None
    sym = TrainCfg(mirror_loss_coeff=0.5).to_rsl_rl("hybrid")["algorithm"]["symmetry_cfg"]
    assert sym["use_mirror_loss"] and sym["mirror_loss_coeff"] == 0.5
    with pytest.raises(ValueError, match="mirror_loss_coeff"):
        TrainCfg(mirror_loss_coeff=-1.0)
    # An actor term without a mirror rule (here: one taken away) is refused before training starts.
    monkeypatch.setitem(OBS_TERMS, "joint_vel", replace(OBS_TERMS["joint_vel"], mirror=None))
    env = ResidualVecEnv(go2, 1, "hybrid", EnvCfg(), num_workers=0)
    try:
        with pytest.raises(ValueError, match="no left-right mirror: joint_vel"):
            make_runner(env, TrainCfg(mirror_loss_coeff=1.0, hidden_dims=(8,)), log_dir=None)
    finally:
        env.close()


def test_mirror_loss_trains_towards_a_symmetric_policy(go2):
    # The same few PPO updates from the same asymmetric actor, with and without the mirror loss: the
    # actor's asymmetry |pi(M o) - M pi(o)|^2 drops only with it.
    cfg = EnvCfg(episode_length_s=0.5)
    env = ResidualVecEnv(go2, 2, "hybrid", cfg, num_workers=0, classical_factory=full_rate_classical_factory)
    obs = env.get_observations()

    def asymmetry(actor) -> float:
        with torch.no_grad():
            aug, _ = mirror_augmentation(env, obs)
            a = actor(aug)
            _, a_m = mirror_augmentation(env, None, a[: env.num_envs])
            return float((a[env.num_envs :] - a_m[env.num_envs :]).pow(2).mean())

    result = {}
    try:
        for coeff in (0.0, 20.0):
            tc = TrainCfg(
                num_steps_per_env=8,
                num_mini_batches=1,
                num_learning_epochs=5,
                hidden_dims=(32, 32),
                obs_normalization=False,
                zero_init_residual=False,
                mirror_loss_coeff=coeff,
            )
            torch.manual_seed(0)
            runner = make_runner(env, tc, log_dir=None)
            actor = runner.alg.get_policy()
            before = asymmetry(actor)
            runner.learn(num_learning_iterations=3)
            result[coeff] = asymmetry(actor) / before
    finally:
        env.close()
    assert result[20.0] < 0.75 * result[0.0], result
