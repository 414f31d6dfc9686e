"""NaN/inf safety of the classical controller, the MPC and the WBC, and the WBC's relaxed fallback QP.

Real models and solvers. A NaN or inf anywhere a controller reads (command, base orientation, body
velocity, ...) must give a finite, within-limit command at once and be counted, and it must never reach
ProxQP (which iterates on NaN data until its iteration limits: ~30 s per MPC solve before this guard).
When the WBC QP has no solution, the relaxed QP (contact no-acceleration rows as a heavy least-squares
task) must meet the dynamics, torque limits and friction pyramids, with its slack measured exactly.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from mpc import ConvexMPC, MPCConfig, SRBModel
from robots.actuator import apply_actuator_law
from robots.model import contact_forces_fext
from robots.sim import Simulator
from wbc import ClassicalController
from wbc.qp import NONFINITE_STATUS, QPProblem, kkt_residuals, make_solver
from wbc.whole_body import WBCConfig, WBCReference, WholeBodyController

TOL = 1e-6

CORRUPTIONS = {
    "command_vx_nan": lambda s: setattr(s, "command", np.array([np.nan, 0.0, 0.0])),
    "command_inf": lambda s: setattr(s, "command", np.array([0.5, np.inf, 0.0])),
    "quaternion_nan": lambda s: setattr(s, "quat_base_wxyz", np.array([np.nan, 0.0, 0.0, 0.0])),
    "quaternion_zero": lambda s: setattr(s, "quat_base_wxyz", np.zeros(4)),
    "rotation_nan": lambda s: setattr(s, "R_world_base", np.full((3, 3), np.nan)),
    "v_body_inf": lambda s: setattr(s, "v_base_body", np.array([np.inf, 0.0, 0.0])),
    "w_world_nan": lambda s: setattr(s, "w_base_world", np.array([0.0, np.nan, 0.0])),
    "qd_joints_inf": lambda s: s.qd_joints.__setitem__(0, -np.inf),
}


def assert_safe(robot, cmd, state) -> None:
    """The command is finite and its torques at the (true) state are within the limits."""
    cmd.validate(robot.nj)
    assert np.all(np.abs(cmd.tau_ff) <= robot.limits.tau_max)
    tau = apply_actuator_law(cmd, state.q_joints, state.qd_joints, robot.limits.tau_max)
    assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= robot.limits.tau_max)


@pytest.mark.parametrize("corruption", list(CORRUPTIONS))
def test_nonfinite_inputs_give_a_damped_stand_and_are_counted(robot, corruption: str) -> None:
    """Every MPC period of the first 13 calls (MPC every 6) sees the corrupted state once: the call
    returns the damped stand, the counters rise by one, and the next good state is controlled again
    (the velocity filters of the G1 config and the MPC did not take the NaN in)."""
    controller = ClassicalController(robot)
    sim = Simulator(robot, controller)
    good = sim.observe()
    controller.reset(good)
    dt = controller.control_dt
    for k in range(13):
        state = sim.observe()
        state.command = np.array([0.3, 0.0, 0.0])
        if k in (0, 6, 12):  # the MPC steps
            CORRUPTIONS[corruption](state)
            before = controller.info()
            cmd = controller.compute(state, k * dt)
            after = controller.info()
            assert after["nonfinite_inputs"] == before["nonfinite_inputs"] + 1
            assert after["wbc_failures"] == before["wbc_failures"] + 1
            assert after["mpc_solves"] == before["mpc_solves"]  # no problem was built
            np.testing.assert_array_equal(cmd.q_des, robot.q_joints_nominal)
            assert_safe(robot, cmd, good)
        else:
            cmd = controller.compute(state, k * dt)
            assert_safe(robot, cmd, good)
    info = controller.info()
    assert info["nonfinite_inputs"] == 3 and info["mpc_failures"] == 0
    assert info["qp_failures"] == 3  # the three damped stands; every solve on the good states succeeded
    assert np.all(np.isfinite(controller._a_wbc))


def test_nonfinite_time_is_counted(go2) -> None:
    controller = ClassicalController(go2)
    state = Simulator(go2, controller).observe()
    controller.reset(state)
    assert_safe(go2, controller.compute(state, float("nan")), state)
    assert controller.info()["nonfinite_inputs"] == 1


def standing_problem(robot) -> QPProblem:
    sol = WholeBodyController(robot).solve(robot.q_nominal, np.zeros(robot.nv), WBCReference.standing(robot))
    assert sol.success, sol.status
    return sol.problem


@pytest.mark.parametrize("field", ["H", "g", "A_eq", "b_eq", "C", "l", "u"])
@pytest.mark.parametrize("solver", ["proxqp", "daqp"])
def test_solver_guard_rejects_nonfinite_data_without_calling_the_solver(go2, field: str, solver: str) -> None:
    """A warm ProxQP solver is left untouched (a call that failed would have dropped it from the cache);
    l = +inf and u = -inf are rejected too, while the -inf / +inf of a missing side are not."""
    problem = standing_problem(go2)
    backend = make_solver(solver)
    assert backend.solve(problem).success
    cached = dict(getattr(backend, "_cache", {}))
    arrays = problem._asdict()
    bad = arrays[field].copy()
    bad.flat[-1] = {"l": np.inf, "u": -np.inf}.get(field, np.nan)
    corrupted = problem._replace(**{field: bad})
    assert corrupted.nonfinite() == field
    res = backend.solve(corrupted)
    assert not res.success and res.status.startswith(NONFINITE_STATUS) and field in res.status
    assert res.iterations == 0 and res.solve_time == 0.0
    assert getattr(backend, "_cache", {}) == cached
    assert problem.nonfinite() == ""  # the infinite sides of the friction rows are allowed


def test_mpc_rejects_nonfinite_inputs_and_data_before_proxqp(go2) -> None:
    """NaN in the state, the reference or the lever arms: no problem is built; NaN in a built problem:
    ProxQP is not called (its cache keeps only the good problem's solver). The fallback forces are the
    previous solution shifted, on the stance contacts, finite."""
    srb = SRBModel.from_robot(go2)
    cfg = MPCConfig.for_robot(go2)
    mpc = ConvexMPC(srb, cfg, 4)
    N = cfg.horizon
    x0 = np.zeros(13)
    x0[5], x0[12] = 0.3, 9.81
    x_ref = np.tile(x0, (N, 1))
    plan = np.ones((N, 4), dtype=bool)
    p = np.array([[0.2, 0.15, 0.0], [0.2, -0.15, 0.0], [-0.2, 0.15, 0.0], [-0.2, -0.15, 0.0]])
    ok = mpc.solve(x0, x_ref, plan, p)
    assert ok.success
    np.testing.assert_allclose(ok.f_world_now[:, 2].sum(), srb.mass * 9.81, rtol=1e-3)
    n_cached = len(mpc._solver._cache)
    for name, args in {
        "x0": (np.where(np.arange(13) == 2, np.nan, x0), x_ref, plan, p),
        "x_ref": (x0, np.where(np.arange(13) == 9, np.inf, x_ref), plan, p),
        "p_contact_world": (x0, x_ref, plan, np.where(p == 0.0, np.nan, p)),
    }.items():
        sol = mpc.solve(*args)
        assert not sol.success and sol.status == f"nonfinite_inputs: {name}"
        assert np.all(np.isfinite(sol.forces_world)) and sol.iterations == 0
        np.testing.assert_array_equal(sol.f_world_now, ok.forces_world[1])
    qp = mpc.build(x0, x_ref, plan, p)
    g = qp.g.copy()
    g[0] = np.nan
    sol = mpc.solve_qp(qp._replace(g=g))
    assert not sol.success and sol.status == "nonfinite_data: g" and sol.iterations == 0
    assert np.all(np.isfinite(sol.forces_world))
    assert len(mpc._solver._cache) == n_cached


def check_relaxed(
    wbc: WholeBodyController, q: np.ndarray, v: np.ndarray, ref: WBCReference, sol, min_slack: float = 1e-3
) -> None:
    """Dynamics (pin.aba with the contact forces), torque limits (before clipping), friction pyramids,
    the reported slack against the contact accelerations from Pinocchio, and the relaxed QP's KKT."""
    robot, model = wbc.robot, wbc.robot.model
    cfg = wbc.config
    data = model.createData()
    assert sol.relaxed and not sol.success, sol.status
    assert "relaxed" in sol.status and "QP failed" in sol.status
    problem, res = sol.problem, sol.qp
    x = res.x
    # Hard rows of the relaxed QP: floating-base dynamics, friction pyramid, torque limits.
    assert problem.max_violation(x) < TOL
    nv = robot.nv
    contacts = wbc.contact_set(ref.stance)
    tau_qp = problem.C[-robot.nj :] @ x + wbc.state.h[6:]  # TorqueLimits rows: M_j a - Jc_j^T f = tau - h_j
    assert np.all(np.abs(tau_qp) <= wbc.tau_max + TOL)
    np.testing.assert_allclose(sol.tau, np.clip(tau_qp, -wbc.tau_max, wbc.tau_max), atol=1e-9)
    fs = sol.f_world[ref.stance]
    assert np.all(fs[:, 2] >= cfg.f_min - TOL) and np.all(fs[:, 2] <= cfg.f_max + TOL)
    assert np.all(np.abs(fs[:, :2]) <= cfg.mu * fs[:, 2:3] + TOL)
    # Dynamics: aba with the recovered torques and forces gives back a.
    pin.framesForwardKinematics(model, data, q)
    fext = contact_forces_fext(robot, data, sol.f_world)
    a_fd = pin.aba(model, data, q, v, np.concatenate([np.zeros(6), sol.tau]), fext)
    np.testing.assert_allclose(a_fd, sol.a, atol=1e-6 * max(1.0, np.max(np.abs(sol.a))))
    # The slack is the held contacts' residual J a + Jdot v + kd J v, measured with Pinocchio.
    pin.forwardKinematics(model, data, q, v, x[:nv])
    pin.updateFramePlacements(model, data)
    residual = 0.0
    for fid, rows in contacts.held:
        acc = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL_WORLD_ALIGNED).vector[:rows]
        vel = pin.getFrameVelocity(model, data, fid, pin.LOCAL_WORLD_ALIGNED).vector[:rows]
        residual = max(residual, float(np.max(np.abs(acc + cfg.contact_kd * vel))))
    assert sol.slack > min_slack  # the primary QP had no solution: the contacts cannot all be held
    np.testing.assert_allclose(sol.slack, residual, rtol=1e-6, atol=1e-9)
    kkt = kkt_residuals(problem, x, res.y, res.z)
    scale = max(1.0, float(np.max(np.abs(problem.g))), float(np.max(np.abs(problem.H))))
    assert kkt.primal < TOL and kkt.dual < TOL * scale and kkt.complementarity < TOL * scale, kkt


def test_relaxed_qp_answers_an_infeasible_wbc_problem(robot) -> None:
    """Normal forces of at least 3 body weights per contact point, with the feet held, need joint torques
    beyond the limits: the primary QP is infeasible; the relaxed QP keeps the dynamics, limits and
    pyramids and lets the held contacts accelerate, by the reported slack."""
    f_min = 3.0 * robot.mass * 9.81
    wbc = WholeBodyController(robot, WBCConfig(f_min=f_min, relaxed_max_slack=np.inf))
    rng = np.random.default_rng(3)
    q = pin.integrate(robot.model, robot.q_nominal, 0.02 * rng.standard_normal(robot.nv))
    v = 0.1 * rng.standard_normal(robot.nv)
    ref = WBCReference.standing(robot)
    sol = wbc.solve(q, v, ref)
    check_relaxed(wbc, q, v, ref, sol)
    # Without the relaxed QP the same problem falls back to the static torques (no previous solution), and
    # so it does with the default relaxed_max_slack when the two-stage fallback is off (tests/
    # test_wbc_fallback.py has it on): the slack is far above the limit (the feet would have to accelerate).
    off = dict(f_min=f_min, lexicographic_fallback=False)
    for cfg in (WBCConfig(**off, relaxed_fallback=False), WBCConfig(**off)):
        plain = WholeBodyController(robot, cfg).solve(q, v, ref)
        assert not plain.success and not plain.relaxed and plain.slack == np.inf
        assert np.all(np.abs(plain.tau) <= wbc.tau_max)
    assert sol.slack > WBCConfig().relaxed_max_slack and "relaxed QP slack" in plain.status


def test_relaxed_qp_answers_a_barely_infeasible_problem(go2) -> None:
    """f_min a little above what the torque limits allow at rest: the relaxed solution's slack is small,
    under the default relaxed_max_slack, so it is used (by default)."""
    q, v, ref = go2.q_nominal, np.zeros(go2.nv), WBCReference.standing(go2)
    lo, hi = 0.0, 3.0 * go2.mass * 9.81
    for _ in range(30):  # bisect the largest feasible f_min
        mid = 0.5 * (lo + hi)
        ok = WholeBodyController(go2, WBCConfig(f_min=mid, relaxed_fallback=False)).solve(q, v, ref).success
        lo, hi = (mid, hi) if ok else (lo, mid)
    wbc = WholeBodyController(go2, WBCConfig(f_min=hi + 0.05))  # 0.05 N above the feasible limit
    sol = wbc.solve(q, v, ref)
    check_relaxed(wbc, q, v, ref, sol, min_slack=0.0)
    assert 0.0 < sol.slack <= wbc.config.relaxed_max_slack


def test_relaxed_qp_is_not_used_when_the_primary_succeeds(go2) -> None:
    wbc = WholeBodyController(go2)
    sol = wbc.solve(go2.q_nominal, np.zeros(go2.nv), WBCReference.standing(go2))
    assert sol.success and not sol.relaxed and sol.slack == 0.0 and "relaxed" not in sol.status


STAND_CORRUPTIONS = {
    "quaternion_nan": lambda s: setattr(s, "quat_base_wxyz", np.array([np.nan, 0.0, 0.0, 0.0])),
    "quaternion_inf": lambda s: setattr(s, "quat_base_wxyz", np.array([np.inf, 0.0, 0.0, 0.0])),
    "quaternion_zero": lambda s: setattr(s, "quat_base_wxyz", np.zeros(4)),
    "p_base_nan": lambda s: setattr(s, "p_base_world", np.array([0.0, np.nan, 0.3])),
    "q_joints_nan": lambda s: s.q_joints.__setitem__(0, np.nan),
    "qd_joints_inf": lambda s: s.qd_joints.__setitem__(0, np.inf),
}


@pytest.mark.parametrize("corruption", list(STAND_CORRUPTIONS))
def test_stand_controller_never_raises_on_nonfinite_input(robot, corruption: str) -> None:
    """A corrupted base pose gives the damped stand (nominal pose gravity torques within the limits,
    twice the default kd), counted; the next good state gets the same command as a fresh controller's.
    Corrupted joint angles or velocities are not read: the command equals the good state's."""
    from wbc import StandController

    controller = StandController(robot)
    good = Simulator(robot, controller).observe()
    reference = StandController(robot).compute(good, 0.0)
    bad = Simulator(robot, controller).observe()
    STAND_CORRUPTIONS[corruption](bad)
    cmd = controller.compute(bad, 0.0)
    assert_safe(robot, cmd, good)
    pose_bad = corruption.startswith(("quaternion", "p_base"))
    assert controller.info()["nonfinite_inputs"] == int(pose_bad)
    if pose_bad:
        np.testing.assert_array_equal(cmd.kd, 2.0 * robot.kd_default)
        tau_nominal = StandController(robot).compute(Simulator(robot, controller).observe(), 0.0).tau_ff
        np.testing.assert_allclose(
            cmd.tau_ff, np.clip(tau_nominal, -robot.limits.tau_max, robot.limits.tau_max), atol=1e-6
        )
    else:
        np.testing.assert_array_equal(cmd.tau_ff, reference.tau_ff)
    after = controller.compute(good, 0.0)
    np.testing.assert_array_equal(after.tau_ff, reference.tau_ff)
    np.testing.assert_array_equal(after.kd, reference.kd)


def test_torque_relaxed_qp_holds_the_contacts_and_exceeds_only_the_torque_limits(go2) -> None:
    """The same infeasible problem (3 body weights per contact point) with ``w_torque_slack``: the contact
    relaxation is rejected (its slack is far above 1 m/s^2), the soft-torque QP answers. Its dynamics,
    held contacts and pyramids hold exactly; its slack is the torque beyond the limits, and the command
    is the QP's torque clipped to the limits (as the actuator would)."""
    robot = go2
    f_min = 3.0 * robot.mass * 9.81
    wbc = WholeBodyController(robot, WBCConfig(f_min=f_min, w_torque_slack=100.0))
    q, v, ref = robot.q_nominal, np.zeros(robot.nv), WBCReference.standing(robot)
    sol = wbc.solve(q, v, ref)
    assert sol.relaxed and not sol.success and sol.status.startswith("torque-relaxed"), sol.status
    assert "relaxed QP slack" in sol.status  # the contact relaxation came first and was rejected
    problem, x = sol.problem, sol.qp.x
    assert problem.max_violation(x) < TOL  # dynamics, held contacts, pyramids, tau - s within limits
    nx = x.size - robot.nj
    xa, s = x[:nx], x[nx:]
    tau_qp = problem.C[-robot.nj :, :nx] @ xa + wbc.state.h[6:]
    excess = tau_qp - np.clip(tau_qp, -wbc.tau_max, wbc.tau_max)
    assert np.max(np.abs(excess)) > 1.0  # the limits bind: the problem was infeasible
    np.testing.assert_allclose(s, excess, atol=1e-5)  # min ||s||^2: s is exactly the excess
    np.testing.assert_allclose(sol.tau, np.clip(tau_qp, -wbc.tau_max, wbc.tau_max), atol=1e-9)
    fs = sol.f_world[ref.stance]
    assert np.all(fs[:, 2] >= f_min - TOL)
    assert np.all(np.abs(fs[:, :2]) <= wbc.config.mu * fs[:, 2:3] + TOL)
    # Off by default (and with the two-stage fallback off): the same problem falls back (static torques).
    plain = WholeBodyController(robot, WBCConfig(f_min=f_min, lexicographic_fallback=False)).solve(q, v, ref)
    assert not plain.relaxed and plain.slack == np.inf
