"""hybrid-wbc command line and experiment layer (sits on robots, mpc, wbc and rl_residual)."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

__all__ = ["EpisodeSpec", "make_controller", "run_episode"]

if TYPE_CHECKING:
    from hwbc.runner import EpisodeSpec, make_controller, run_episode


def __getattr__(name: str) -> object:
    # PEP 562: hwbc.runner imports mujoco and pinocchio; `import hwbc.cli` (`hwbc --help`) needs neither.
    if name in __all__:
        return getattr(importlib.import_module("hwbc.runner"), name)
    raise AttributeError(f"module 'hwbc' has no attribute {name!r}")
