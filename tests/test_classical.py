"""The classical controller (gait + footsteps + swing + convex MPC + QP WBC) in closed loop on Go2."""

from dataclasses import replace

import numpy as np
import pytest

from robots.metrics import compute_metrics
from robots.sim import Simulator, constant_command
from wbc import ClassicalController, default_classical_config


def run(robot, duration, command=(0.0, 0.0, 0.0), config=None, **kw):
    controller = ClassicalController(robot, config=config)
    sim = Simulator(robot, controller, command=constant_command(*command), **kw)
    log = sim.run(duration)
    return sim, controller, log, compute_metrics(log, skip_s=1.5, qp_failures=controller.info()["qp_failures"])


@pytest.mark.slow
def test_go2_trots_forward_and_tracks(go2):
    sim, controller, log, m = run(go2, 4.0, (0.5, 0.0, 0.0))
    assert not sim.fell
    assert m["vx_rmse"] < 0.1
    assert log.p_base_world[-1, 0] > 1.2  # about 0.5 m/s over the last seconds
    assert abs(log.p_base_world[-1, 2] - go2.q_nominal[2]) < 0.03
    assert controller.info()["qp_failures"] <= 2
    assert np.all(np.abs(log.tau) <= go2.limits.tau_max + 1e-9)


@pytest.mark.slow
def test_go2_turns(go2):
    sim, _, log, m = run(go2, 4.0, (0.0, 0.0, 0.8))
    assert not sim.fell
    assert m["yaw_rate_rmse"] < 0.15
    assert np.unwrap(log.yaw)[-1] > 2.0


def test_go2_stands_still_at_zero_command(go2):
    sim, controller, log, _ = run(go2, 2.0)
    assert not sim.fell
    drift = np.linalg.norm(log.p_base_world[-1, :2] - log.p_base_world[0, :2])
    assert drift < 0.02
    assert controller.info()["qp_failures"] == 0
    assert log.point_contact[-100:].all()  # every foot down once idle


def test_infeasible_wbc_is_counted_and_the_command_stays_finite(go2):
    """A 2 kN minimum normal force per foot needs far more torque than the motors have: every WBC
    solve is infeasible, each failure is counted (answered by the relaxed QP or the previous torques), and
    what reaches the motors is finite and in limits."""
    base = default_classical_config(go2)
    config = replace(base, wbc=replace(base.wbc, f_min=2000.0))
    sim, controller, log, m = run(go2, 0.1, config=config)
    info = controller.info()
    assert info["wbc_failures"] + info["wbc_relaxed"] == info["control_calls"] > 0
    assert m["qp_failures"] >= info["wbc_failures"]
    assert np.all(np.isfinite(log.tau)) and np.all(np.abs(log.tau) <= go2.limits.tau_max + 1e-9)
    assert sim.invalid_commands == 0


def test_nan_state_falls_back_to_a_damped_stand(go2):
    controller = ClassicalController(go2)
    sim = Simulator(go2, controller)
    state = sim.observe()
    controller.reset(state)
    state.qd_joints[0] = np.nan
    cmd = controller.compute(state, 0.0)
    cmd.validate(go2.nj)
    assert controller.info()["wbc_failures"] == 1


def test_unknown_gait_lists_available(go2):
    with pytest.raises(ValueError, match="available gaits"):
        ClassicalController(go2, gait="gallop9")


def test_velocity_filter_is_a_first_order_low_pass(go2):
    # A joint-velocity step seen through the filter: y_k = 1 - (1 - alpha)^k, alpha = dt / (dt + 1 / (2 pi f)).
    config = default_classical_config(go2, velocity_filter_hz=20.0)
    controller = ClassicalController(go2, config=config)
    state = Simulator(go2, controller).observe()
    controller.reset(state)
    controller._filter_velocities(state)  # initialises at the measured (zero) velocity
    state.qd_joints = np.ones(go2.nj)
    alpha = config.control_dt / (config.control_dt + 1.0 / (2.0 * np.pi * 20.0))
    for k in range(1, 6):
        filtered = controller._filter_velocities(state)
        np.testing.assert_allclose(filtered.qd_joints, 1.0 - (1.0 - alpha) ** k, rtol=1e-12)
    np.testing.assert_array_equal(filtered.v_base_body, state.v_base_body)  # base velocities untouched
    with pytest.raises(ValueError, match="velocity_filter_hz"):
        default_classical_config(go2, velocity_filter_hz=0.0)


def test_orientation_filter_follows_a_gyro_rotation_and_averages_tilt_noise(go2):
    """``orientation_filter_hz``: propagated with the body angular velocity, the filter reproduces a
    rotation at constant body rate exactly (R_k = R_0 exp(w k dt)); on white orientation noise (0.02 rad
    per axis) its error is a fraction of the measurement's. Its state stays a rotation and the frames
    that follow the orientation (projected gravity, world angular velocity) are consistent with it."""
    import pinocchio as pin

    cfg = replace(default_classical_config(go2), orientation_filter_hz=2.0)
    state0 = Simulator(go2, ClassicalController(go2)).observe()
    w_body = np.array([0.3, -0.2, 0.5])
    rng = np.random.default_rng(2)
    for noise in (0.0, 0.02):
        ctrl = ClassicalController(go2, config=cfg)
        ctrl.reset(state0)
        err_raw, err_filt = [], []
        for k in range(500):
            R_true = state0.R_world_base @ pin.exp3(w_body * k * ctrl.control_dt)
            R_meas = R_true @ pin.exp3(rng.normal(0.0, noise, 3))
            s = replace(state0, R_world_base=R_meas, w_base_body=w_body)
            out = ctrl._filter_orientation(s)
            np.testing.assert_allclose(out.R_world_base.T @ out.R_world_base, np.eye(3), atol=1e-12)
            np.testing.assert_allclose(out.gravity_body, -out.R_world_base[2], atol=1e-15)
            np.testing.assert_allclose(out.w_base_world, out.R_world_base @ w_body, atol=1e-15)
            err_raw.append(np.linalg.norm(pin.log3(R_true.T @ R_meas)))
            err_filt.append(np.linalg.norm(pin.log3(R_true.T @ out.R_world_base)))
        if noise == 0.0:
            assert max(err_filt) < 1e-9
        else:
            assert np.sqrt(np.mean(np.square(err_filt[100:]))) < 0.35 * np.sqrt(np.mean(np.square(err_raw[100:])))
