"""QP assembly (tasks + constraints -> :class:`QPProblem`) and the solver layer.

The problem is the proxsuite dense form::

    minimise 1/2 x^T H x + g^T x   s.t.   A_eq x = b_eq,   l <= C x <= u

Duals follow proxsuite's convention (also used for every backend here): stationarity
``H x + g + A_eq^T y + C^T z = 0``, ``z > 0`` on an active upper bound, ``z < 0`` on an active lower bound.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np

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


class QPProblem(NamedTuple):
    """Dense QP: H (n, n) symmetric PSD, g (n,), A_eq (n_eq, n), b_eq (n_eq,), C (n_in, n), l, u (n_in,)."""

    H: np.ndarray
    g: np.ndarray
    A_eq: np.ndarray
    b_eq: np.ndarray
    C: np.ndarray
    l: np.ndarray
    u: np.ndarray

    @property
    def dims(self) -> tuple[int, int, int]:
        """(n, n_eq, n_in)."""
        return self.H.shape[0], self.A_eq.shape[0], self.C.shape[0]

    def objective(self, x: np.ndarray) -> float:
        """1/2 x^T H x + g^T x."""
        return float(0.5 * x @ self.H @ x + self.g @ x)

    def nonfinite(self) -> str:
        """Empty when the data are usable by a solver, else the names of the offending arrays.

        H, g, A_eq, b_eq and C must be finite; l and u may hold -inf / +inf (a missing side) but no NaN,
        no ``l = +inf`` and no ``u = -inf``. One sum per array: NaN or inf anywhere makes it non-finite
        (and overflow of huge finite entries is caught too), far cheaper than ``np.isfinite``.
        """
        bad = [n for n, a in zip("H g A_eq b_eq C".split(), self[:5], strict=True) if not math.isfinite(a.sum())]
        with np.errstate(invalid="ignore"):  # -inf + inf = NaN is what is being looked for
            sl, su = float(self.l.sum()), float(self.u.sum())
        if math.isnan(sl) or sl == math.inf:
            bad.append("l")
        if math.isnan(su) or su == -math.inf:
            bad.append("u")
        return ", ".join(bad)

    def max_violation(self, x: np.ndarray) -> float:
        """Largest equality or bound violation of x (inf when x is not finite)."""
        if not math.isfinite(x.sum()):
            return math.inf
        viol = 0.0
        if self.A_eq.shape[0]:
            viol = float(np.abs(self.A_eq @ x - self.b_eq).max())
        if self.C.shape[0]:
            Cx = self.C @ x
            viol = max(viol, float((self.l - Cx).max()), float((Cx - self.u).max()))
        return viol


class KKTResiduals(NamedTuple):
    """Infinity norms of the KKT conditions: stationarity, primal feasibility, complementarity/dual sign."""

    dual: float
    primal: float
    complementarity: float


def kkt_residuals(problem: QPProblem, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> KKTResiduals:
    """KKT residuals of (x, y (n_eq,), z (n_in,)) for ``problem``, in proxsuite's sign convention.

    Complementarity: ``max(z, 0) * (u - C x)`` and ``min(z, 0) * (C x - l)`` must vanish, and a
    multiplier pushing on an infinite bound counts as its magnitude.
    """
    H, g, A, _, C, l, u = problem
    dual = H @ x + g + A.T @ y + C.T @ z
    primal = problem.max_violation(x)
    Cx = C @ x
    z_up, z_lo = np.maximum(z, 0.0), np.minimum(z, 0.0)
    with np.errstate(invalid="ignore"):
        comp_up = np.where(np.isinf(u), z_up, z_up * (u - Cx))
        comp_lo = np.where(np.isinf(l), -z_lo, -z_lo * (Cx - l))
    comp = float(np.max(np.abs(np.concatenate([comp_up, comp_lo])), initial=0.0))
    return KKTResiduals(float(np.max(np.abs(dual), initial=0.0)), primal, comp)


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


@dataclass
class QPResult:
    """Outcome of one QP solve.

    Attributes:
        x: (n,) primal solution (NaN-free only when ``success``).
        y: (n_eq,) equality duals; z: (n_in,) inequality duals (proxsuite convention).
        success: the backend reports an optimal solution and x is finite.
        status: backend status text.
        iterations: backend iteration count (-1 when the backend gives none).
        primal_residual, dual_residual: infinity norms of primal infeasibility and stationarity
            (ProxQP's own unscaled residuals; :func:`kkt_residuals` for the other backends).
        solve_time: wall time of the backend call [s].
    """

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    success: bool
    status: str
    iterations: int
    primal_residual: float
    dual_residual: float
    solve_time: float


def _finished(
    problem: QPProblem,
    x,
    y,
    z,
    ok: bool,
    status: str,
    iters: int,
    t: float,
    residuals: tuple[float, float] | None = None,
) -> QPResult:
    """Wrap a backend's output; residuals (primal, dual) are computed here unless the backend gave them."""
    n, n_eq, n_in = problem.dims
    x = np.full(n, np.nan) if x is None else np.asarray(x, dtype=float)
    y = np.zeros(n_eq) if y is None or np.size(y) != n_eq else np.asarray(y, dtype=float)
    z = np.zeros(n_in) if z is None or np.size(z) != n_in else np.asarray(z, dtype=float)
    # Any NaN/inf entry makes the sum non-finite (overflow is flagged too): far cheaper than np.isfinite.
    finite = math.isfinite(x.sum() + y.sum() + z.sum())
    if not finite:
        pri = dua = math.inf
    elif residuals is not None:
        pri, dua = residuals
    else:
        res = kkt_residuals(problem, x, y, z)
        pri, dua = res.primal, res.dual
    return QPResult(x, y, z, bool(ok and finite), status, iters, pri, dua, t)


#: ``QPResult.status`` of a problem rejected before the backend is called (NaN/inf data).
NONFINITE_STATUS = "nonfinite data"


def _rejected(problem: QPProblem, bad: str) -> QPResult:
    """The failed result of a problem with non-finite data (``bad``: the arrays), no backend called."""
    return _finished(problem, None, None, None, False, f"{NONFINITE_STATUS}: {bad}", 0, 0.0)


class QPSolver(ABC):
    """A QP backend: ``solve(problem) -> QPResult``; never raises on a failed or infeasible problem.

    Every backend rejects a problem with NaN/inf data (:meth:`QPProblem.nonfinite`) without calling the
    solver: ``success=False``, status starting with :data:`NONFINITE_STATUS`, ``iterations == 0``.
    (ProxQP iterates on NaN data until its iteration limits: seconds per solve.)
    """

    name: str

    @abstractmethod
    def solve(self, problem: QPProblem) -> QPResult:
        """Solve ``problem``."""


class ProxQPSolver(QPSolver):
    """proxsuite ProxQP dense, one solver object kept alive per problem size (n, n_eq, n_in).

    The first solve at a size calls ``init`` (with preconditioner); later solves at that size call
    ``update`` and warm-start from the previous result, which is what makes ProxQP fast here (a fresh
    init per solve costs several times more: docs/results/notes.md). A contact switch changes the size
    and selects another cached solver, so switching back and forth between gaits keeps every size warm.
    A warm solve that fails is retried once from scratch before failure is reported. ``max_iter``
    (outer) and ``max_iter_in`` (inner, per outer iteration) bound the work of an attempt at
    ``max_iter * max_iter_in`` iterations; an attempt that reaches them reports ``PROXQP_MAX_ITER_REACHED`` (a failure).
    """

    name = "proxqp"

    def __init__(
        self, eps_abs: float = 1e-9, eps_rel: float = 0.0, max_iter: int = 100, max_iter_in: int = 1500
    ) -> None:
        from mpc.proxsuite_build import load_proxqp  # the portable build: results independent of alignment

        self._proxqp = load_proxqp()
        self.eps_abs, self.eps_rel, self.max_iter = float(eps_abs), float(eps_rel), int(max_iter)
        self.max_iter_in = int(max_iter_in)
        self._cache: dict[tuple[int, int, int], object] = {}

    def reset(self) -> None:
        """Forget every cached solver (next solves start cold)."""
        self._cache.clear()

    def _cold(self, problem: QPProblem):
        proxqp = self._proxqp
        qp = proxqp.dense.QP(*problem.dims)
        s = qp.settings
        s.eps_abs, s.eps_rel, s.max_iter, s.max_iter_in = self.eps_abs, self.eps_rel, self.max_iter, self.max_iter_in
        s.verbose = False
        qp.init(*problem)
        qp.solve()
        # Only after a first solve: warm-starting from a previous result before one crashes proxsuite 0.8.
        s.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        return qp

    def solve(self, problem: QPProblem, *, checked: bool = False) -> QPResult:
        """Solve ``problem``; ``checked=True``: the caller has just found ``problem.nonfinite()`` empty
        (the WBC checks every problem it builds), so the check is not repeated."""
        if not checked:
            bad = problem.nonfinite()
            if bad:
                return _rejected(problem, bad)
        dims = problem.dims
        solved = self._proxqp.QPSolverOutput.PROXQP_SOLVED
        t0 = time.perf_counter()
        try:
            qp = self._cache.get(dims)
            if qp is not None:
                qp.update(*problem, update_preconditioner=False)
                qp.solve()
            if qp is None or qp.results.info.status != solved:
                # First solve at this size, or the warm start went astray (an active-set change far
                # from the previous solution can stall ProxQP): solve from scratch.
                qp = self._cold(problem)
        except (RuntimeError, ValueError) as exc:
            self._cache.pop(dims, None)
            return _finished(problem, None, None, None, False, f"proxqp error: {exc}", -1, time.perf_counter() - t0)
        t = time.perf_counter() - t0
        res = qp.results
        info = res.info
        ok = info.status == solved
        if ok:
            self._cache[dims] = qp
        else:
            # Do not warm-start the next solve from a failed iterate.
            self._cache.pop(dims, None)
        return _finished(
            problem,
            res.x.copy(),
            res.y.copy(),
            res.z.copy(),
            ok,
            info.status.name,
            int(info.iter),
            t,
            (info.pri_res, info.dua_res),
        )


_QPSOLVERS_TIGHT: dict[str, dict] = {
    "osqp": {"eps_abs": 1e-10, "eps_rel": 0.0, "max_iter": 200000, "polish": True, "verbose": False},
    "clarabel": {"tol_gap_abs": 1e-11, "tol_gap_rel": 1e-11, "tol_feas": 1e-11, "verbose": False},
    "proxqp": {"eps_abs": 1e-9, "eps_rel": 0.0},
    "daqp": {},
}


class QpsolversSolver(QPSolver):
    """Any qpsolvers backend by name (cold start each solve). Default settings are tight tolerances.

    ``l <= C x <= u`` is passed as ``G x <= h`` with the finite sides only; duals are mapped back to
    one z per C row (``z = z_upper - z_lower``).
    """

    def __init__(self, name: str, **settings: object) -> None:
        import qpsolvers

        if name not in qpsolvers.available_solvers:
            raise ValueError(f"unknown QP solver {name!r}; available: {available_solvers()}")
        self._qpsolvers = qpsolvers
        self.name = name
        self.settings = {**_QPSOLVERS_TIGHT.get(name, {}), **settings}

    def solve(self, problem: QPProblem) -> QPResult:
        bad = problem.nonfinite()
        if bad:
            return _rejected(problem, bad)
        H, g, A, b, C, l, u = problem
        up, lo = np.isfinite(u), np.isfinite(l)
        G = np.vstack([C[up], -C[lo]])
        h = np.concatenate([u[up], -l[lo]])
        qps = self._qpsolvers
        qp = qps.Problem(
            H,
            g,
            G if G.shape[0] else None,
            h if G.shape[0] else None,
            A if A.shape[0] else None,
            b if A.shape[0] else None,
        )
        t0 = time.perf_counter()
        try:
            sol = qps.solve_problem(qp, solver=self.name, **self.settings)
        except Exception as exc:
            return _finished(
                problem, None, None, None, False, f"{self.name} error: {exc}", -1, time.perf_counter() - t0
            )
        t = time.perf_counter() - t0
        z = None
        if sol.z is not None and G.shape[0]:
            z = np.zeros(C.shape[0])
            n_up = int(up.sum())
            z[up] += sol.z[:n_up]
            z[lo] -= sol.z[n_up:]
        elif not G.shape[0]:
            z = np.zeros(0)
        iters = -1
        extras = sol.extras if isinstance(sol.extras, dict) else {}
        info = extras.get("info")
        if info is not None and hasattr(info, "iter"):
            iters = int(info.iter)
        elif "iterations" in extras:
            iters = int(extras["iterations"])
        ok = bool(sol.found)
        return _finished(problem, sol.x, sol.y, z, ok, "found" if ok else "not found", iters, t)


def available_solvers() -> list[str]:
    """Names accepted by :func:`make_solver`: ``proxqp`` (persistent, warm-started) and qpsolvers' backends."""
    import qpsolvers

    return sorted({"proxqp", *qpsolvers.available_solvers})


def make_solver(name: str, **settings: object) -> QPSolver:
    """``"proxqp"`` -> :class:`ProxQPSolver` (kept alive, warm-started); ``"qpsolvers:<name>"`` or any
    other installed qpsolvers backend name -> :class:`QpsolversSolver`.

    Raises:
        ValueError: unknown name; the message lists the installed solvers.
    """
    if name == "proxqp":
        return ProxQPSolver(**settings)  # type: ignore[arg-type]
    backend = name.removeprefix("qpsolvers:")
    return QpsolversSolver(backend, **settings)
