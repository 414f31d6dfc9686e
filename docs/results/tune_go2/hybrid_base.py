"""The shipped Go2 residual on the *tuned* classical base (it was trained on the untuned one), issue 21.

``hybrid`` runs the residual on the base recorded in its metadata (``full_rate_classical_factory``: the
profile's, untuned, config at full rate). This script registers ``hybrid_tuned_base``: the same policy on
the classical controller with the shipped tuned parameters (``wbc/tuned/go2.json``), and runs the
comparison's scenarios on it, so that the two bases can be compared on the same episodes:

    PYTHONPATH=$PWD OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 python docs/results/tune_go2/hybrid_base.py \
        --seeds 3 --workers 2 --out out/compare_go2_hybrid_tuned_base

The registration is at module level: the comparison's spawned workers import this file again.
"""

from __future__ import annotations

import argparse

from hwbc.compare import compare
from hwbc.runner import CONTROLLERS, default_policy
from robots import Robot


def _tuned_base(robot: Robot):
    from wbc import ClassicalController
    from wbc.search_space import classical_config

    return ClassicalController(robot, config=classical_config(robot, "tuned"))


def _hybrid_tuned_base(robot: Robot, policy: str | None = None, **_: object):
    import warnings

    from rl_residual.policy import ResidualPolicyController

    with warnings.catch_warnings():  # "trained on top of full_rate_classical_factory": the point here
        warnings.simplefilter("ignore")
        c = ResidualPolicyController(robot, policy or default_policy(robot.config.name), classical_factory=_tuned_base)
    c.name = "hybrid_tuned_base"
    return c


CONTROLLERS["hybrid_tuned_base"] = _hybrid_tuned_base

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scenarios", default="all")
    ap.add_argument("--out", default="out/compare_go2_hybrid_tuned_base")
    a = ap.parse_args()
    scenarios = a.scenarios if a.scenarios == "all" else a.scenarios.split(",")
    compare("go2", ["hybrid_tuned_base"], scenarios, a.seeds, a.out, workers=a.workers, plots=False)
