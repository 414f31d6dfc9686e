"""hybrid-wbc command line and experiment layer (sits on robots, mpc, wbc and rl_residual)."""

from __future__ import annotations

import importlib
import os
import sys
import warnings
from typing import TYPE_CHECKING

# Before numpy is imported (`hwbc` and `python -m hwbc.cli` import this package first): one BLAS/OpenMP
# thread. Threaded BLAS on these small matrices only adds latency spikes, and results depend on the
# thread count (OpenBLAS on 2 threads gave an MPC Hessian that differed in its last bits from the
# 1-thread one, and the closed loop diverged from there), so every process (a `hwbc compare` worker or
# a serial run) must use the same count. A count set in the environment is kept.
if "numpy" in sys.modules and "OPENBLAS_NUM_THREADS" not in os.environ:
    warnings.warn(
        "numpy was imported before hwbc with OPENBLAS_NUM_THREADS unset: BLAS may run several threads in this "
        "process and one in `hwbc compare` workers, and results then differ in their last bits; set "
        "OPENBLAS_NUM_THREADS=1 before importing numpy for bit-identical runs",
        RuntimeWarning,
        stacklevel=2,
    )
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

__all__ = ["EpisodeSpec", "make_controller", "run_episode"]

if TYPE_CHECKING:
    from hwbc.runner import EpisodeSpec, make_controller, run_episode


def __getattr__(name: str) -> object:
    # PEP 562: hwbc.runner imports mujoco and pinocchio; `import hwbc.cli` (`hwbc --help`) needs neither.
    if name in __all__:
        return getattr(importlib.import_module("hwbc.runner"), name)
    raise AttributeError(f"module 'hwbc' has no attribute {name!r}")
