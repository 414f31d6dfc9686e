"""Feasibility-first (lexicographic) fallback for a failed WBC QP.

A WBC QP fails, almost always, because it is physically infeasible: the held contacts cannot be kept
still within the motor torques and the friction pyramids (README "Failed QPs and non-finite input").
This module answers such a problem with the solution of two defined QPs, both always feasible:

* **Stage 1** (feasibility): ``min 1/2 ||A_c x - b_c||^2 + eps/2 ||x||^2`` subject to the hard
  floating-base dynamics ``A_dyn x = b_dyn`` (6 rows) and all the inequality rows of the problem
  (friction pyramids with ``f_min``, torque limits). Any forces inside the pyramids with ``tau = 0``
  give a dynamically consistent ``a``, so the set is never empty. ``A_c x - b_c`` is the held
  contacts' acceleration error [m/s^2, rad/s^2]: stage 1 finds the smallest one the motors and the
  friction allow (how much the held feet must slip or tip).
* **Stage 2** (tasks): the problem's own cost (the weighted tasks) subject to the same hard rows and the
  contact rows held at stage 1's residual within a band: ``r1 - band <= A_c x - b_c <= r1 + band``.
  Stage 1's solution satisfies these rows, so stage 2 is feasible by construction.

The residual vector at the optimum of a least-squares problem over a convex set is unique, so holding
the rows at ``r1`` (to ``band``) is the lexicographic optimum: the tasks are served only as far as the
contact error is not made larger. ``eps`` keeps stage 1 strictly convex for the active-set solver; it
moves ``r1`` by at most 2e-4 m/s^2 on the captured failing G1 problems (1e-9 against 1e-12), which
stage 2 does not need: it holds the residual stage 1 reached, which is feasible whatever eps was.

The build is separate from the solve (:func:`stage1_problem`, :func:`stage2_problem`), so both QPs can
be inspected and tested without a solver; :func:`solve_lexicographic` runs both and checks each answer
against its hard rows.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from qp import QPProblem, QPResult, QPSolver

__all__ = ["LexicographicResult", "solve_lexicographic", "stage1_problem", "stage2_problem"]


class LexicographicResult(NamedTuple):
    """Outcome of :func:`solve_lexicographic`.

    Attributes:
        x: (n,) stage 2's solution (NaN when ``success`` is False).
        success: both stages solved and their answers meet their hard rows to ``feasibility_tol``.
        residual: (n_c,) stage 1's contact residual ``A_c x1 - b_c`` [m/s^2, rad/s^2].
        slack: ``max |A_c x - b_c|`` at stage 2's solution (inf on failure).
        status: which stage failed and why, or ``"ok"``.
        stage1, stage2: the two QPs; result1, result2: their raw results (None if not reached).
        iterations: sum of both stages' backend iterations; solve_time: both backends' wall time [s].
    """

    x: np.ndarray
    success: bool
    residual: np.ndarray
    slack: float
    status: str
    stage1: QPProblem
    stage2: QPProblem | None
    result1: QPResult | None
    result2: QPResult | None
    iterations: int
    solve_time: float


def _split(problem: QPProblem, n_dyn: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A_dyn (n_dyn, n), b_dyn, A_c (n_eq - n_dyn, n), b_c): the hard dynamics rows and the contact rows."""
    A, b = problem.A_eq, problem.b_eq
    if A.shape[0] < n_dyn:
        raise ValueError(f"expected at least {n_dyn} equality rows (the floating-base dynamics), got {A.shape[0]}")
    return A[:n_dyn], b[:n_dyn], A[n_dyn:], b[n_dyn:]


def stage1_problem(problem: QPProblem, n_dyn: int = 6, eps: float = 1e-9) -> QPProblem:
    """Stage 1 of a WBC problem whose first ``n_dyn`` equality rows are the floating-base dynamics and
    whose other equality rows are the held contacts: ``min 1/2 ||A_c x - b_c||^2 + eps/2 ||x||^2``
    under the dynamics and every inequality row (and box, if any) of ``problem``."""
    A_dyn, b_dyn, A_c, b_c = _split(problem, n_dyn)
    n = problem.H.shape[0]
    H1 = A_c.T @ A_c + eps * np.eye(n)
    return QPProblem(H1, -(A_c.T @ b_c), A_dyn, b_dyn, problem.C, problem.l, problem.u, problem.lb, problem.ub)


def stage2_problem(problem: QPProblem, residual: np.ndarray, band: float, n_dyn: int = 6) -> QPProblem:
    """Stage 2: ``problem``'s cost under the dynamics, its inequality rows and the contact rows held at
    ``b_c + residual`` to within ``band`` (appended as inequality rows after the problem's own)."""
    A_dyn, b_dyn, A_c, b_c = _split(problem, n_dyn)
    target = b_c + residual
    return QPProblem(
        problem.H,
        problem.g,
        A_dyn,
        b_dyn,
        np.vstack([problem.C, A_c]),
        np.concatenate([problem.l, target - band]),
        np.concatenate([problem.u, target + band]),
        problem.lb,
        problem.ub,
    )


def solve_lexicographic(
    problem: QPProblem,
    solver: QPSolver,
    *,
    n_dyn: int = 6,
    eps: tuple[float, ...] = (1e-9, 1e-7, 1e-5),
    band: float = 1e-4,
    stage2_regs: tuple[float, ...] = (0.0, 1e-4, 1e-3, 1e-2),
    feasibility_tol: float = 1e-5,
) -> LexicographicResult:
    """Both stages with ``solver`` (an exact active-set backend such as DAQP is meant; it must not carry
    warm starts from other problems). Each stage's answer is checked against its own hard rows; a stage
    that fails or breaks them by more than ``feasibility_tol`` gives ``success=False``.

    ``eps``: stage 1 is tried with each regularisation in turn until one solves and meets its rows. The
    smallest moves stage 1's residual least; with forces of several body weights (a deliberately
    infeasible f_min in the tests) the active-set solver meets the rows only to 1e-5 N there, and 1e-7
    meets them to 1e-7 (the residual moves by far less than a physical slack: they are 1 .. 2000 m/s^2).

    ``band`` [m/s^2, rad/s^2]: how far stage 2 may move a contact row from stage 1's residual (it must be
    above the solver's tolerance, or stage 2's rows are degenerate, and well below any physical slack).

    ``stage2_regs``: stage 2 is tried with ``H + reg I`` for each reg in turn until one solves and meets
    its rows. The WBC cost regularises the forces by only ``w_force_reg`` (1e-8), and the active-set
    solver, which factorises H, then stops with "not found" or a 1e-4 violation on about a quarter of
    the captured failing G1 problems; 1e-4 .. 1e-2 (a damping of a and f, below the posture weight)
    solves every one of them (tests/test_wbc_fallback.py). The reg that was used is in ``status``.
    """
    _, _, A_c, b_c = _split(problem, n_dyn)
    n = problem.H.shape[0]
    nan_x = np.full(n, np.nan)
    iters, t = 0, 0.0
    for e in eps:
        p1 = stage1_problem(problem, n_dyn, e)
        r1 = solver.solve(p1)
        iters, t = iters + max(r1.iterations, 0), t + r1.solve_time
        if r1.success and p1.max_violation(r1.x) <= feasibility_tol:
            break
    else:
        return LexicographicResult(
            nan_x, False, np.full(A_c.shape[0], np.nan), np.inf, f"stage 1 failed: {r1.status}", p1, None, r1, None,
            iters, t,
        )  # fmt: skip
    residual = A_c @ r1.x - b_c
    base = stage2_problem(problem, residual, band, n_dyn)
    p2, r2 = base, None
    for reg in stage2_regs:
        p2 = base if reg == 0.0 else base._replace(H=base.H + reg * np.eye(n))
        r2 = solver.solve(p2)
        iters, t = iters + max(r2.iterations, 0), t + r2.solve_time
        if r2.success and p2.max_violation(r2.x) <= feasibility_tol:
            slack = float(np.max(np.abs(A_c @ r2.x - b_c), initial=0.0))
            return LexicographicResult(
                r2.x, True, residual, slack, f"ok (stage 1 eps {e:g}, stage 2 reg {reg:g})", p1, p2, r1, r2, iters, t
            )
    status = f"stage 2 failed: {r2.status if r2 is not None else 'not run'}"
    return LexicographicResult(nan_x, False, residual, np.inf, status, p1, p2, r1, r2, iters, t)
