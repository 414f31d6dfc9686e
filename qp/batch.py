"""Many QPs solved together: proxsuite's ``proxqp.dense.BatchQP`` with ``solve_in_parallel``.

One :class:`BatchProxQP` holds ``n`` :class:`qp.ProxQPSolver` streams (one per robot, say) whose ProxQP
objects all live in one proxsuite ``BatchQP`` pool. :meth:`BatchProxQP.solve` (or :func:`solve_batch`)
takes one problem per stream and returns exactly what ``n`` independent :class:`ProxQPSolver` objects,
each called on its own problem in turn, would return (same ``update()`` + warm start per stream and per
problem size, same cold retry of a failed warm solve; the tests check agreement to 1e-9 and find it
bit-for-bit). Usage::

    batch = BatchProxQP(n_robots, max_iter=20, max_iter_in=20)  # ProxQPSolver settings
    for tick in ...:
        results = batch.solve(problems, num_threads=2)          # list of QPResult, one per stream

How: each stream prepares its solver object (``update`` and start, as in :meth:`ProxQPSolver.solve`),
one ``solve_in_parallel`` call runs every first attempt, then any stream whose attempt failed is retried
from scratch on its own (rare). ``solve_in_parallel`` solves every object of the pool, so objects of
sizes not used this call are solved again too: starting from their own previous solution, ProxQP stops at
iteration 0 with the result unchanged (~13 us each for a 30-variable WBC QP); objects that can never be
used again (dropped after a failure or by the LRU bound) have their iteration limits set to 1 so they
cost nothing. When the pool is full (``capacity`` objects) it is rebuilt and every stream restarts cold
(counted in :attr:`BatchProxQP.rebuilds`; size ``capacity`` so that this does not happen).

Limits: proxsuite 0.8's ``BatchQP`` only makes objects without box bounds (``init_qp_in_place(n, n_eq,
n_in)``), and copying a ProxQP object into it is broken (it returns wrong results), so problems with box
bounds (:attr:`QPProblem.has_box`, the MPC's) are solved by their stream one after the other, outside the
parallel call (same results, no speed-up). Put the bounds in C rows to batch them.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from qp.core import ProxQPSolver, QPProblem, QPResult, _rejected

__all__ = ["BatchProxQP", "solve_batch"]


class _PooledSolver(ProxQPSolver):
    """A :class:`ProxQPSolver` whose box-free ProxQP objects are made in a shared ``BatchQP`` pool."""

    def __init__(self, owner: BatchProxQP, **settings) -> None:
        super().__init__(**settings)
        self._owner = owner

    def new_qp(self, problem: QPProblem, qp=None):
        if qp is None and not problem.has_box:
            qp = self._owner._slot(problem)
        return super().new_qp(problem, qp)

    def _discard(self, qp) -> None:
        """``qp`` will never be used again: make its re-solves in the pool (nearly) free."""
        if qp is not None:
            qp.settings.max_iter = qp.settings.max_iter_in = 1


class BatchProxQP:
    """``n`` ProxQP solver streams whose solves run in one ``proxsuite.proxqp.dense.solve_in_parallel`` call.

    Args:
        n: number of streams (problems per :meth:`solve` call).
        capacity: ProxQP objects the pool can hold (every size a stream has used, plus dropped ones);
            default ``64 n``.
        **settings: :class:`ProxQPSolver` arguments (``eps_abs``, ``max_iter``, ``warm_start``, ...),
            the same for every stream.

    Attributes:
        solvers: the ``n`` streams; ``solvers[i].solve(problem)`` solves stream i alone (same state).
        rebuilds: times the pool was full and every stream restarted cold.
    """

    def __init__(self, n: int, capacity: int | None = None, **settings) -> None:
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        from qp.proxsuite_build import load_proxqp

        self._proxqp = load_proxqp()
        self.n = int(n)
        self.capacity = 64 * self.n if capacity is None else int(capacity)
        self.solvers = [_PooledSolver(self, **settings) for _ in range(self.n)]
        self.rebuilds = 0
        self._new_pool()

    def _new_pool(self) -> None:
        # The pool reserves its capacity up front: growing it would move the ProxQP objects that the
        # streams hold references to.
        self._pool = self._proxqp.dense.BatchQP(self.capacity)

    def _slot(self, problem: QPProblem):
        if self._pool.size() >= self.capacity:
            raise _PoolFull
        n, n_eq, n_in = problem.dims
        return self._pool.init_qp_in_place(n, n_eq, n_in)

    def reset(self) -> None:
        """Every stream starts cold (and the pool is emptied)."""
        for s in self.solvers:
            s.reset()
        self._new_pool()

    def solve(
        self,
        problems: Sequence[QPProblem],
        *,
        x0s: Sequence[np.ndarray | None] | None = None,
        num_threads: int = 1,
        checked: bool = False,
        streams: Sequence[int] | None = None,
    ) -> list[QPResult]:
        """Solve ``problems[i]`` with stream i (or ``streams[i]``), all first attempts in one parallel call.

        Args:
            problems: ``n`` problems (any sizes; box-bounded ones are solved one after the other), or one
                per entry of ``streams``.
            streams: the streams that solve ``problems`` (distinct; None: all ``n`` in order). Streams
                not named keep their state (their pool objects are re-solved at no change, see above).
            x0s: per-problem primal starts for ``warm_start="given"`` streams (None: each stream's rule).
            num_threads: threads of ``solve_in_parallel`` (1: the same call on one thread).
            checked: the caller has checked every problem's ``nonfinite()``.

        Returns:
            ``n`` :class:`QPResult`; ``solve_time`` of a parallel attempt is the parallel call's wall time
            divided by the number of problems in it (plus its own retry, if any).
        """
        solvers = self.solvers if streams is None else [self.solvers[i] for i in streams]
        if len(problems) != len(solvers):
            raise ValueError(f"expected {len(solvers)} problems, got {len(problems)}")
        try:
            return self._solve(solvers, problems, x0s, num_threads, checked)
        except _PoolFull:
            # Rare (size ``capacity`` to avoid it): restart every stream cold in a new pool.
            self.rebuilds += 1
            self.reset()
            return self._solve(solvers, problems, x0s, num_threads, checked)

    def _solve(self, solvers, problems, x0s, num_threads, checked) -> list[QPResult]:
        results: list[QPResult | None] = [None] * len(solvers)
        pending: list[tuple[int, object, float]] = []  # (entry, prepared object or None, prep time)
        for i, (solver, problem) in enumerate(zip(solvers, problems, strict=True)):
            if not checked:
                bad = problem.nonfinite()
                if bad:
                    results[i] = _rejected(problem, bad)
                    continue
            x0 = None if x0s is None else x0s[i]
            if problem.has_box:
                results[i] = solver.solve(problem, checked=True, x0=x0)
                continue
            t0 = time.perf_counter()
            try:
                qp = solver._prepare(problem, x0)
            except (RuntimeError, ValueError) as exc:
                results[i] = solver._error(problem, exc, t0)
                continue
            pending.append((i, qp, time.perf_counter() - t0))
        t_par = 0.0
        if any(qp is not None for _, qp, _ in pending):
            t0 = time.perf_counter()
            self._proxqp.dense.solve_in_parallel(self._pool, num_threads)
            t_par = (time.perf_counter() - t0) / len(pending)
        for i, qp, t_prep in pending:
            solver, problem = solvers[i], problems[i]
            t0 = time.perf_counter()
            try:
                if qp is None or not solver._solved(qp):
                    qp = solver._retry(problem)
            except (RuntimeError, ValueError) as exc:
                results[i] = solver._error(problem, exc, t0)
                continue
            results[i] = solver._finish(problem, qp, t_prep + t_par + time.perf_counter() - t0)
        return results  # type: ignore[return-value]


class _PoolFull(Exception):
    """The pool has no room for another ProxQP object."""


def solve_batch(
    problems: Sequence[QPProblem],
    batch: BatchProxQP,
    *,
    x0s: Sequence[np.ndarray | None] | None = None,
    num_threads: int = 1,
) -> list[QPResult]:
    """``batch.solve(problems, x0s=x0s, num_threads=num_threads)``: one problem per stream of ``batch``
    (a :class:`BatchProxQP` kept between calls: it holds the warm starts). See :meth:`BatchProxQP.solve`."""
    return batch.solve(problems, x0s=x0s, num_threads=num_threads)
