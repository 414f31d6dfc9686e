"""The feasibility-first (lexicographic) fallback of a failed WBC QP (:mod:`wbc.fallback`).

Real problems and solvers: 34 primary G1 WBC QPs that failed in ``benchmarks/qp_failures.py --robot g1``
(seed 0, captured from its episodes 0-21, every fourth failure; ``tests/data/g1_failed_wbc_qps.npz``:
H, g, A (6 dynamics rows, then the held contact rows), b, C (friction pyramids with f_min, then the
torque-limit rows), l, u), and an infeasible WBC problem built on each robot. Checked: each stage's
hard rows and KKT conditions, the lexicographic order (stage 1's contact error is the smallest the
limits allow, stage 2 keeps it and lowers the task cost), and on the full controller the answer's
dynamics (Pinocchio's ABA), torque limits, friction pyramids and the reported slack.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from robots.model import contact_forces_fext
from wbc.fallback import solve_lexicographic, stage1_problem, stage2_problem
from wbc.qp import QPProblem, kkt_residuals, make_solver
from wbc.whole_body import WBCConfig, WBCReference, WholeBodyController

DATA = Path(__file__).parent / "data" / "g1_failed_wbc_qps.npz"
TOL = 1e-5  # WBCConfig.feasibility_tol


def captured() -> list[QPProblem]:
    d = np.load(DATA)
    return [QPProblem(*[d[f"{i}_{k}"] for k in "H g A b C l u".split()]) for i in range(int(d["n"]))]


PROBLEMS = captured()


def _kkt_ok(problem: QPProblem, res) -> None:
    """Stationarity relative to the data's scale, complementarity relative to the multipliers' (a large
    multiplier times a row's 1e-8 distance from its bound is a solver tolerance, not a wrong active set)."""
    kkt = kkt_residuals(problem, res.x, res.y, res.z)
    scale = max(1.0, float(np.max(np.abs(problem.H))), float(np.max(np.abs(problem.g))))
    z_scale = max(1.0, float(np.max(np.abs(res.z), initial=0.0)))
    assert kkt.primal <= TOL and kkt.dual <= 1e-6 * scale and kkt.complementarity <= TOL * z_scale, kkt


def test_captured_problems_are_infeasible_as_posed() -> None:
    """The primary QPs really have no solution (DAQP, exact active set, agrees with ProxQP on all but a
    few: those are the iteration-limit failures)."""
    daqp = make_solver("daqp")
    infeasible = sum(not (r := daqp.solve(p)).success or p.max_violation(r.x) > TOL for p in PROBLEMS)
    assert infeasible >= len(PROBLEMS) - 3


@pytest.mark.parametrize("i", range(len(PROBLEMS)))
def test_lexicographic_answer_meets_the_hard_rows_and_the_stage_order(i: int) -> None:
    problem = PROBLEMS[i]
    solver = make_solver("daqp")
    lex = solve_lexicographic(problem, solver)
    assert lex.success, lex.status
    x = lex.x
    A_dyn, b_dyn, A_c, b_c = problem.A_eq[:6], problem.b_eq[:6], problem.A_eq[6:], problem.b_eq[6:]
    # Hard rows of the WBC problem, exactly as posed: floating-base dynamics, friction pyramids with
    # f_min and torque limits (all of C).
    assert np.max(np.abs(A_dyn @ x - b_dyn)) <= TOL
    Cx = problem.C @ x
    assert np.all(Cx >= problem.l - TOL) and np.all(Cx <= problem.u + TOL)
    # Each stage solved to optimality (KKT of the problem it solved).
    _kkt_ok(lex.stage1, lex.result1)
    _kkt_ok(lex.stage2, lex.result2)
    # Stage 2 keeps stage 1's contact residual (to the band) ...
    r = A_c @ x - b_c
    assert np.max(np.abs(r - lex.residual)) <= 1e-4 + TOL
    np.testing.assert_allclose(lex.slack, np.max(np.abs(r)), rtol=0, atol=1e-12)
    # ... and serves the tasks at least as well as stage 1's own point (which is feasible for stage 2).
    x1 = lex.result1.x
    assert problem.objective(x) <= problem.objective(x1) + 1e-9 * max(1.0, abs(problem.objective(x1)))


@pytest.mark.parametrize("i", range(0, len(PROBLEMS), 5))
def test_stage1_error_is_no_larger_than_the_weighted_relaxation(i: int) -> None:
    """The weighted relaxation (contact rows as a 1e4 cost beside the tasks, WBCConfig.relaxed_fallback)
    is feasible for stage 1, so it cannot leave a smaller contact error than stage 1's optimum."""
    problem = PROBLEMS[i]
    daqp = make_solver("daqp")
    A_c, b_c = problem.A_eq[6:], problem.b_eq[6:]
    W = 1e4 * A_c.T
    relaxed = QPProblem(problem.H + W @ A_c, problem.g - W @ b_c, problem.A_eq[:6], problem.b_eq[:6], *problem[4:7])
    rr = daqp.solve(relaxed)
    assert rr.success and relaxed.max_violation(rr.x) <= TOL
    p1 = stage1_problem(problem)
    r1 = daqp.solve(p1)
    assert r1.success
    err1 = float(np.sum((A_c @ r1.x - b_c) ** 2))
    err_relaxed = float(np.sum((A_c @ rr.x - b_c) ** 2))
    assert err1 <= err_relaxed * (1 + 1e-6) + 1e-9


def test_stage2_is_feasible_by_construction() -> None:
    """Stage 1's point satisfies every row of stage 2 (the band is around its own residual)."""
    problem = PROBLEMS[0]
    r1 = make_solver("daqp").solve(stage1_problem(problem))
    residual = problem.A_eq[6:] @ r1.x - problem.b_eq[6:]
    p2 = stage2_problem(problem, residual, band=1e-4)
    assert p2.max_violation(r1.x) <= TOL
    assert p2.C.shape[0] == problem.C.shape[0] + residual.size


def test_stage_problems_reject_a_problem_without_the_dynamics_rows() -> None:
    p = PROBLEMS[0]
    with pytest.raises(ValueError, match="equality rows"):
        stage1_problem(p._replace(A_eq=p.A_eq[:3], b_eq=p.b_eq[:3]))


def _check_wbc_answer(wbc: WholeBodyController, q: np.ndarray, v: np.ndarray, ref: WBCReference, sol) -> None:
    """Dynamics (ABA with the answer's torques and forces gives back its a), torque limits before any
    clipping, friction pyramids with f_min, and the slack against Pinocchio's contact accelerations."""
    robot, model, cfg = wbc.robot, wbc.robot.model, wbc.config
    data = model.createData()
    contacts = wbc.contact_set(ref.stance)
    contacts.update(wbc.state)
    nv = robot.nv
    a, f = sol.qp.x[:nv], sol.qp.x[nv:]
    tau_qp = wbc.state.M[6:] @ a + wbc.state.h[6:] - contacts.Jc[:, 6:].T @ f
    assert np.all(np.abs(tau_qp) <= wbc.tau_max + TOL)
    np.testing.assert_allclose(sol.tau, np.clip(tau_qp, -wbc.tau_max, wbc.tau_max), atol=1e-9)
    fs = sol.f_world[ref.stance]
    assert np.all(fs[:, 2] >= cfg.f_min - TOL)
    assert np.all(np.abs(fs[:, :2]) <= cfg.mu * fs[:, 2:3] + TOL)
    pin.framesForwardKinematics(model, data, q)
    fext = contact_forces_fext(robot, data, sol.f_world)
    a_fd = pin.aba(model, data, q, v, np.concatenate([np.zeros(6), sol.tau]), fext)
    np.testing.assert_allclose(a_fd, sol.a, atol=1e-6 * max(1.0, np.max(np.abs(sol.a))))
    pin.forwardKinematics(model, data, q, v, a)
    pin.updateFramePlacements(model, data)
    residual = 0.0
    for fid, rows in contacts.held:
        acc = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL_WORLD_ALIGNED).vector[:rows]
        vel = pin.getFrameVelocity(model, data, fid, pin.LOCAL_WORLD_ALIGNED).vector[:rows]
        residual = max(residual, float(np.max(np.abs(acc + cfg.contact_kd * vel))))
    np.testing.assert_allclose(sol.slack, residual, rtol=1e-6, atol=1e-9)


def test_wbc_answers_an_infeasible_problem_lexicographically(robot) -> None:
    """Normal forces of 3 body weights per contact point with the feet held need torques beyond the
    limits: the primary QP and the weighted relaxation (slack above 1 m/s^2) are not used; the WBC with
    ``lexicographic_fallback`` answers with the two-stage QP, whose answer is physically consistent;
    without it (the default; the G1 profile turns it on), the static torques follow (no previous solution)."""
    f_min = 3.0 * robot.mass * 9.81
    rng = np.random.default_rng(3)
    q = pin.integrate(robot.model, robot.q_nominal, 0.02 * rng.standard_normal(robot.nv))
    v = 0.1 * rng.standard_normal(robot.nv)
    ref = WBCReference.standing(robot)
    wbc = WholeBodyController(robot, WBCConfig(f_min=f_min, lexicographic_fallback=True))
    sol = wbc.solve(q, v, ref)
    assert sol.relaxed and not sol.success and sol.status.startswith("lexicographic"), sol.status
    assert "relaxed QP slack" in sol.status  # the weighted relaxation came first and was rejected
    assert sol.slack > wbc.config.relaxed_max_slack
    _check_wbc_answer(wbc, q, v, ref, sol)
    plain = WholeBodyController(robot, WBCConfig(f_min=f_min)).solve(q, v, ref)
    assert not plain.success and not plain.relaxed and plain.slack == np.inf


def test_the_g1_profile_turns_the_fallback_on_and_the_go2_keeps_the_previous_torques() -> None:
    from robots import load_robot
    from wbc import default_classical_config

    assert default_classical_config(load_robot("g1")).wbc.lexicographic_fallback
    assert not default_classical_config(load_robot("go2")).wbc.lexicographic_fallback
