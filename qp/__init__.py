"""The QP layer shared by the MPC and the whole-body controller (dependencies: robots <- qp <- mpc <- wbc).

* :class:`QPProblem` (dense, proxsuite form with optional box), :class:`QPResult`, :class:`KKTResiduals`;
* solvers: :class:`ProxQPSolver` (ProxQP dense, ``update()`` + warm start per problem size) and
  :class:`QpsolversSolver` (any qpsolvers backend), :func:`make_solver`;
* :func:`kkt_residuals` in the one dual-sign convention (``H x + g + A^T y + C^T z + z_box = 0``, z > 0 on
  an active upper bound; :mod:`qp.core`), :func:`tolerance_settings` (the one tolerance table),
  :data:`NONFINITE_STATUS`;
* :func:`solve_batch` / :class:`BatchProxQP`: many problems at once with proxsuite's ``BatchQP`` and
  ``solve_in_parallel``, same results as one :class:`ProxQPSolver` per problem (:mod:`qp.batch`).
"""

from qp.proxsuite_build import load_proxqp

# On import, before anything else (qpsolvers included) can import proxsuite: its portable build, whose
# results do not depend on memory alignment, so that runs are bit-identical (qp/proxsuite_build.py).
load_proxqp()

from qp.batch import BatchProxQP, solve_batch  # noqa: E402
from qp.core import (  # noqa: E402
    DEFAULT_EPS_ABS,
    NONFINITE_STATUS,
    KKTResiduals,
    ProxQPSolver,
    QPProblem,
    QPResult,
    QPSolver,
    QpsolversSolver,
    available_solvers,
    backend_iterations,
    kkt_residuals,
    make_solver,
    tolerance_settings,
)

__all__ = [
    "DEFAULT_EPS_ABS",
    "NONFINITE_STATUS",
    "BatchProxQP",
    "KKTResiduals",
    "ProxQPSolver",
    "QPProblem",
    "QPResult",
    "QPSolver",
    "QpsolversSolver",
    "available_solvers",
    "backend_iterations",
    "kkt_residuals",
    "load_proxqp",
    "make_solver",
    "solve_batch",
    "tolerance_settings",
]
