"""The shared QP layer (qp/): sign convention, KKT residuals and solver agreement on real MPC and WBC QPs,
and the batched solve (BatchQP + solve_in_parallel) against one ProxQPSolver per problem stream."""

from __future__ import annotations

import numpy as np
import pytest

from qp import BatchProxQP, ProxQPSolver, QPProblem, kkt_residuals, make_solver, solve_batch
from robots import load_robot
from robots.sim import Simulator, constant_command
from wbc import ClassicalController

# --------------------------------------------------------------------------- captured closed-loop QPs


def _capture(robot_name: str, vx: float, duration: float) -> tuple[list[QPProblem], list[tuple[QPProblem, object]]]:
    """WBC problems and (MPC problem, warm start) pairs as solved in a closed loop (the real solvers)."""
    robot = load_robot(robot_name)
    controller = ClassicalController(robot)
    wbc_problems: list[QPProblem] = []
    mpc_problems: list[tuple[QPProblem, object]] = []
    wbc_solve, mpc_solve = controller.wbc.solver.solve, controller.mpc._solver.solve

    def wbc_rec(problem, **kw):
        wbc_problems.append(problem)
        return wbc_solve(problem, **kw)

    def mpc_rec(problem, **kw):
        mpc_problems.append((problem, kw.get("x0")))
        return mpc_solve(problem, **kw)

    controller.wbc.solver.solve = wbc_rec
    controller.mpc._solver.solve = mpc_rec
    Simulator(robot, controller, command=constant_command(vx, 0.0, 0.0)).run(duration)
    return wbc_problems, mpc_problems


@pytest.fixture(scope="module")
def captured() -> dict[str, tuple[list[QPProblem], list]]:
    return {"go2": _capture("go2", 0.5, 0.6), "g1": _capture("g1", 0.3, 0.6)}


# --------------------------------------------------------------------------- sign convention


def test_dual_sign_convention_on_a_problem_solved_by_hand() -> None:
    """min 1/2 |x|^2 - 2 x_0 + 2 x_1 with x_0 <= 1 (a C row, upper side active) and x_1 >= -1 (the box,
    lower side active): x = (1, -1), and stationarity H x + g + C^T z + z_box = 0 gives z = +1 on the
    active upper row bound and z_box_1 = -1 on the active lower box bound, for every backend."""
    problem = QPProblem(
        np.eye(2),
        np.array([-2.0, 2.0]),
        np.zeros((0, 2)),
        np.zeros(0),
        np.array([[1.0, 0.0]]),
        np.array([-np.inf]),
        np.array([1.0]),
        np.array([-10.0, -1.0]),
        np.array([10.0, 10.0]),
    )
    for name in ("proxqp", "daqp", "clarabel"):
        res = make_solver(name).solve(problem)
        assert res.success, name
        np.testing.assert_allclose(res.x, [1.0, -1.0], atol=1e-7, err_msg=name)
        np.testing.assert_allclose(res.z, [1.0], atol=1e-6, err_msg=name)
        np.testing.assert_allclose(res.z_box, [0.0, -1.0], atol=1e-6, err_msg=name)
        kkt = kkt_residuals(problem, res.x, res.y, res.z, res.z_box)
        assert max(kkt) < 1e-6, (name, kkt)
        # The opposite sign breaks stationarity and complementarity by the multipliers' size.
        flipped = kkt_residuals(problem, res.x, res.y, -res.z, -res.z_box)
        assert flipped.dual > 1.0 and flipped.complementarity > 0.9


# --------------------------------------------------------------------------- agreement on real QPs


@pytest.mark.parametrize("robot", ["go2", "g1"])
def test_proxqp_and_daqp_agree_on_captured_mpc_and_wbc_qps(captured, robot) -> None:
    wbc_problems, mpc_problems = captured[robot]
    picks = [("wbc", p) for p in wbc_problems[::40]] + [("mpc", p) for p, _ in mpc_problems[::5]]
    assert len(picks) >= 8
    for kind, problem in picks:
        ref = ProxQPSolver(eps_abs=1e-10, max_iter=1000).solve(problem)
        other = make_solver("daqp").solve(problem)  # dual active set: exact up to rounding
        assert ref.success and other.success, kind
        scale = max(1.0, float(np.max(np.abs(ref.x))))
        np.testing.assert_allclose(other.x, ref.x, atol=1e-5 * scale, err_msg=kind)
        for res in (ref, other):
            kkt = kkt_residuals(problem, res.x, res.y, res.z, res.z_box)
            assert kkt.primal < 1e-6 * scale and kkt.dual < 1e-5 * scale, (kind, kkt)
            assert kkt.complementarity < 1e-5 * scale, (kind, kkt)
        assert problem.objective(other.x) == pytest.approx(problem.objective(ref.x), rel=1e-6, abs=1e-8)


# --------------------------------------------------------------------------- batched == sequential


def _random_qp(rng: np.random.Generator, n: int, n_eq: int, n_in: int) -> QPProblem:
    """A feasible dense QP: x_feas satisfies the equalities and sits inside the row bounds."""
    M = rng.standard_normal((n, n))
    x_feas = rng.standard_normal(n)
    A = rng.standard_normal((n_eq, n))
    C = rng.standard_normal((n_in, n))
    Cx = C @ x_feas
    return QPProblem(
        M @ M.T + 0.1 * np.eye(n),
        rng.standard_normal(n),
        A,
        A @ x_feas,
        C,
        Cx - rng.uniform(0.0, 1.0, n_in),
        Cx + rng.uniform(0.0, 1.0, n_in),
    )


def _assert_same(batched, sequential) -> None:
    for b, s in zip(batched, sequential, strict=True):
        assert b.success == s.success and b.status == s.status and b.iterations == s.iterations
        for u, v in ((b.x, s.x), (b.y, s.y), (b.z, s.z), (b.z_box, s.z_box)):
            np.testing.assert_allclose(u, v, rtol=0.0, atol=1e-9)


@pytest.mark.parametrize("threads", [1, 2])
def test_batched_equals_sequential_on_random_qps_that_change_size(threads) -> None:
    """Streams switch between problem sizes (as a contact switch does) and keep their warm starts."""
    rng = np.random.default_rng(3)
    n_streams, steps = 5, 12
    sizes = [(12, 4, 10), (15, 6, 12)]
    base = [[_random_qp(rng, *sz) for sz in sizes] for _ in range(n_streams)]
    batch = BatchProxQP(n_streams, eps_abs=1e-9, max_iter=100, max_iter_in=100)
    seq = [ProxQPSolver(eps_abs=1e-9, max_iter=100, max_iter_in=100) for _ in range(n_streams)]
    for k in range(steps):
        problems = []
        for i in range(n_streams):
            p = base[i][(k // (2 + i)) % 2]  # stream i switches size every 2 + i steps
            problems.append(p._replace(g=p.g + 0.05 * k * rng.standard_normal(p.g.size)))
        out = solve_batch(problems, batch, num_threads=threads)
        _assert_same(out, [s.solve(p) for s, p in zip(seq, problems, strict=True)])
        assert all(r.success for r in out)
    assert batch.rebuilds == 0


@pytest.mark.parametrize("robot", ["go2", "g1"])
def test_batched_equals_sequential_on_captured_closed_loop_qps(captured, robot) -> None:
    """Four streams replay a closed loop's WBC QPs from different start offsets (different contact
    states per stream; size changes are covered by the random test), with the WBC's solver settings;
    the MPC's box-bounded QPs with their warm starts go through the same call (solved one by one)."""
    wbc_problems, mpc_problems = captured[robot]
    settings = {"max_iter": 20, "max_iter_in": 20}
    offsets = [0, 17, 41, 66]
    batch = BatchProxQP(len(offsets), **settings)
    seq = [ProxQPSolver(**settings) for _ in offsets]
    for k in range(60):
        problems = [wbc_problems[(o + k) % len(wbc_problems)] for o in offsets]
        _assert_same(batch.solve(problems, num_threads=2), [s.solve(p) for s, p in zip(seq, problems, strict=True)])
    mpc_settings = {"eps_abs": 1e-6, "max_iter": 100, "max_iter_in": 100, "warm_start": "given"}
    batch = BatchProxQP(2, eps_infeasible=1e-12, max_cached=32, **mpc_settings)
    seq = [ProxQPSolver(eps_infeasible=1e-12, max_cached=32, **mpc_settings) for _ in range(2)]
    for k in range(len(mpc_problems) - 3):
        pairs = [mpc_problems[k], mpc_problems[k + 3]]
        problems, x0s = [p for p, _ in pairs], [x for _, x in pairs]
        out = batch.solve(problems, x0s=x0s)
        _assert_same(out, [s.solve(p, x0=x) for s, p, x in zip(seq, problems, x0s, strict=True)])


def test_batch_rejects_nonfinite_problems_without_touching_the_others() -> None:
    rng = np.random.default_rng(0)
    good = _random_qp(rng, 10, 3, 8)
    bad = good._replace(g=np.where(np.arange(10) == 2, np.nan, good.g))
    out = BatchProxQP(2).solve([good, bad])
    assert out[0].success and not out[1].success and out[1].status.startswith("nonfinite data: g")
    np.testing.assert_allclose(out[0].x, ProxQPSolver().solve(good).x, atol=1e-12)
    with pytest.raises(ValueError, match="expected 2 problems"):
        BatchProxQP(2).solve([good])
