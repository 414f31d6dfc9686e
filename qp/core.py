"""Dense QP problem, result and solvers shared by the MPC (``mpc``) and the whole-body controller (``wbc``).

The problem is proxsuite's dense form with optional box bounds::

    minimise 1/2 x^T H x + g^T x   s.t.   A_eq x = b_eq,   l <= C x <= u,   lb <= x <= ub

Dual-sign convention (proxsuite's; every backend here is mapped to it)::

    H x + g + A_eq^T y + C^T z + z_box = 0

with ``z_i > 0`` when row i of C sits on its upper bound ``u_i``, ``z_i < 0`` on its lower bound ``l_i``
(0 when inactive), and likewise ``z_box`` for the box bounds. A one-sided row ``C x <= u`` (``l = -inf``)
therefore has ``z >= 0``. qpsolvers' ``G x <= h`` duals are >= 0 and its ``z_box`` follows the same sign
rule, so :class:`QpsolversSolver` maps ``z = z_upper - z_lower`` per C row and keeps ``z_box``.

Tolerances live in one table, :func:`tolerance_settings`; the failure statuses are :data:`NONFINITE_STATUS`
(data rejected before any backend call) and the backend's own status text otherwise.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

__all__ = [
    "DEFAULT_EPS_ABS",
    "NONFINITE_STATUS",
    "KKTResiduals",
    "ProxQPSolver",
    "QPProblem",
    "QPResult",
    "QPSolver",
    "QpsolversSolver",
    "available_solvers",
    "backend_iterations",
    "kkt_residuals",
    "make_solver",
    "tolerance_settings",
]

_EMPTY = np.zeros(0)
_EMPTY.setflags(write=False)


class QPProblem(NamedTuple):
    """Dense QP: H (n, n) symmetric PSD, g (n,), A_eq (n_eq, n), b_eq (n_eq,), C (n_in, n), l, u (n_in,),
    and optional box bounds lb, ub (n,) (None: no box; ``-inf`` / ``+inf`` entries: that side is free).

    Arrays handed to a solver must not be modified afterwards: :class:`ProxQPSolver` skips re-sending a
    read-only array that is the very object of its previous solve (the MPC's constant friction matrix).
    """

    H: np.ndarray
    g: np.ndarray
    A_eq: np.ndarray
    b_eq: np.ndarray
    C: np.ndarray
    l: np.ndarray
    u: np.ndarray
    lb: np.ndarray | None = None
    ub: np.ndarray | None = None

    @property
    def dims(self) -> tuple[int, int, int]:
        """(n, n_eq, n_in)."""
        return self.H.shape[0], self.A_eq.shape[0], self.C.shape[0]

    @property
    def has_box(self) -> bool:
        """True when the problem carries box bounds lb <= x <= ub."""
        return self.lb is not None

    def objective(self, x: np.ndarray) -> float:
        """1/2 x^T H x + g^T x."""
        return float(0.5 * x @ self.H @ x + self.g @ x)

    def nonfinite(self) -> str:
        """Empty when the data are usable by a solver, else the names of the offending arrays.

        H, g, A_eq, b_eq and C must be finite; l, u, lb and ub may hold -inf / +inf (a missing side) but no
        NaN, no lower bound ``+inf`` and no upper bound ``-inf``. One sum per array: NaN or inf anywhere
        makes it non-finite (and overflow of huge finite entries is caught too), far cheaper than
        ``np.isfinite``.
        """
        bad = [n for n, a in zip("H g A_eq b_eq C".split(), self[:5], strict=True) if not math.isfinite(a.sum())]
        pairs = [("l", "u", self.l, self.u)]
        if self.lb is not None:
            pairs.append(("lb", "ub", self.lb, self.ub))
        for nl, nu, lo, hi in pairs:
            with np.errstate(invalid="ignore"):  # -inf + inf = NaN is what is being looked for
                sl, su = float(lo.sum()), float(hi.sum())
            if math.isnan(sl) or sl == math.inf:
                bad.append(nl)
            if math.isnan(su) or su == -math.inf:
                bad.append(nu)
        return ", ".join(bad)

    def max_violation(self, x: np.ndarray) -> float:
        """Largest equality, row-bound or box violation of x (inf when x is not finite; 0 when feasible)."""
        if not math.isfinite(x.sum()):
            return math.inf
        viol = 0.0
        if self.A_eq.shape[0]:
            viol = float(np.abs(self.A_eq @ x - self.b_eq).max())
        if self.C.shape[0]:
            Cx = self.C @ x
            viol = max(viol, float((self.l - Cx).max()), float((Cx - self.u).max()))
        if self.lb is not None and x.size:
            viol = max(viol, float((self.lb - x).max()), float((x - self.ub).max()))
        return viol


class KKTResiduals(NamedTuple):
    """Infinity norms of the KKT conditions: stationarity, primal feasibility, complementarity/dual sign."""

    dual: float
    primal: float
    complementarity: float


def _complementarity(z: np.ndarray, v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Per-row complementarity of multipliers z on ``lo <= v <= hi`` in this module's sign convention."""
    z_up, z_lo = np.maximum(z, 0.0), np.minimum(z, 0.0)
    with np.errstate(invalid="ignore"):
        comp_up = np.where(np.isinf(hi), z_up, z_up * (hi - v))
        comp_lo = np.where(np.isinf(lo), -z_lo, -z_lo * (v - lo))
    return np.concatenate([comp_up, comp_lo])


def kkt_residuals(
    problem: QPProblem, x: np.ndarray, y: np.ndarray, z: np.ndarray, z_box: np.ndarray | None = None
) -> KKTResiduals:
    """KKT residuals of (x, y (n_eq,), z (n_in,), z_box (n,) or None) for ``problem`` (module sign convention).

    Stationarity is ``H x + g + A_eq^T y + C^T z + z_box``. Complementarity: ``max(z, 0) * (u - C x)`` and
    ``min(z, 0) * (C x - l)`` must vanish (the same for z_box on the box), and a multiplier pushing on an
    infinite bound counts as its magnitude (so a wrong-signed multiplier on a one-sided row shows).
    """
    H, g, A, _, C, l, u, lb, ub = problem
    dual = H @ x + g + A.T @ y + C.T @ z
    if z_box is not None and z_box.size:
        dual = dual + z_box
    primal = problem.max_violation(x)
    parts = [_complementarity(z, C @ x, l, u)]
    if lb is not None and z_box is not None and z_box.size:
        parts.append(_complementarity(z_box, x, lb, ub))
    comp = float(np.max(np.abs(np.concatenate(parts)), initial=0.0))
    return KKTResiduals(float(np.max(np.abs(dual), initial=0.0)), primal, comp)


@dataclass
class QPResult:
    """Outcome of one QP solve.

    Attributes:
        x: (n,) primal solution (NaN-free only when ``success``).
        y: (n_eq,) equality duals; z: (n_in,) row duals; z_box: (n,) box duals, or (0,) without a box
            (all in the module's sign convention).
        success: the backend reports an optimal solution and x, y, z are finite.
        status: backend status text, or :data:`NONFINITE_STATUS` ... for rejected data.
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
    z_box: np.ndarray = field(default_factory=lambda: _EMPTY)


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
    z_box=None,
) -> QPResult:
    """Wrap a backend's output; residuals (primal, dual) are computed here unless the backend gave them."""
    n, n_eq, n_in = problem.dims
    x = np.full(n, np.nan) if x is None else np.asarray(x, dtype=float)
    y = np.zeros(n_eq) if y is None or np.size(y) != n_eq else np.asarray(y, dtype=float)
    z = np.zeros(n_in) if z is None or np.size(z) != n_in else np.asarray(z, dtype=float)
    n_box = n if problem.has_box else 0
    zb = np.zeros(n_box) if z_box is None or np.size(z_box) != n_box else np.asarray(z_box, dtype=float)
    # Any NaN/inf entry makes the sum non-finite (overflow is flagged too): far cheaper than np.isfinite.
    finite = math.isfinite(x.sum() + y.sum() + z.sum() + zb.sum())
    if not finite:
        pri = dua = math.inf
    elif residuals is not None:
        pri, dua = residuals
    else:
        res = kkt_residuals(problem, x, y, z, zb)
        pri, dua = res.primal, res.dual
    return QPResult(x, y, z, bool(ok and finite), status, iters, pri, dua, t, zb)


#: ``QPResult.status`` of a problem rejected before the backend is called (NaN/inf data).
NONFINITE_STATUS = "nonfinite data"


def _rejected(problem: QPProblem, bad: str) -> QPResult:
    """The failed result of a problem with non-finite data (``bad``: the arrays), no backend called."""
    return _finished(problem, None, None, None, False, f"{NONFINITE_STATUS}: {bad}", 0, 0.0)


# --------------------------------------------------------------------------- tolerances

#: Default absolute tolerance per backend (tight: the WBC's and the tests' cross-checks).
DEFAULT_EPS_ABS: dict[str, float] = {"proxqp": 1e-9, "osqp": 1e-10, "clarabel": 1e-11}


def tolerance_settings(backend: str, eps_abs: float | None = None) -> dict:
    """The one tolerance table: qpsolvers keyword settings of ``backend`` for absolute tolerance ``eps_abs``.

    ``eps_abs=None`` takes :data:`DEFAULT_EPS_ABS`. Relative tolerances are 0 (the MPC scales its QP so
    that absolute tolerances mean something, the WBC's QP is O(1)). At Clarabel's default 1e-11 some
    MPC QPs end "almost solved" (reported as not found); callers that need a verdict pass a looser
    eps_abs. Backends without a tolerance setting (DAQP: an active-set method, exact up to rounding) get
    none.
    """
    eps = DEFAULT_EPS_ABS.get(backend, 1e-9) if eps_abs is None else float(eps_abs)
    if backend == "osqp":
        return {"eps_abs": eps, "eps_rel": 0.0, "polishing": True, "max_iter": 200000, "verbose": False}
    if backend == "clarabel":
        return {"tol_gap_abs": eps, "tol_gap_rel": 0.0, "tol_feas": eps, "verbose": False}
    if backend == "proxqp":
        return {"eps_abs": eps, "eps_rel": 0.0}
    return {}


def backend_iterations(extras: object) -> int:
    """Iteration count from a ``qpsolvers.Solution.extras`` (-1 when the backend reports none)."""
    info = extras.get("info") if isinstance(extras, dict) else None
    for obj in (info, extras):
        for attr in ("iter", "iterations", "nb_iter"):
            val = obj.get(attr) if isinstance(obj, dict) else getattr(obj, attr, None)
            if isinstance(val, int | np.integer):
                return int(val)
    return -1


# --------------------------------------------------------------------------- solvers


class QPSolver(ABC):
    """A QP backend: ``solve(problem) -> QPResult``; never raises on a failed or infeasible problem.

    Every backend rejects a problem with NaN/inf data (:meth:`QPProblem.nonfinite`) without calling the
    solver: ``success=False``, status starting with :data:`NONFINITE_STATUS`, ``iterations == 0``.
    (ProxQP iterates on NaN data until its iteration limits: seconds per solve.)
    """

    name: str

    @abstractmethod
    def solve(self, problem: QPProblem, *, checked: bool = False, x0: np.ndarray | None = None) -> QPResult:
        """Solve ``problem``. ``checked=True``: the caller has just found ``problem.nonfinite()`` empty.
        ``x0`` (n,): a primal initial guess, used by backends that take one."""


class ProxQPSolver(QPSolver):
    """proxsuite ProxQP dense, one solver object kept alive per problem size (n, n_eq, n_in, box).

    The first solve at a size calls ``init`` (with preconditioner); later solves at that size call
    ``update`` (preconditioner kept) and warm-start, which is what makes ProxQP fast here (a fresh init
    per solve costs several times more: docs/results/notes.md). A contact switch changes the size and
    selects another cached solver, so switching back and forth between gaits keeps every size warm.
    ``max_iter`` (outer) and ``max_iter_in`` (inner, per outer iteration) bound the work of an attempt at
    ``max_iter * max_iter_in`` iterations; an attempt that reaches them reports ``PROXQP_MAX_ITER_REACHED``.

    Args:
        eps_abs, eps_rel, max_iter, max_iter_in: ProxQP settings.
        warm_start: ``"previous"`` (the WBC): each solve starts from the previous result at that size; a
            warm solve that fails is retried once from scratch, and a failed solver is dropped so that no
            later solve starts from its iterate. ``"given"`` (the MPC): each solve starts from the ``x0``
            passed to :meth:`solve` (ProxQP ``WARM_START``), or from the equality-constrained guess when
            ``x0`` is None; a failed attempt is retried once with a freshly initialised solver, which is
            kept (it carries no iterate forward).
        eps_infeasible: ProxQP's primal/dual infeasibility thresholds (None: proxsuite's default 1e-4,
            which has fired on the MPC's always-feasible QPs).
        max_cached: at most this many sizes kept (least recently used dropped); None: no bound.
    """

    name = "proxqp"

    def __init__(
        self,
        eps_abs: float = 1e-9,
        eps_rel: float = 0.0,
        max_iter: int = 100,
        max_iter_in: int = 1500,
        *,
        warm_start: str = "previous",
        eps_infeasible: float | None = None,
        max_cached: int | None = None,
    ) -> None:
        from qp.proxsuite_build import load_proxqp  # the portable build: results independent of alignment

        if warm_start not in ("previous", "given"):
            raise ValueError(f"warm_start must be 'previous' or 'given', got {warm_start!r}")
        self._proxqp = load_proxqp()
        self.eps_abs, self.eps_rel, self.max_iter = float(eps_abs), float(eps_rel), int(max_iter)
        self.max_iter_in = int(max_iter_in)
        self.warm_start = warm_start
        self.eps_infeasible = eps_infeasible
        self.max_cached = max_cached
        self._cache: OrderedDict[tuple[int, int, int, bool], object] = OrderedDict()
        # Per size: the read-only arrays last sent, so that an identical constant one is not sent again.
        self._sent: dict[tuple[int, int, int, bool], tuple] = {}

    def reset(self) -> None:
        """Forget every cached solver (next solves start cold)."""
        for qp in self._cache.values():
            self._discard(qp)
        self._cache.clear()
        self._sent.clear()

    @staticmethod
    def key(problem: QPProblem) -> tuple[int, int, int, bool]:
        """Cache key of a problem: (n, n_eq, n_in, has_box)."""
        return (*problem.dims, problem.has_box)

    def _configure(self, qp) -> None:
        s = qp.settings
        s.eps_abs, s.eps_rel, s.max_iter, s.max_iter_in = self.eps_abs, self.eps_rel, self.max_iter, self.max_iter_in
        s.verbose = False
        if self.eps_infeasible is not None:
            s.eps_primal_inf = s.eps_dual_inf = self.eps_infeasible

    def new_qp(self, problem: QPProblem, qp=None):
        """A ProxQP object for ``problem``'s size, configured and initialised with its data (not solved).

        ``qp``: an existing, not yet initialised object of that size to use (a :class:`qp.batch.BatchProxQP`
        slot); otherwise a new one is made.
        """
        key = self.key(problem)
        n, n_eq, n_in, box = key
        if qp is None:
            qp = self._proxqp.dense.QP(n, n_eq, n_in, True) if box else self._proxqp.dense.QP(n, n_eq, n_in)
        self._configure(qp)
        H, g, A, b, C, l, u, lb, ub = problem
        if n_eq == 0:
            A = b = None
        if box:
            qp.init(H, g, A, b, C, l, u, lb, ub)
        else:
            qp.init(H, g, A, b, C, l, u)
        self._sent[key] = (C, l, u)
        return qp

    def _update(self, qp, problem: QPProblem) -> None:
        """``update`` with the new data (preconditioner kept); constant read-only arrays are not re-sent."""
        key = self.key(problem)
        H, g, A, b, C, l, u, lb, ub = problem
        if key[1] == 0:
            A = b = None
        prev = self._sent.get(key, (None, None, None))
        C2, l2, u2 = (None if a is p and not a.flags.writeable else a for a, p in zip((C, l, u), prev, strict=True))
        if key[3]:
            qp.update(H, g, A, b, C2, l2, u2, lb, ub, update_preconditioner=False)
        else:
            qp.update(H, g, A, b, C2, l2, u2, update_preconditioner=False)
        self._sent[key] = (C, l, u)

    # The solve is split in three phases (prepare / attempt / finish) so that qp.batch can run the
    # attempts of many solvers in one parallel call and still behave exactly like solve().

    def _prepare(self, problem: QPProblem, x0: np.ndarray | None):
        """Phase 1: the solver object for ``problem`` with the data loaded and the start set; or None when
        the first attempt must be a cold solve (``"previous"`` mode without a warm solver)."""
        key = self.key(problem)
        proxqp = self._proxqp
        qp = self._cache.get(key)
        if self.warm_start == "previous":
            if qp is None:
                return None
            self._update(qp, problem)
            return qp
        if qp is None:
            qp = self.new_qp(problem)
            self._cache[key] = qp
            if self.max_cached is not None and len(self._cache) > self.max_cached:
                old, old_qp = self._cache.popitem(last=False)
                self._sent.pop(old, None)
                self._discard(old_qp)
        else:
            self._update(qp, problem)
            self._cache.move_to_end(key)
        if x0 is not None:
            qp.settings.initial_guess = proxqp.InitialGuess.WARM_START
            qp.results.x[:] = x0  # what solve(x0, None, None) does, but solve() can run in parallel
        else:
            # Not NO_INITIAL_GUESS: with box constraints, proxsuite 0.8 has reported feasible MPC
            # problems as primal infeasible from that start.
            qp.settings.initial_guess = proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
        return qp

    def _retry(self, problem: QPProblem):
        """Phase 3 on failure: a cold solve with a new solver object, cached per the warm-start mode."""
        key = self.key(problem)
        proxqp = self._proxqp
        qp = self.new_qp(problem)
        qp.settings.initial_guess = proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
        qp.solve()
        if self.warm_start == "previous":
            # Only after a first solve: warm-starting from a previous result before one crashes proxsuite 0.8.
            qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        else:
            self._discard(self._cache.get(key))
            self._cache[key] = qp
        return qp

    def _discard(self, qp) -> None:
        """Hook: ``qp`` has left the cache for good (evicted, failed, replaced); qp.batch uses it."""

    def _finish(self, problem: QPProblem, qp, t: float) -> QPResult:
        """Wrap the solver's results; cache bookkeeping of the ``"previous"`` mode."""
        res = qp.results
        info = res.info
        ok = info.status == self._proxqp.QPSolverOutput.PROXQP_SOLVED
        if self.warm_start == "previous":
            key = self.key(problem)
            old = self._cache.get(key)
            if old is not None and old is not qp:
                self._discard(old)  # replaced by the retried solver
            if ok:
                self._cache[key] = qp
            else:
                # Do not warm-start the next solve from a failed iterate.
                self._cache.pop(key, None)
                self._discard(qp)
        n_in = problem.dims[2]
        z = res.z.copy()
        z_box = None
        if problem.has_box:
            z, z_box = z[:n_in], z[n_in:]
        return _finished(
            problem, res.x.copy(), res.y.copy(), z, ok, info.status.name, int(info.iter), t,
            (info.pri_res, info.dua_res), z_box,
        )  # fmt: skip

    def _error(self, problem: QPProblem, exc: Exception, t0: float) -> QPResult:
        key = self.key(problem)
        self._discard(self._cache.pop(key, None))
        self._sent.pop(key, None)
        return _finished(problem, None, None, None, False, f"proxqp error: {exc}", -1, time.perf_counter() - t0)

    def _solved(self, qp) -> bool:
        return qp.results.info.status == self._proxqp.QPSolverOutput.PROXQP_SOLVED

    def solve(self, problem: QPProblem, *, checked: bool = False, x0: np.ndarray | None = None) -> QPResult:
        """Solve ``problem`` (``x0`` is used in ``"given"`` mode only); never raises."""
        if not checked:
            bad = problem.nonfinite()
            if bad:
                return _rejected(problem, bad)
        t0 = time.perf_counter()
        try:
            qp = self._prepare(problem, x0)
            if qp is not None:
                qp.solve()
            if qp is None or not self._solved(qp):
                # First solve at this size, or the warm start went astray (an active-set change far
                # from the previous solution can stall ProxQP; a stale preconditioner can make it stop
                # early): solve from scratch.
                qp = self._retry(problem)
        except (RuntimeError, ValueError) as exc:
            return self._error(problem, exc, t0)
        return self._finish(problem, qp, time.perf_counter() - t0)


class QpsolversSolver(QPSolver):
    """Any qpsolvers backend by name (cold start each solve; ``x0`` passed as ``initvals``).

    ``l <= C x <= u`` is passed as ``G x <= h`` with the finite sides only; duals are mapped back to
    one z per C row (``z = z_upper - z_lower``). Box bounds go through as qpsolvers' ``lb, ub``.
    Settings default to :func:`tolerance_settings` at ``eps_abs`` (None: the backend's default there).
    Sparse-only backends get scipy CSC matrices.
    """

    def __init__(self, name: str, eps_abs: float | None = None, **settings: object) -> None:
        import qpsolvers

        if name not in qpsolvers.available_solvers:
            raise ValueError(f"unknown QP solver {name!r}; available: {available_solvers()}")
        self._qpsolvers = qpsolvers
        self.name = name
        self.settings = {**tolerance_settings(name, eps_abs), **settings}
        self._sparse = name in qpsolvers.sparse_solvers and name not in qpsolvers.dense_solvers

    def solve(self, problem: QPProblem, *, checked: bool = False, x0: np.ndarray | None = None) -> QPResult:
        if not checked:
            bad = problem.nonfinite()
            if bad:
                return _rejected(problem, bad)
        H, g, A, b, C, l, u, lb, ub = problem
        up, lo = np.isfinite(u), np.isfinite(l)
        # New (writable) arrays: some backends (daqp) reject read-only buffers.
        G = np.vstack([C[up], -C[lo]])
        h = np.concatenate([u[up], -l[lo]])
        if self._sparse:
            import scipy.sparse as sp

            H, G, A = sp.csc_matrix(H), sp.csc_matrix(G), sp.csc_matrix(A) if A.shape[0] else A
        qps = self._qpsolvers
        qp = qps.Problem(
            H,
            g,
            G if G.shape[0] else None,
            h if G.shape[0] else None,
            A if A.shape[0] else None,
            b if A.shape[0] else None,
            lb,
            ub,
        )
        t0 = time.perf_counter()
        try:
            sol = qps.solve_problem(qp, solver=self.name, initvals=x0, **self.settings)
        except Exception as exc:  # a backend's own error must not escape a control loop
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
        z_box = sol.z_box if lb is not None else None
        ok = bool(sol.found)
        iters = backend_iterations(sol.extras)
        return _finished(problem, sol.x, sol.y, z, ok, "found" if ok else "not found", iters, t, z_box=z_box)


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
