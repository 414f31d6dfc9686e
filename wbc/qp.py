"""WBC QP assembly: tasks + constraints -> :class:`qp.QPProblem`.

The problem, result and solver types live in the shared QP layer (:mod:`qp`, below the MPC and the WBC)
and are re-exported here for existing imports; its dual-sign convention: stationarity
``H x + g + A_eq^T y + C^T z = 0``, ``z > 0`` on an active upper bound, ``z < 0`` on an active lower bound.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from qp import (
    NONFINITE_STATUS,
    KKTResiduals,
    ProxQPSolver,
    QPProblem,
    QPResult,
    QPSolver,
    QpsolversSolver,
    available_solvers,
    kkt_residuals,
    make_solver,
)
from wbc.constraints import Constraint, ContactSet, EqualityTerm, InequalityTerm
from wbc.tasks import Task, WBCState

__all__ = [
    "NONFINITE_STATUS",
    "KKTResiduals",
    "ProxQPSolver",
    "QPProblem",
    "QPResult",
    "QPSolver",
    "QpsolversSolver",
    "available_solvers",
    "build_qp",
    "kkt_residuals",
    "make_solver",
]


def build_qp(tasks: list[Task], constraints: list[Constraint], state: WBCState, contacts: ContactSet) -> QPProblem:
    """Sum the weighted tasks into (H, g) and stack the constraints, for x = [a (nv), f (3 ns)].

    ``H = sum_i w_i A_i^T A_i`` and ``g = -sum_i w_i A_i^T b_i`` per block (tasks never couple a and f).
    ``contacts.update(state)`` must have been called for this state.
    """
    nv, nf = contacts.nv, contacts.nf
    n = nv + nf
    rows: dict[str, list[np.ndarray]] = {"a": [], "f": []}
    rhs: dict[str, list[np.ndarray]] = {"a": [], "f": []}
    weights: dict[str, list[tuple[float, int]]] = {"a": [], "f": []}
    for task in tasks:
        if task.weight == 0.0 or (task.block == "f" and nf == 0):
            continue
        A, b = task.compute(state, contacts)
        rows[task.block].append(A)
        rhs[task.block].append(b)
        weights[task.block].append((task.weight, len(b)))
    H = np.zeros((n, n))
    g = np.zeros(n)
    for block, sl in (("a", slice(0, nv)), ("f", slice(nv, n))):
        if rows[block]:
            A = np.concatenate(rows[block])
            # One weighted product for all tasks of the block: fewer small numpy calls than scaling each.
            WAt = A.T * _row_weights(tuple(weights[block]))
            H[sl, sl] = WAt @ A
            g[sl] = -(WAt @ np.concatenate(rhs[block]))
    eqs: list[EqualityTerm] = []
    ins: list[InequalityTerm] = []
    for c in constraints:
        term = c.compute(state, contacts)
        (eqs if isinstance(term, EqualityTerm) else ins).append(term)
    if eqs:
        A_eq, b_eq = np.concatenate([e.A for e in eqs]), np.concatenate([e.b for e in eqs])
    else:
        A_eq, b_eq = np.zeros((0, n)), np.zeros(0)
    if ins:
        C = np.concatenate([i.C for i in ins])
        l, u = np.concatenate([i.l for i in ins]), np.concatenate([i.u for i in ins])
    else:
        C, l, u = np.zeros((0, n)), np.zeros(0), np.zeros(0)
    return QPProblem(H, g, A_eq, b_eq, C, l, u)


@lru_cache(maxsize=256)
def _row_weights(weights: tuple[tuple[float, int], ...]) -> np.ndarray:
    """(rows,) read-only weight per task row from ((weight, rows), ...) (a few layouts recur every step)."""
    w = np.array([wt for wt, k in weights for _ in range(k)], dtype=float)
    w.setflags(write=False)
    return w
