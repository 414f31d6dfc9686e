"""Whole-body QP controller: physics residuals, KKT conditions, backend agreement, failure handling.

Real models (Go2, G1), real solvers, no mocks. Every solution is checked by residuals:
* dynamics: the returned torques and forces reproduce the accelerations through ``pin.aba`` with the
  contact forces as external forces, to 1e-6 (units of a: m/s^2, rad/s^2);
* held contacts: ``J a + Jdot v = 0`` to 1e-6 (point: 3 rows; G1 feet: 6 rows of the foot frame);
* friction pyramid and ``f_z >= f_min`` to 1e-6 N; torques within the limits exactly (they are clipped);
* KKT residuals of the QP from the returned duals below 1e-6.
"""

from __future__ import annotations

import zlib

import numpy as np
import pinocchio as pin
import pytest

from robots import load_robot
from robots.model import contact_forces_fext
from wbc.qp import QPProblem, available_solvers, kkt_residuals, make_solver
from wbc.whole_body import WBCConfig, WBCReference, WholeBodyController

TOL_DYN = 1e-6
TOL_FORCE = 1e-6
TOL_KKT = 1e-6

# Stance masks: Go2 all four feet / a trot pair (FL + RR); G1 both feet / left foot only.
CASES = {
    "go2_stand": ("go2", [True, True, True, True]),
    "go2_trot": ("go2", [True, False, False, True]),
    "g1_stand": ("g1", [True] * 8),
    "g1_single": ("g1", [True] * 4 + [False] * 4),
}


@pytest.fixture(scope="module")
def controllers() -> dict[str, WholeBodyController]:
    return {name: WholeBodyController(load_robot(name)) for name in ("go2", "g1")}


def random_state(robot, rng: np.random.Generator, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """A configuration near the nominal pose and a random velocity (base 0.2 m/s, joints 0.5 rad/s)."""
    dq = np.concatenate(
        [0.02 * rng.standard_normal(3), 0.05 * rng.standard_normal(3), 0.05 * rng.standard_normal(robot.nj)]
    )
    q = pin.integrate(robot.model, robot.q_nominal, scale * dq)
    v = scale * np.concatenate([0.2 * rng.standard_normal(6), 0.5 * rng.standard_normal(robot.nj)])
    return q, v


def reference_for(wbc: WholeBodyController, stance: list[bool]) -> WBCReference:
    """Standing reference with the given stance; swing feet asked to rise 3 cm at 0.1 m/s."""
    ref = WBCReference.standing(wbc.robot, stance=np.array(stance))
    ref.p_swing_world = ref.p_swing_world + np.array([0.0, 0.0, 0.03])
    ref.v_swing_world = np.tile([0.0, 0.0, 0.1], (len(wbc.swing_frame_ids), 1))
    return ref


def check_physics(wbc: WholeBodyController, q: np.ndarray, v: np.ndarray, ref: WBCReference, sol) -> None:
    """Dynamics via pin.aba with contact forces as external forces, contact accelerations, friction, limits."""
    robot, model = wbc.robot, wbc.robot.model
    data = model.createData()
    assert sol.success, sol.status
    assert np.all(np.isfinite(sol.tau)) and np.all(np.isfinite(sol.a))
    # External forces: world force at each contact point, expressed in its parent joint's LOCAL frame.
    pin.framesForwardKinematics(model, data, q)
    fext = contact_forces_fext(robot, data, sol.f_world)
    tau_full = np.concatenate([np.zeros(6), sol.tau])
    a_fd = pin.aba(model, data, q, v, tau_full, fext)
    assert np.max(np.abs(a_fd - sol.a)) < TOL_DYN

    # Held contacts: J a + Jdot v = -kd J v (feet with several points: the foot frame's 6D acceleration).
    cfg = wbc.config
    pin.forwardKinematics(model, data, q, v, sol.a)
    pin.updateFramePlacements(model, data)
    cs = wbc.contact_set(ref.stance)
    for fid, rows in cs.held:
        acc = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL_WORLD_ALIGNED).vector[:rows]
        vel = pin.getFrameVelocity(model, data, fid, pin.LOCAL_WORLD_ALIGNED).vector[:rows]
        assert np.max(np.abs(acc + cfg.contact_kd * vel)) < TOL_DYN
    # Forces: zero on swing points, inside the pyramid on stance points.
    f = sol.f_world
    assert np.all(f[~ref.stance] == 0.0)
    fs = f[ref.stance]
    assert np.all(fs[:, 2] >= cfg.f_min - TOL_FORCE)
    assert np.all(np.abs(fs[:, :2]) <= cfg.mu * fs[:, 2:3] + TOL_FORCE)
    assert np.all(np.abs(sol.tau) <= wbc.tau_max)
    # Joint set-points are the solution's accelerations integrated over one period.
    dt = cfg.dt
    np.testing.assert_allclose(sol.qd_des, v[6:] + sol.a[6:] * dt, atol=1e-12)
    np.testing.assert_allclose(sol.q_des, q[7:] + v[6:] * dt + 0.5 * sol.a[6:] * dt**2, atol=1e-12)


def check_kkt(problem: QPProblem, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> None:
    res = kkt_residuals(problem, x, y, z)
    scale = max(1.0, float(np.max(np.abs(problem.g))))
    assert res.primal < TOL_KKT, res
    assert res.dual < TOL_KKT * scale, res
    assert res.complementarity < TOL_KKT * scale, res


@pytest.mark.parametrize("robot_name", ["go2", "g1"])
def test_standing_forces_carry_the_weight(controllers, robot_name: str) -> None:
    wbc = controllers[robot_name]
    robot = wbc.robot
    ref = WBCReference.standing(robot)
    sol = wbc.solve(robot.q_nominal, np.zeros(robot.nv), ref)
    assert sol.success, sol.status
    weight = robot.mass * np.linalg.norm(robot.model.gravity.linear)
    # At rest on target every task can be met: a ~ 0 (the weak regularisations trade ~1e-5 m/s^2).
    assert np.max(np.abs(sol.a)) < 1e-3
    np.testing.assert_allclose(sol.f_world.sum(axis=0), [0.0, 0.0, weight], atol=1e-3 * weight)
    check_physics(wbc, robot.q_nominal, np.zeros(robot.nv), ref, sol)


@pytest.mark.parametrize("case", list(CASES))
def test_random_states_satisfy_dynamics_and_kkt(controllers, case: str) -> None:
    robot_name, stance = CASES[case]
    wbc = controllers[robot_name]
    ref = reference_for(wbc, stance)
    rng = np.random.default_rng(zlib.crc32(case.encode()))  # fixed per case, unlike hash()
    for _ in range(4):
        q, v = random_state(wbc.robot, rng)
        sol = wbc.solve(q, v, ref)
        check_physics(wbc, q, v, ref, sol)
        check_kkt(sol.problem, sol.qp.x, sol.qp.y, sol.qp.z)
        assert sol.primal_residual < TOL_KKT and sol.solve_time > 0.0


@pytest.mark.parametrize("robot_name", ["go2", "g1"])
def test_pure_contact_constraint_without_baumgarte(robot_name: str) -> None:
    """contact_kd = 0: held contacts satisfy J a + Jdot v = 0 exactly (checked inside check_physics)."""
    robot = load_robot(robot_name)
    wbc = WholeBodyController(robot, WBCConfig(contact_kd=0.0))
    q, v = random_state(robot, np.random.default_rng(3))
    ref = WBCReference.standing(robot)
    check_physics(wbc, q, v, ref, wbc.solve(q, v, ref))


@pytest.mark.parametrize("case", ["go2_stand", "go2_trot", "g1_stand"])
def test_backends_agree(controllers, case: str) -> None:
    """ProxQP (warm, persistent) and qpsolvers' daqp, osqp (eps 1e-10, polished), clarabel reach the same
    optimum: objective to 1e-5 (relative to max(1, |J*|)); x for Go2 to 1e-5 relative to max|x| (forces
    are only weakly determined, by the 1e-5 force-reference weight, so absolute differences reach ~5e-5 N
    on ~40 N). G1's corner forces are separated by nothing but those weak terms, so for G1 only the
    objective and the physics residuals are compared."""
    robot_name, stance = CASES[case]
    wbc = controllers[robot_name]
    ref = reference_for(wbc, stance)
    q, v = random_state(wbc.robot, np.random.default_rng(7))
    sol = wbc.solve(q, v, ref)
    assert sol.success
    problem = sol.problem
    J_ref = problem.objective(sol.qp.x)
    backends = [b for b in ("daqp", "osqp", "clarabel") if b in available_solvers()]
    assert len(backends) >= 2
    for name in backends:
        res = make_solver(name).solve(problem)
        assert res.success, (name, res.status)
        J = problem.objective(res.x)
        assert abs(J - J_ref) <= 1e-5 * max(1.0, abs(J_ref)), (name, J, J_ref)
        assert problem.max_violation(res.x) < 1e-6, name
        if robot_name == "go2":
            np.testing.assert_allclose(res.x, sol.qp.x, atol=1e-5 * max(1.0, np.max(np.abs(sol.qp.x))), err_msg=name)
        check_kkt(problem, res.x, res.y, res.z)
        # The whole controller on this backend gives a physically valid solution too.
        other = WholeBodyController(wbc.robot, solver=name).solve(q, v, ref)
        check_physics(wbc, q, v, ref, other)


def test_proxqp_warm_start_matches_cold_and_caches_per_size() -> None:
    robot = load_robot("go2")
    wbc = WholeBodyController(robot)
    rng = np.random.default_rng(11)
    stand, trot = reference_for(wbc, CASES["go2_stand"][1]), reference_for(wbc, CASES["go2_trot"][1])
    q, v = random_state(robot, rng)
    for ref in (stand, trot, stand, trot):
        q, v = random_state(robot, rng, scale=0.5)
        sol = wbc.solve(q, v, ref)
        assert sol.success
        cold = make_solver("proxqp").solve(sol.problem)
        np.testing.assert_allclose(sol.qp.x, cold.x, atol=1e-6 * max(1.0, np.max(np.abs(cold.x))))
    assert len(wbc.solver._cache) == 2  # one live solver per problem size (4 and 2 stance points)


def test_infeasible_torque_limits_fail_safely() -> None:
    """Torque limits at 1e-3 of the URDF's alone are feasible: the robot collapses with its feet held
    (about 8 N per Go2 foot, a_z ~ -8.5 m/s^2). Asking also f_z >= 20 N per foot leaves no solution:
    success=False, finite torques within the (scaled) limits, and no exception."""
    robot = load_robot("go2")
    wbc = WholeBodyController(robot, WBCConfig(tau_limit_scale=1e-3, f_min=20.0))
    sol = wbc.solve(robot.q_nominal, np.zeros(robot.nv), WBCReference.standing(robot))
    assert not sol.success
    assert np.all(np.isfinite(sol.tau)) and np.all(np.abs(sol.tau) <= wbc.tau_max)
    assert np.all(np.isfinite(sol.q_des)) and np.all(np.isfinite(sol.qd_des))


@pytest.mark.parametrize("solver", ["proxqp", "daqp"])
def test_infeasible_min_force_falls_back_to_previous_solution(solver: str) -> None:
    """f_min of ten body weights per foot needs torques beyond the limits; after a good solve the fallback is it
    (without the relaxed QP, which tests/test_nan_safety.py checks)."""
    robot = load_robot("go2")
    good = WholeBodyController(robot, WBCConfig(solver=solver))
    ref = WBCReference.standing(robot)
    ok = good.solve(robot.q_nominal, np.zeros(robot.nv), ref)
    assert ok.success
    bad_cfg = WBCConfig(solver=solver, f_min=10.0 * robot.mass * 9.81, relaxed_fallback=False)
    wbc = WholeBodyController(robot, bad_cfg)
    first = wbc.solve(robot.q_nominal, np.zeros(robot.nv), ref)
    assert not first.success and np.all(np.isfinite(first.tau))
    assert np.all(np.abs(first.tau) <= wbc.tau_max)
    # Now let this controller succeed once, then fail: it must return the previous torques.
    good.solve(robot.q_nominal, np.zeros(robot.nv), ref)
    wbc._previous = ok
    again = wbc.solve(robot.q_nominal, np.zeros(robot.nv), ref)
    assert not again.success
    np.testing.assert_array_equal(again.tau, ok.tau)


@pytest.mark.parametrize("field", ["q", "v", "p_base_world", "f_world", "R_base_world"])
def test_nan_inputs_are_reported(controllers, field: str) -> None:
    wbc = controllers["go2"]
    robot = wbc.robot
    q, v = robot.q_nominal.copy(), np.zeros(robot.nv)
    ref = WBCReference.standing(robot)
    if field == "q":
        q[8] = np.nan
    elif field == "v":
        v[0] = np.inf
    else:
        value = getattr(ref, field).copy()
        value.flat[0] = np.nan
        setattr(ref, field, value)
    sol = wbc.solve(q, v, ref)
    assert not sol.success and "NaN" in sol.status
    for arr in (sol.tau, sol.q_des, sol.qd_des, sol.a, sol.f_world):
        assert np.all(np.isfinite(arr))
    assert np.all(np.abs(sol.tau) <= wbc.tau_max)


def test_wrong_shape_is_reported(controllers) -> None:
    wbc = controllers["go2"]
    ref = WBCReference.standing(wbc.robot)
    ref.stance = np.ones(3, dtype=bool)
    sol = wbc.solve(wbc.robot.q_nominal, np.zeros(wbc.robot.nv), ref)
    assert not sol.success and "stance" in sol.status


def test_unknown_solver_lists_installed() -> None:
    with pytest.raises(ValueError, match="daqp"):
        make_solver("no_such_solver")


def test_task_drifts_match_finite_differences(controllers) -> None:
    """Each acceleration task's (A, b) predicts the task-space acceleration ``A a + drift`` along a real
    trajectory (q(t), v(t) = v + a t), checked by central differences of the task-space velocity."""
    wbc = controllers["g1"]
    robot, model = wbc.robot, wbc.robot.model
    rng = np.random.default_rng(5)
    q, v = random_state(robot, rng)
    a = rng.standard_normal(robot.nv)
    ref = reference_for(wbc, CASES["g1_single"][1])
    wbc.build(q, v, ref)
    state = wbc.state
    eps = 1e-6
    data = model.createData()

    def frame_vel(fid: int, t: float) -> np.ndarray:
        qt = pin.integrate(model, q, v * t + 0.5 * a * t * t)
        pin.forwardKinematics(model, data, qt, v + a * t)
        pin.updateFramePlacements(model, data)
        return pin.getFrameVelocity(model, data, fid, pin.LOCAL_WORLD_ALIGNED).vector

    for fid in (wbc.base_frame_id, *wbc.swing_frame_ids, *robot.contact_frame_ids[:2]):
        fd = (frame_vel(fid, eps) - frame_vel(fid, -eps)) / (2 * eps)
        np.testing.assert_allclose(state.frame_jacobian(fid) @ a + state.frame_drift(fid), fd, atol=1e-5)
    _, vcom, J, drift = state.com()

    def com_vel(t: float) -> np.ndarray:
        qt = pin.integrate(model, q, v * t + 0.5 * a * t * t)
        pin.centerOfMass(model, data, qt, v + a * t)
        return data.vcom[0].copy()

    np.testing.assert_allclose(J @ a + drift, (com_vel(eps) - com_vel(-eps)) / (2 * eps), atol=1e-5)
    np.testing.assert_allclose(vcom, com_vel(0.0), atol=1e-10)


def test_flight_phase_has_no_force_variables_and_the_com_falls_freely(controllers) -> None:
    wbc = controllers["go2"]
    robot = wbc.robot
    ref = WBCReference.standing(robot, stance=np.zeros(len(robot.contact_frame_ids), dtype=bool))
    q, v = random_state(robot, np.random.default_rng(2))
    sol = wbc.solve(q, v, ref)
    assert sol.success, sol.status
    assert sol.problem.dims[0] == robot.nv and np.all(sol.f_world == 0.0)
    # With no contact force, whatever the legs do, the CoM accelerates at g.
    _, _, J_com, drift = wbc.state.com()
    np.testing.assert_allclose(J_com @ sol.a + drift, robot.model.gravity.linear, atol=1e-6)
    check_physics(wbc, q, v, ref, sol)


def test_com_position_task_holds_the_com() -> None:
    robot = load_robot("g1")
    wbc = WholeBodyController(robot, WBCConfig(position_task="com"))
    ref = WBCReference.standing(robot, position_task="com")
    data = robot.model.createData()
    np.testing.assert_allclose(ref.p_base_world, pin.centerOfMass(robot.model, data, robot.q_nominal))
    sol = wbc.solve(robot.q_nominal, np.zeros(robot.nv), ref)
    assert sol.success and np.max(np.abs(sol.a)) < 1e-3
    q, v = random_state(robot, np.random.default_rng(4))
    check_physics(wbc, q, v, ref, wbc.solve(q, v, ref))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"dt": 0.0},
        {"mu": -1.0},
        {"f_min": 5.0, "f_max": 1.0},
        {"w_posture": -1.0},
        {"position_task": "hips"},
        {"w_acc_reg": 0.0},
    ],
)
def test_config_is_validated(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        WBCConfig(**kwargs)


def test_unknown_solver_in_config_fails_at_construction() -> None:
    with pytest.raises(ValueError, match="available"):
        WholeBodyController(load_robot("go2"), WBCConfig(solver="nope"))
