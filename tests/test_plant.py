"""robots.plant.Plant: the one stepping law of the harness and the RL environment."""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
import pytest

from rl_residual import CommandCfg, DomainRandCfg, EnvCfg, ResidualEnvCore
from rl_residual.core import EpisodeParams, rl_classical_factory
from robots import JointCommand, apply_actuator_law
from robots.plant import Perturbations, Plant, Push
from robots.sim import Simulator, constant_command, fallback_command
from wbc import StandController

#: Every perturbation at once; the pushes overlap, start off the physics-step grid, and one has a z part.
PERTURBED = Perturbations(
    pushes=(Push(0.5011, 0.15, (10.0, 45.0, 0.0)), Push(0.6, 0.1, (-20.0, 0.0, 8.0))),
    payload_kg=1.5,
    payload_com_body=(0.03, -0.01, 0.02),
    friction_scale=0.8,
    latency_s=0.008,
    motor_strength=0.93,
    kp_scale=1.1,
    kd_scale=0.85,
)


class SwayController(StandController):
    """A deterministic controller whose command changes every call and depends on the observed state
    (gravity compensation at the observed base pose, a lateral-velocity feedback), so that any
    difference in schedule, latency or observation between two loops shows in the trajectory."""

    name = "sway"

    def compute(self, state, t):
        self.q_target = self.robot.q_joints_nominal + 0.12 * np.sin(2.0 * np.pi * 1.7 * t) - 0.05 * state.v_base_body[1]
        return super().compute(state, t)


def sway_factory(robot):
    # 6 ms: 3 physics steps, which do not divide the 10-step policy step.
    return SwayController(robot, control_dt=0.006)


def test_harness_and_env_step_the_same_episode_identically(go2):
    duration_s, command = 2.0, (0.3, 0.0, 0.0)
    sim = Simulator(go2, sway_factory(go2), PERTURBED, constant_command(*command))
    log = sim.run(duration_s, stop_on_fall=False)
    cfg = EnvCfg(
        state="truth",  # the harness below reads the true state
        domain_rand=DomainRandCfg.nominal(),
        commands=CommandCfg.fixed(),
        init_joint_noise=0.0,
        init_base_vel=0.0,
        residual_kp=20.0,  # a zero residual through its own stiffness is still zero
    )
    core = ResidualEnvCore(go2, "hybrid", cfg, sway_factory, np.random.default_rng(0))
    core.reset(EpisodeParams(np.array(command), PERTURBED))
    for name in ("body_mass", "body_ipos", "geom_friction"):
        np.testing.assert_array_equal(getattr(core.model, name), getattr(sim.model, name), err_msg=name)
    n_policy_steps = log.n // core.decimation - 1
    for k in range(1, n_policy_steps + 1):
        core.step(np.zeros(go2.nj))
        i = k * core.decimation  # log row i: the state after i physics steps
        d = core.data
        np.testing.assert_array_equal(d.time, log.t[i])
        np.testing.assert_array_equal(d.qpos[:3], log.p_base_world[i])
        np.testing.assert_array_equal(d.qvel[:3], log.v_base_world[i])
        np.testing.assert_array_equal(d.qpos[go2.mj_qpos_idx], log.q_joints[i])
        np.testing.assert_array_equal(d.qvel[go2.mj_qvel_idx], log.qd_joints[i])
        np.testing.assert_array_equal(d.xmat[go2.mj_base_body].reshape(3, 3) @ d.qvel[3:6], log.w_base_world[i])
    # The episode is a perturbed one: the pushes moved the base sideways, the latency held the first command.
    assert log.v_base_world[int(0.65 / go2.dt), 1] > 0.05
    assert sim.latency_steps == core.plant.latency_steps == 4
    assert sim.invalid_commands == sim.nonfinite_states == core.controller_errors == core.nonfinite_states == 0


def test_a_randomised_env_episode_replays_in_the_harness(go2):
    # DomainRandCfg draws one Perturbations (pushes in seconds, friction scale, payload, latency, gains):
    # handed to the harness, it gives the env's episode again, bit for bit (noise off: the two loops
    # draw it from different generators).
    dr = replace(DomainRandCfg(), obs_noise=(0.0, 0.0), push_interval_s=(0.1, 0.3), push_delta_v=(0.3, 0.5))
    cfg = EnvCfg(domain_rand=dr, init_joint_noise=0.0, init_base_vel=0.0, state="truth")  # as the harness
    core = ResidualEnvCore(go2, "hybrid", cfg, sway_factory, np.random.default_rng(3))
    core.reset()
    pert, command = core.params.perturbations, core.params.command
    assert pert.pushes[0].start_s < 0.5 and pert.payload_kg != 0.0 and pert.friction_scale != 1.0
    assert core.plant.latency_steps > 0 and pert.kp_scale != 1.0
    sim = Simulator(go2, sway_factory(go2), pert, constant_command(*command))
    log = sim.run(1.0, stop_on_fall=False)
    for k in range(1, log.n // core.decimation):
        core.step(np.zeros(go2.nj))
        i = k * core.decimation
        np.testing.assert_array_equal(core.data.qpos[:3], log.p_base_world[i])
        np.testing.assert_array_equal(core.data.qvel[go2.mj_qvel_idx], log.qd_joints[i])
        np.testing.assert_array_equal(core.data.qpos[go2.mj_qpos_idx], log.q_joints[i])


def test_harness_and_env_agree_with_the_classical_base(go2):
    # The default training base (ClassicalController, WBC 100 Hz, MPC 33 Hz), walking through the same
    # perturbed episode: the env also reads the controller's gait features every policy step, which
    # must not change what it does. ProxQP is not bit-reproducible run to run (~1e-14 per solve), so
    # this agreement is to 1e-8, not bit for bit.
    command = (0.5, 0.0, 0.0)
    sim = Simulator(go2, rl_classical_factory(go2), PERTURBED, constant_command(*command))
    log = sim.run(1.5, stop_on_fall=False)
    cfg = EnvCfg(
        domain_rand=DomainRandCfg.nominal(),
        commands=CommandCfg.fixed(),
        init_joint_noise=0.0,
        init_base_vel=0.0,
        state="truth",  # as the harness
    )
    core = ResidualEnvCore(go2, "hybrid", cfg, rl_classical_factory, np.random.default_rng(0))
    core.reset(EpisodeParams(np.array(command), PERTURBED))
    for k in range(1, log.n // core.decimation):
        core.step(np.zeros(go2.nj))
        i = k * core.decimation
        d = core.data
        np.testing.assert_allclose(d.qpos[:3], log.p_base_world[i], rtol=0, atol=1e-8)
        np.testing.assert_allclose(d.qvel[:3], log.v_base_world[i], rtol=0, atol=1e-8)
        np.testing.assert_allclose(d.qpos[go2.mj_qpos_idx], log.q_joints[i], rtol=0, atol=1e-8)
    assert not sim.fell and log.p_base_world[-1, 0] > 0.3  # it walked
    assert core.controller_errors == sim.invalid_commands == 0


def _pd_hold(robot) -> JointCommand:
    return fallback_command(robot)


def test_latency_delays_the_command_by_exactly_n_steps(go2):
    n = 3
    plant = Plant(go2, Perturbations(latency_s=n * go2.dt, kp_scale=0.5))
    first, second = _pd_hold(go2), _pd_hold(go2)
    second.q_des = second.q_des + 0.2
    plant.set_command(first)
    for _ in range(4):
        plant.step()
    plant.set_command(second)
    applied = []
    for _ in range(n + 2):
        q, qd = plant.data.qpos[go2.mj_qpos_idx].copy(), plant.data.qvel[go2.mj_qvel_idx].copy()
        tau = plant.actuate()
        applied.append(plant.applied_command)
        # The torque is the actuator law on the delayed command with the scaled gains.
        expected = JointCommand(
            applied[-1].q_des, applied[-1].qd_des, applied[-1].tau_ff, 0.5 * go2.kp_default, go2.kd_default
        )
        np.testing.assert_array_equal(tau, apply_actuator_law(expected, q, qd, go2.limits.tau_max))
        plant.integrate()
    which = [np.array_equal(c.q_des, second.q_des) for c in applied]
    assert which == [False] * n + [True, True]  # the new command acts exactly n steps after it was set
    np.testing.assert_array_equal(applied[n].kp, 0.5 * go2.kp_default)


def _momentum(plant: Plant) -> np.ndarray:
    """(3,) total linear momentum of the robot, world frame [kg m/s]."""
    # After mj_step the derived quantities are those of the previous state: recompute them first.
    mujoco.mj_forward(plant.model, plant.data)
    mujoco.mj_subtreeVel(plant.model, plant.data)
    return plant.model.body_mass.sum() * plant.data.subtree_linvel[0].copy()


def test_push_changes_momentum_by_its_impulse_in_the_heading_frame(go2):
    # In the air (no contact), base yawed by 90 deg: the heading x axis is the world y axis.
    force_heading = np.array([60.0, 0.0, 20.0])
    q0 = go2.q_nominal.copy()
    q0[2] = 2.0
    q0[3:7] = [0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)]  # Pinocchio xyzw: yaw +90 deg
    plant = Plant(go2, Perturbations(pushes=(Push(0.0101, 0.1, tuple(force_heading)),)), q0)
    plant.set_command(_pd_hold(go2))
    p0 = _momentum(plant)
    active = 0
    n_steps = 80
    for _ in range(n_steps):
        f = plant.push_force_heading()
        active += bool(f.any())
        plant.step()
    assert plant.data.ncon == 0
    assert active == 50  # t in [0.0101, 0.1101): steps at t = 0.012 ... 0.110
    mass = plant.model.body_mass.sum()
    gravity = plant.model.opt.gravity
    expected = np.array([0.0, 60.0, 20.0]) * active * go2.dt + mass * gravity * n_steps * go2.dt
    # Joint torques are internal: only the push and gravity change the momentum (up to the time stepping).
    np.testing.assert_allclose(_momentum(plant) - p0, expected, atol=1e-3)


def test_payload_shifts_the_mass_and_the_centre_of_mass(go2):
    payload, p_body = 2.0, np.array([0.1, -0.02, 0.05])
    nominal, loaded = Plant(go2), Plant(go2, Perturbations(payload_kg=payload, payload_com_body=tuple(p_body)))
    m0 = nominal.model.body_mass.sum()
    mass = loaded.model.body_mass.sum()
    assert mass == pytest.approx(m0 + payload, rel=1e-12)
    b = go2.mj_base_body
    R_world_base = loaded.data.xmat[b].reshape(3, 3)
    p_payload_world = loaded.data.xpos[b] + R_world_base @ p_body
    com_expected = (m0 * nominal.data.subtree_com[0] + payload * p_payload_world) / mass
    # What the dynamics see: at rest, the bias force is gravity alone; on the free joint it is the
    # weight of the whole robot (world frame) and its moment about the base origin (base frame).
    # (MuJoCo's derived body_subtreemass is compile-time; the dynamics use body_mass and body_ipos.)
    g = loaded.model.opt.gravity
    bias = loaded.data.qfrc_bias
    np.testing.assert_allclose(bias[:3], -mass * g, atol=1e-9)
    moment_world = np.cross(com_expected - loaded.data.xpos[b], mass * g)
    np.testing.assert_allclose(bias[3:6], -R_world_base.T @ moment_world, atol=1e-9)
    assert np.linalg.norm(bias[3:6] - nominal.data.qfrc_bias[3:6]) > 0.5  # the payload's moment [N m]
    assert go2.mj_model.body_mass.sum() == m0  # the robot's own model stays nominal
    with pytest.raises(ValueError, match="non-positive"):
        Plant(go2, Perturbations(payload_kg=-100.0))


def _rollout(plant: Plant, n: int) -> np.ndarray:
    plant.set_command(_pd_hold(plant.robot))
    for _ in range(n):
        plant.step()
    return np.concatenate([plant.data.qpos, plant.data.qvel])


def test_reperturbing_starts_from_the_nominal_model(go2):
    heavy = Perturbations(payload_kg=3.0, payload_com_body=(0.05, 0.0, 0.0), friction_scale=0.5, latency_s=0.01)
    light = Perturbations(payload_kg=1.0, friction_scale=0.8, pushes=(Push(0.02, 0.05, (0.0, 30.0, 0.0)),))
    plant = Plant(go2, heavy)
    _rollout(plant, 60)
    plant.reset(light)
    b = go2.mj_base_body
    assert plant.model.body_mass[b] == go2.mj_model.body_mass[b] + 1.0  # not + 4 kg
    np.testing.assert_array_equal(plant.model.geom_friction[:, 0], go2.mj_model.geom_friction[:, 0] * 0.8)
    assert plant.latency_steps == 0 and plant.steps == 0 and plant.time == 0.0
    with pytest.raises(RuntimeError, match="set_command"):
        plant.actuate()  # no command survives a reset
    # A re-perturbed plant steps exactly like a fresh one (model, data and latency buffer all reset).
    np.testing.assert_array_equal(_rollout(plant, 60), _rollout(Plant(go2, light), 60))
    plant.reset()
    for name in ("body_mass", "body_ipos", "geom_friction"):
        np.testing.assert_array_equal(getattr(plant.model, name), getattr(go2.mj_model, name), err_msg=name)


def test_perturbations_reject_non_finite_values():
    with pytest.raises(ValueError, match="finite"):
        Perturbations(latency_s=float("nan"))
    with pytest.raises(ValueError, match="finite"):
        Perturbations(payload_com_body=(0.0, float("inf"), 0.0))
    with pytest.raises(ValueError, match="finite"):
        Push(1.0, 0.1, (float("nan"), 0.0, 0.0))


def test_state_is_finite_checks_every_field_a_controller_reads(go2):
    plant = Plant(go2)
    names = [
        n for n, v in vars(plant.observe(np.zeros(3))).items() if isinstance(v, np.ndarray) and v.dtype.kind == "f"
    ]
    assert len(names) == 12  # pose, rotation, velocities (both frames), gravity, joints, forces, command
    assert plant.observe(np.zeros(3)).is_finite()
    for name in names:
        for bad in (np.nan, np.inf):
            state = plant.observe(np.zeros(3))
            getattr(state, name).flat[-1] = bad
            assert not state.is_finite(), name
    state = plant.observe(np.zeros(3))
    state.t = np.nan
    assert not state.is_finite()
    state = plant.observe(np.zeros(3))
    state.f_contact_world[0, 2] = 1e308  # an overflowing sum of finite values is still finite
    state.f_contact_world[1, 2] = 1e308
    assert state.is_finite()


def test_actuate_is_the_shared_actuator_law_bit_for_bit(go2):
    # The plant's per-step law (in place, on views of the MjData) against robots.actuator's, on commands
    # that saturate, with motor strength, a NaN entry (zero torque) and both index paths: the views of
    # this scene's contiguous joints and the gather used for a model whose joints are not contiguous.
    rng = np.random.default_rng(5)
    plant = Plant(go2, Perturbations(motor_strength=0.83))
    nj = go2.nj
    for gather in (False, True):
        if gather:
            plant._qpos_view = plant._qvel_view = plant._ctrl_view = None
        for k in range(20):
            cmd = JointCommand(
                go2.q_joints_nominal + rng.normal(0.0, 0.5, nj),
                rng.normal(0.0, 3.0, nj),
                rng.normal(0.0, 30.0, nj),  # beyond the effort limits for some joints
                rng.uniform(0.0, 80.0, nj),
                rng.uniform(0.0, 3.0, nj),
            )
            if k % 5 == 4:
                cmd.tau_ff[k % nj] = np.nan
            plant.set_command(cmd)
            q, qd = plant.data.qpos[go2.mj_qpos_idx].copy(), plant.data.qvel[go2.mj_qvel_idx].copy()
            tau = plant.actuate()
            expected = apply_actuator_law(cmd, q, qd, go2.limits.tau_max, 0.83)
            np.testing.assert_array_equal(tau, expected)
            np.testing.assert_array_equal(plant.data.ctrl[go2.mj_ctrl_idx], expected)
            assert np.all(np.abs(tau) <= go2.limits.tau_max) and (k % 5 != 4 or tau[k % nj] == 0.0)
            plant.integrate()
