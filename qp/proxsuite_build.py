"""proxsuite's ProxQP from its portable build, so that a solve depends only on its inputs.

proxsuite's wheel ships three builds of its bindings (``proxsuite_pywrap``, ``_avx2``, ``_avx512``)
and its package ``__init__`` loads the widest one the CPU runs. The AVX2/AVX512 builds give results
that depend on where the heap happens to place ProxQP's work arrays: 32- or 64-byte SIMD packets over
memory that malloc aligns to 16 bytes only, so the vectorised reductions start at a different element
and sum in a different order. The same dense WBC QP, solved by fresh solvers in one process with only
the heap layout shifted in between, gave 2-5 different results (last-bit differences) with AVX2/AVX512
and one with the portable build. In a closed loop these grow (1e-12 after 5 s, 1e-4 after 20 s with
noise and pushes), so two runs of the same command were not bit-identical. The portable build is as
fast here (control step median within the run-to-run noise, Go2 and G1).

:func:`load_proxqp` must run before anything else imports proxsuite: the choice is made when the
package is first imported. If proxsuite was imported first, the build already loaded is used and a
warning says that runs may not be bit-identical.
"""

from __future__ import annotations

import sys
import types
import warnings

__all__ = ["PORTABLE_MODULE", "load_proxqp"]

#: proxsuite's bindings without AVX (SSE2 packets: 16 bytes, which malloc's alignment always meets).
PORTABLE_MODULE = "proxsuite.proxsuite_pywrap"


def load_proxqp() -> types.ModuleType:
    """``proxsuite.proxqp`` from the portable build (see the module docstring); idempotent."""
    if "proxsuite" not in sys.modules:
        # proxsuite's __init__ asks proxsuite.instructionset which SIMD builds the CPU runs; answering
        # "none" for the duration of that import makes it load the portable build.
        name = "proxsuite.instructionset"
        answer_none = types.ModuleType(name)
        answer_none.has_AVX512F = answer_none.has_AVX2 = lambda: False
        sys.modules[name] = answer_none
        try:
            import proxsuite
        finally:
            del sys.modules[name]
        # Later `from proxsuite import instructionset` loads the real module.
        if getattr(proxsuite, "instructionset", None) is answer_none:
            del proxsuite.instructionset
    import proxsuite

    loaded = getattr(getattr(proxsuite, "_submodule", None), "__name__", None)
    if loaded != PORTABLE_MODULE:
        warnings.warn(
            f"proxsuite was imported before qp.proxsuite_build chose its portable build ({loaded} is loaded): "
            "ProxQP results depend on memory alignment and runs may not be bit-identical",
            RuntimeWarning,
            stacklevel=2,
        )
    return proxsuite.proxqp
