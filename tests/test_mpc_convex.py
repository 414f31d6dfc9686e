"""Convex SRB MPC on the real Go2 and G1 models with real solvers.

Tolerances: ProxQP is run at eps_abs 1e-9 on the objective-scaled QP, which leaves the forces
accurate to ~1e-8 N. "Standing" checks use 1e-4 N on the net force and 1e-4 N m on the net moment
about the CoM, far below what matters physically (m g = 158 N on the Go2) yet above solver noise.
"""

import os
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest
import qpsolvers

from mpc import (
    STATE_DIM,
    ConvexMPC,
    GaitScheduler,
    MPCConfig,
    SRBModel,
    StateIndex,
    base_twist_com_velocity,
    build_mpc_qp,
    contact_offsets_foot,
    continuous_dynamics,
    discretize,
    foot_offsets_base,
    foothold_height,
    footholds_to_contacts,
    get_gait,
    hip_positions_world,
    lever_arm_positions,
    raibert_footholds,
    reference_trajectory,
    srb_state,
)
from qp import kkt_residuals, make_solver

# OSQP 1.x announces a future change of its own default.
pytestmark = pytest.mark.filterwarnings("ignore:The default value of raise_error:PendingDeprecationWarning")

G = 9.81


def _setup(robot, **config_changes):
    data = robot.model.createData()
    srb = SRBModel.from_robot(robot)
    config = MPCConfig.for_robot(robot, **{"eps_abs": 1e-9, **config_changes})
    x0 = srb_state(robot.model, data, robot.q_nominal, np.zeros(robot.model.nv))
    p_contact = robot.contact_positions(robot.q_nominal)
    return srb, config, x0, p_contact


def _trot_problem(robot):
    """A walking problem with active constraints: tilted, sliding sideways, f_min = 5 N."""
    srb, config, x0, p_contact = _setup(robot)
    x0 = x0.copy()
    x0[0] += 0.1
    x0[9:11] += [-0.5, 0.8]
    x_ref = reference_trajectory(x0, np.array([0.8, 0.0]), 0.5, x0[5], config.horizon, config.dt)
    plan = GaitScheduler(get_gait("trot", 4)).contact_plan(0.1, config.dt, config.horizon)
    return srb, config, build_mpc_qp(srb, config, x0, x_ref, plan, p_contact, f_min=5.0)


# ------------------------------------------------------------------------------------ model / discretisation


def test_srb_model_from_pinocchio(robot):
    srb = SRBModel.from_robot(robot)
    assert srb.mass == pytest.approx(robot.mass)
    assert np.all(np.linalg.eigvalsh(srb.I_body) > 0)
    with pytest.raises(ValueError):
        SRBModel(-1.0, np.eye(3))


def test_exact_discretisation_matches_fine_euler(go2):
    srb = SRBModel.from_robot(go2)
    rng = np.random.default_rng(1)
    r = rng.uniform(-0.3, 0.3, (4, 3))
    A, B = continuous_dynamics(srb, 0.7, r)
    dt = 0.025
    A_d, B_d = discretize(A, B, dt)
    x0 = rng.normal(size=STATE_DIM)
    x0[StateIndex.GRAVITY] = G
    u = rng.normal(scale=30.0, size=B.shape[1])
    n_sub = 20000
    h = dt / n_sub
    x = x0.copy()
    for _ in range(n_sub):
        x = x + h * (A @ x + B @ u)
    np.testing.assert_allclose(A_d @ x0 + B_d @ u, x, rtol=0, atol=1e-5)


def test_condensed_prediction_matches_stepwise_rollout(go2):
    srb, config, x0, p_contact = _setup(go2)
    x0 = x0.copy()
    x0[StateIndex.YAW] = 0.4
    x0[StateIndex.LIN_VEL] = [0.3, -0.1, 0.05]
    x_ref = reference_trajectory(x0, np.array([0.5, 0.1]), 0.3, 0.3, config.horizon, config.dt)
    plan = GaitScheduler(get_gait("trot", 4)).contact_plan(0.05, config.dt, config.horizon)
    p_plan = np.broadcast_to(p_contact, (config.horizon, 4, 3)) + np.linspace(0, 0.1, config.horizon)[:, None, None]
    qp = build_mpc_qp(srb, config, x0, x_ref, plan, p_plan)
    u = np.random.default_rng(2).normal(scale=20.0, size=qp.n_variables)
    F = qp.forces_world(u)
    x = x0.copy()
    X = []
    for k in range(config.horizon):
        com = x0[StateIndex.POS] if k == 0 else x_ref[k - 1, StateIndex.POS]
        A, B = continuous_dynamics(srb, x0[StateIndex.YAW], p_plan[k] - com)
        A_d, B_d = discretize(A, B, config.dt)  # expm of [[A, B_k], [0, 0]] dt
        x = A_d @ x + B_d @ F[k].ravel()
        X.append(x)
    np.testing.assert_allclose(qp.predicted_states(u), np.array(X), atol=1e-10)
    # Objective bookkeeping: 0.5 u'Hu + g'u + const is the MPC cost.
    s = np.tile(np.append(config.state_weights, 0.0), config.horizon)
    e = (np.array(X) - x_ref).ravel()
    u_ref_cost = qp.objective(u) - (e @ (s * e))
    assert u_ref_cost > 0.0  # the force regulariser, alpha |u - u_ref|^2


def test_reference_trajectory_integrates_command():
    x0 = np.zeros(STATE_DIM)
    x0[StateIndex.POS] = [1.0, 2.0, 0.3]
    x0[StateIndex.YAW] = np.pi / 2
    X = reference_trajectory(x0, np.array([0.5, 0.0]), 0.0, 0.32, 10, 0.02)
    assert X.shape == (10, STATE_DIM)
    np.testing.assert_allclose(X[:, 3], 1.0, atol=1e-12)  # body x points along world y at yaw 90 deg
    np.testing.assert_allclose(X[:, 4], 2.0 + 0.5 * 0.02 * np.arange(1, 11), atol=1e-12)
    np.testing.assert_allclose(X[:, 5], 0.32)
    np.testing.assert_allclose(X[:, 10], 0.5, atol=1e-12)
    X = reference_trajectory(np.zeros(STATE_DIM), np.array([0.0, 0.0]), 1.0, 0.3, 10, 0.02)
    np.testing.assert_allclose(X[:, StateIndex.YAW], 0.02 * np.arange(1, 11))
    np.testing.assert_allclose(X[:, 8], 1.0)
    np.testing.assert_allclose(X[:, StateIndex.GRAVITY], G)


def test_srb_state_at_nominal(robot):
    x = srb_state(robot.model, robot.model.createData(), robot.q_nominal, np.zeros(robot.model.nv))
    np.testing.assert_allclose(x[StateIndex.RPY], 0.0, atol=1e-12)
    assert x[5] > 0.2 and x[StateIndex.GRAVITY] == G


def test_base_twist_com_velocity_is_the_rigid_part_of_the_com_velocity(robot):
    """``v_base + w x (p_com - p_base)`` is exactly Pinocchio's CoM velocity ``J_com v`` less the joints'
    share ``J_com[:, 6:] v_joints`` (the identity behind ``ClassicalConfig.com_joint_velocity_filter_hz``):
    equal to ``data.vcom`` when the joints stand still, and free of joint-velocity noise otherwise."""
    model, data = robot.model, robot.model.createData()
    rng = np.random.default_rng(3)
    q = pin.randomConfiguration(model, robot.q_nominal - 0.2 * (robot.q_nominal != 0), robot.q_nominal + 0.3)
    q[:3] = [0.3, -0.2, 0.7]
    q[3:7] = pin.Quaternion(pin.rpy.rpyToMatrix(0.1, -0.15, 0.8)).coeffs()
    v = rng.normal(0.0, 1.0, model.nv)
    v_rigid = v.copy()
    v_rigid[6:] = 0.0
    pin.centerOfMass(model, data, q, v_rigid)
    p_com = data.com[0].copy()
    v_twist = base_twist_com_velocity(q, v, p_com)
    np.testing.assert_allclose(v_twist, data.vcom[0], atol=1e-12)  # joints at rest: the exact CoM velocity
    pin.centerOfMass(model, data, q, v)
    J_com = pin.jacobianCenterOfMass(model, data, q)
    np.testing.assert_allclose(data.vcom[0] - v_twist, J_com[:, 6:] @ v[6:], atol=1e-12)
    # Joint-velocity noise does not reach it.
    v_noisy = v + np.concatenate([np.zeros(6), rng.normal(0.0, 1.5, model.nv - 6)])
    np.testing.assert_array_equal(base_twist_com_velocity(q, v_noisy, p_com), v_twist)


# ------------------------------------------------------------------------------------ standing


def test_standing_forces_carry_weight_with_zero_moment(robot):
    srb, config, x0, p_contact = _setup(robot)
    mpc = ConvexMPC(srb, config, len(p_contact))
    x_ref = reference_trajectory(x0, np.zeros(2), 0.0, x0[5], config.horizon, config.dt)
    plan = np.ones((config.horizon, len(p_contact)), dtype=bool)
    sol = mpc.solve(x0, x_ref, plan, p_contact)
    assert sol.success and sol.status == "PROXQP_SOLVED"
    assert np.all(np.isfinite(sol.forces_world))
    f = sol.f_world_now
    np.testing.assert_allclose(f.sum(axis=0), [0.0, 0.0, robot.mass * G], atol=1e-4)
    moment = np.cross(p_contact - x0[StateIndex.POS], f).sum(axis=0)
    np.testing.assert_allclose(moment, 0.0, atol=1e-4)
    # Friction pyramid and normal-force bounds hold on every step; for the G1 the corner forces are
    # non-negative, so the centre of pressure stays inside each sole.
    F = sol.forces_world
    assert np.all(np.abs(F[..., 0]) <= config.mu * F[..., 2] + 1e-7)
    assert np.all(np.abs(F[..., 1]) <= config.mu * F[..., 2] + 1e-7)
    assert np.all(F[..., 2] >= config.f_min - 1e-7) and np.all(F[..., 2] <= config.f_max + 1e-7)
    np.testing.assert_array_equal(sol.force_at(0.0), sol.f_world_now)
    np.testing.assert_array_equal(sol.force_at(1.5 * config.dt), sol.forces_world[1])
    np.testing.assert_array_equal(sol.force_at(10.0), sol.forces_world[-1])
    # The body stays where it is.
    np.testing.assert_allclose(sol.x_pred[:, :12], x_ref[:, :12], atol=1e-6)
    # KKT residuals: the ones ProxQP reports, and recomputed from the QP with its duals.
    assert sol.primal_residual < 1e-8 and sol.dual_residual < 1e-8
    # Through the shared layer: solve the scaled problem as ConvexMPC does, scale its duals back.
    scale = 1.0 / float(np.mean(np.diag(sol.qp.H)))
    res = mpc._solver.solve(sol.qp.problem(scale))
    dual, primal, comp = kkt_residuals(sol.qp.problem(), res.x, res.y / scale, res.z / scale, res.z_box / scale)
    assert primal < 1e-8 and dual < 1e-8 and comp < 1e-6, (primal, dual, comp)


def test_for_robot_scales_f_max(go2, g1):
    assert MPCConfig.for_robot(go2).f_max == pytest.approx(go2.mass * G)
    assert MPCConfig.for_robot(g1).f_max == pytest.approx(1.5 * g1.mass * G / 4)
    assert MPCConfig.for_robot(go2, f_max=120.0).f_max == 120.0


# ------------------------------------------------------------------------------------ QP structure


def test_swing_variables_eliminated(go2):
    srb, config, qp = _trot_problem(go2)
    n_pairs = int(qp.stance.sum())
    assert n_pairs == 2 * config.horizon  # trot: two stance feet per step
    assert qp.n_variables == 3 * n_pairs
    assert qp.H.shape == (3 * n_pairs, 3 * n_pairs) and qp.G.shape == (4 * n_pairs, 3 * n_pairs)
    assert qp.B_qp.shape == (config.horizon * STATE_DIM, 3 * n_pairs)
    mpc = ConvexMPC(srb, config, 4)
    sol = mpc.solve_qp(qp)
    assert sol.success
    swing = ~qp.stance
    assert np.all(sol.forces_world[swing] == 0.0)
    assert np.all(sol.forces_world[qp.stance][:, 2] >= 5.0 - 1e-7)


def test_backends_agree(go2):
    """ProxQP (cached, warm path) and three qpsolvers backends find the same optimum."""
    srb, config, qp = _trot_problem(go2)
    ref = ConvexMPC(srb, config, 4).solve_qp(qp)
    assert ref.success and ref.primal_residual < 1e-8 and ref.dual_residual < 1e-8
    u_ref = ref.forces_world[qp.stance_steps, qp.stance_contacts].ravel()
    # The problem has active friction constraints, so this is not an unconstrained least squares.
    assert np.sum(qp.G @ u_ref > -1e-6) >= 1
    backends = [b for b in ("daqp", "osqp", "clarabel", "proxqp") if b in qpsolvers.available_solvers]
    assert len(backends) >= 3
    for backend in backends:
        # Through the shared QP layer, on the problem scaled to a unit mean Hessian diagonal as ConvexMPC does.
        scale = 1.0 / float(np.mean(np.diag(qp.H)))
        res = make_solver(backend, eps_abs=1e-9).solve(qp.problem(scale))
        assert res.success, backend
        np.testing.assert_allclose(res.x, u_ref, atol=1e-5, err_msg=backend)
        assert qp.objective(res.x) == pytest.approx(ref.objective, abs=1e-5), backend
        dual, primal, comp = kkt_residuals(qp.problem(scale), res.x, res.y, res.z, res.z_box)
        assert primal < 1e-7 and dual < 1e-6 and comp < 1e-6, (backend, primal, dual, comp)
        # Same answer through ConvexMPC's backend option.
        sol = ConvexMPC(srb, MPCConfig(**{**config.__dict__, "backend": backend}), 4).solve_qp(qp)
        assert sol.success and sol.backend == backend
        np.testing.assert_allclose(sol.forces_world, ref.forces_world, atol=1e-5)


def test_unknown_backend_lists_installed():
    with pytest.raises(ValueError, match="proxqp"):
        MPCConfig(backend="not_a_solver")


def test_config_validation():
    for bad in (
        dict(horizon=0),
        dict(dt=0.0),
        dict(mu=0.0),
        dict(f_min=10.0, f_max=5.0),
        dict(alpha=0.0),
        dict(state_weights=(1.0,) * 11),
    ):
        with pytest.raises(ValueError):
            MPCConfig(**bad)


# ------------------------------------------------------------------------------------ failures


def test_infeasible_bounds_reported_with_finite_output(go2):
    srb, config, x0, p_contact = _setup(go2)
    mpc = ConvexMPC(srb, config, 4)
    x_ref = reference_trajectory(x0, np.zeros(2), 0.0, x0[5], config.horizon, config.dt)
    plan = np.ones((config.horizon, 4), dtype=bool)
    sol = mpc.solve(x0, x_ref, plan, p_contact, f_min=50.0, f_max=np.array([40.0, 200.0, 200.0, 200.0]))
    assert not sol.success and sol.status == "infeasible_bounds"
    for arr in (sol.forces_world, sol.f_world_now, sol.x_pred):
        assert np.all(np.isfinite(arr))
    assert np.all(sol.forces_world == 0.0)  # no previous solution to fall back on
    assert np.isfinite(sol.primal_residual) and sol.primal_residual > 0.0
    # After a good solve, a failure falls back on the previous solution shifted by one step.
    good = mpc.solve(x0, x_ref, plan, p_contact)
    assert good.success
    bad = mpc.solve(x0, x_ref, plan, p_contact, f_min=50.0, f_max=40.0)
    assert not bad.success
    np.testing.assert_allclose(bad.forces_world[:-1], good.forces_world[1:])


def test_no_stance_contact_reported(go2):
    srb, config, x0, p_contact = _setup(go2)
    mpc = ConvexMPC(srb, config, 4)
    x_ref = reference_trajectory(x0, np.array([0.5, 0.0]), 0.0, x0[5], config.horizon, config.dt)
    sol = mpc.solve(x0, x_ref, np.zeros((config.horizon, 4), dtype=bool), p_contact)
    assert not sol.success and sol.status == "no_stance_contacts" and sol.n_variables == 0
    assert np.all(sol.forces_world == 0.0) and np.all(np.isfinite(sol.x_pred))
    # Ballistic prediction: v_z = -g t.
    t = config.dt * np.arange(1, config.horizon + 1)
    np.testing.assert_allclose(sol.x_pred[:, 11], -G * t, atol=1e-12)


def test_bad_shapes_raise(go2):
    srb, config, x0, p_contact = _setup(go2)
    mpc = ConvexMPC(srb, config, 4)
    x_ref = reference_trajectory(x0, np.zeros(2), 0.0, x0[5], config.horizon, config.dt)
    with pytest.raises(ValueError):
        mpc.solve(x0, x_ref, np.ones((config.horizon, 3), dtype=bool), p_contact)


# ------------------------------------------------------------------------------------ warm start / timing


def test_solver_cache_and_warm_start_over_a_trot(go2):
    srb, config, x0, p_contact = _setup(go2, eps_abs=1e-7)
    mpc = ConvexMPC(srb, config, 4)
    cold = ConvexMPC(srb, MPCConfig(**{**config.__dict__, "warm_start": False}), 4)
    sched = GaitScheduler(get_gait("trot", 4))
    x_ref = reference_trajectory(x0, np.array([0.3, 0.0]), 0.0, x0[5], config.horizon, config.dt)
    iters_warm, iters_cold = [], []
    for i in range(30):
        plan = sched.contact_plan(i * config.dt, config.dt, config.horizon)
        sol = mpc.solve(x0, x_ref, plan, p_contact)
        ref = cold.solve(x0, x_ref, plan, p_contact)
        assert sol.success and ref.success
        np.testing.assert_allclose(sol.forces_world, ref.forces_world, atol=1e-4)
        iters_warm.append(sol.iterations)
        iters_cold.append(ref.iterations)
    # One solver per problem size: a trot with dt = period / 20 has few distinct sizes.
    assert 1 <= len(mpc._solver._cache) <= 10
    # ProxQP's default cold start (the unconstrained minimiser) already needs ~1 iteration here and the
    # shifted warm start ~2: both stay small.
    assert np.mean(iters_warm) <= 3 and np.mean(iters_cold) <= 3


def test_g1_walk_solves(g1):
    srb, config, x0, p_contact = _setup(g1, eps_abs=1e-7)
    mpc = ConvexMPC(srb, config, 8)
    sched = GaitScheduler(get_gait("walk", 2))
    x_ref = reference_trajectory(x0, np.array([0.3, 0.0]), 0.0, x0[5], config.horizon, config.dt)
    for i in range(8):
        plan = sched.contact_plan(i * 0.1, config.dt, config.horizon)[:, g1.contact_foot_index]
        sol = mpc.solve(x0, x_ref, plan, p_contact)
        assert sol.success, sol.status
        assert sol.n_variables == 3 * plan.sum()
        assert np.all(sol.forces_world[..., 2] >= -1e-7)


@pytest.mark.benchmark
def test_go2_solve_time():
    """Median full solve (build + ProxQP) for the Go2, horizon 10, four feet, single-threaded BLAS/OpenMP.

    A wall-clock bound: off by default, run with ``pytest -m benchmark`` (``make bench-tests``).
    """
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    code = "from benchmarks.mpc_solve import benchmark; r = benchmark('go2', 'stand', 200); print(r['total_median_s'])"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    median_s = float(out.stdout.strip().splitlines()[-1])
    # ~0.6-0.8 ms on a quiet core of the 2-core dev machine; the bound allows for a loaded machine.
    assert median_s < 3e-3, median_s


# ------------------------------------------------------------------------------------ closed loop


def _simulate_srb(robot, gait_name, duration_s, x_perturb, v_cmd_body_xy=(0.0, 0.0), yaw_rate=0.0):
    """Gait + Raibert footholds + MPC in closed loop with the *nonlinear* rigid body (w x I w, full rotation).

    Stance feet are pinned; a swing foot lands on its last planned foothold. Forces are held over each
    MPC step and integrated at 1 ms. Returns the (T, 13) visited states and the nominal CoM height.
    """
    import pinocchio as pin

    srb, config, x0, p_contact = _setup(robot, eps_abs=1e-6)
    mpc = ConvexMPC(srb, config, len(p_contact))
    sched = GaitScheduler(get_gait(gait_name, len(robot.config.feet)))
    foot_idx = robot.contact_foot_index
    p_contact_foot = contact_offsets_foot(robot)
    # Nominal stance points relative to the CoM, centred on it: an off-centre stance makes a trot
    # drift (a diagonal pair cannot hold the gravity moment about its own line).
    hip_com = foot_offsets_base(robot) + robot.q_nominal[:3] - x0[StateIndex.POS]
    hip_com[:, :2] -= hip_com[:, :2].mean(axis=0)
    z_foot = foothold_height(robot)
    height = x0[5]
    p = x0[StateIndex.POS] + x_perturb[StateIndex.POS]
    v = x_perturb[StateIndex.LIN_VEL].copy()
    R = pin.rpy.rpyToMatrix(*x_perturb[StateIndex.RPY])
    w = x_perturb[StateIndex.ANG_VEL].copy()
    p_foot = hip_com + x0[StateIndex.POS]
    p_foot[:, 2] = z_foot
    h, n_sub = 0.001, int(round(config.dt / 0.001))
    states = []
    in_stance = sched.contact_state(0.0)
    p_next_prev = p_foot.copy()
    for i in range(int(round(duration_s / config.dt))):
        t = i * config.dt
        x = np.concatenate([pin.rpy.matrixToRpy(R), p, w, v, [G]])
        states.append(x)
        yaw = x[StateIndex.YAW]
        c, s = np.cos(yaw), np.sin(yaw)
        vx, vy = v_cmd_body_xy
        v_cmd_world = np.array([c * vx - s * vy, s * vx + c * vy, 0.0])
        p_hip = hip_positions_world(p, yaw, hip_com)
        p_next = raibert_footholds(
            p_hip, p, v, v_cmd_world, yaw_rate, sched.stance_duration, sched.time_to_touchdown(t), z_foot
        )
        now = sched.contact_state(t)
        touchdown = now & ~in_stance
        p_foot[touchdown] = p_next_prev[touchdown]  # planned while the foot was still in swing
        in_stance, p_next_prev = now, p_next
        x_ref = reference_trajectory(x, np.asarray(v_cmd_body_xy), yaw_rate, height, config.horizon, config.dt)
        plan = sched.contact_plan(t, config.dt, config.horizon)[:, foot_idx]
        p_c_now = footholds_to_contacts(p_foot, yaw, foot_idx, p_contact_foot)
        p_c_next = footholds_to_contacts(p_next, yaw, foot_idx, p_contact_foot)
        sol = mpc.solve(x, x_ref, plan, lever_arm_positions(p_c_now, p_c_next, plan))
        assert sol.success, sol.status
        f = sol.f_world_now
        for _ in range(n_sub):
            I_world = R @ srb.I_body @ R.T
            torque = np.cross(p_c_now - p, f).sum(axis=0)
            w = w + h * np.linalg.solve(I_world, torque - np.cross(w, I_world @ w))
            v = v + h * (f.sum(axis=0) / srb.mass - [0.0, 0.0, G])
            p = p + h * v
            R = pin.exp3(w * h) @ R
    return np.array(states), height


_PUSH = np.zeros(STATE_DIM)
_PUSH[StateIndex.RPY] = [0.08, -0.05, 0.0]
_PUSH[StateIndex.ANG_VEL] = [0.3, 0.2, 0.2]
_PUSH[StateIndex.LIN_VEL] = [0.2, -0.1, 0.0]


@pytest.mark.parametrize("robot_name,gait", [("go2", "stand"), ("go2", "trot"), ("g1", "stand"), ("g1", "walk")])
def test_closed_loop_recovers_from_push(robot_name, gait, request):
    """A push (tilt, spin, 0.2 m/s) dies out within 2 s; a biped's walk keeps a lateral sway."""
    X, height = _simulate_srb(request.getfixturevalue(robot_name), gait, 2.0, _PUSH)
    assert np.all(np.isfinite(X))
    final = X[-10:]  # the last 0.25 s (Go2) / 0.4 s (G1)
    assert np.all(np.abs(final[:, 0:2]) < 0.05), final[:, 0:2]
    walking = gait == "walk"
    assert np.all(np.abs(final[:, 5] - height) < (0.04 if walking else 0.01))
    assert np.all(np.linalg.norm(final[:, 9:11], axis=1) < (0.2 if walking else 0.05))


def test_closed_loop_go2_trots_forward_and_turns(go2):
    X, height = _simulate_srb(go2, "trot", 2.0, np.zeros(STATE_DIM), v_cmd_body_xy=(0.5, 0.0), yaw_rate=0.5)
    final = X[-20:]  # the last 0.5 s
    assert np.all(np.abs(final[:, 0:2]) < 0.1)
    assert np.all(np.abs(final[:, 5] - height) < 0.02)
    np.testing.assert_allclose(np.linalg.norm(final[:, 9:11], axis=1).mean(), 0.5, atol=0.05)
    np.testing.assert_allclose(final[:, 8].mean(), 0.5, atol=0.05)
