"""Moved to :mod:`qp.proxsuite_build` (the QP layer below the MPC and the WBC); kept for old imports."""

from qp.proxsuite_build import PORTABLE_MODULE, load_proxqp

__all__ = ["PORTABLE_MODULE", "load_proxqp"]
