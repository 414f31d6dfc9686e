"""WBC joint position limits (``WBCConfig.joint_limit_horizon_s``, opt-in): real G1 model, real solver.

A G1 standing on one leg with its stance knee 0.05 rad from the lower limit and straightening at 6 rad/s,
asked to raise the base 6 cm (the task that straightened the knees in the push and latency falls of
docs/results/g1_push13/notes.md): without the bounds the QP straightens the knee past its limit within
the horizon, with them every joint's ``q + qd h + a h^2 / 2`` stays within the limits less the margin.
"""

from __future__ import annotations

import numpy as np
import pytest

from robots import load_robot
from wbc.whole_body import WBCConfig, WBCReference, WholeBodyController

H = 0.1  # [s] horizon of the bounds
MARGIN = 0.02  # [rad]


def knee_case(wbc: WholeBodyController) -> tuple[np.ndarray, np.ndarray, WBCReference]:
    """(q, v, reference): left single support, left knee near its lower limit and extending, base up 6 cm."""
    robot = wbc.robot
    knee = robot.joint_names.index("left_knee_joint")
    q = robot.q_nominal.copy()
    q[7 + knee] = robot.model.lowerPositionLimit[7 + knee] + 0.05
    v = np.zeros(robot.model.nv)
    v[6 + knee] = -6.0  # [rad/s] toward the lower limit (a knee straightening at touchdown)
    stance = np.array([True] * 4 + [False] * 4)
    ref = WBCReference.standing(robot, stance=stance)
    ref.p_base_world = ref.p_base_world + np.array([0.0, 0.0, 0.06])
    return q, v, ref


@pytest.fixture(scope="module")
def g1():
    return load_robot("g1")


def test_bounds_keep_every_joint_within_its_limits(g1) -> None:
    wbc = WholeBodyController(g1, WBCConfig(dt=0.004, joint_limit_horizon_s=H, joint_limit_margin=MARGIN))
    q, v, ref = knee_case(wbc)
    sol = wbc.solve(q, v, ref)
    assert sol.success, sol.status
    ahead = q[7:] + v[6:] * H + 0.5 * sol.a[6:] * H * H
    lo, hi = g1.model.lowerPositionLimit[7:], g1.model.upperPositionLimit[7:]
    assert np.all(ahead >= lo + MARGIN - 1e-6)
    assert np.all(ahead <= hi - MARGIN + 1e-6)
    # The knee is decelerated: at least the stopping acceleration 2 (lo + m - q - v h) / h^2 > 0.
    knee = g1.joint_names.index("left_knee_joint")
    assert sol.a[6 + knee] >= 2.0 * (lo[knee] + MARGIN - q[7 + knee] - v[6 + knee] * H) / H**2 - 1e-6 > 0.0


def test_without_bounds_the_knee_runs_past_its_limit(g1) -> None:
    wbc = WholeBodyController(g1, WBCConfig(dt=0.004))
    q, v, ref = knee_case(wbc)
    sol = wbc.solve(q, v, ref)
    assert sol.success, sol.status
    knee = g1.joint_names.index("left_knee_joint")
    ahead = q[7 + knee] + v[6 + knee] * H + 0.5 * sol.a[6 + knee] * H * H
    assert ahead < g1.model.lowerPositionLimit[7 + knee]


def test_reference_build_carries_the_same_bounds(g1) -> None:
    wbc = WholeBodyController(g1, WBCConfig(dt=0.004, joint_limit_horizon_s=H))
    q, v, ref = knee_case(wbc)
    fast, _ = wbc.build(q, v, ref)
    slow, _ = wbc.build_reference(q, v, ref)
    np.testing.assert_array_equal(fast.lb, slow.lb)
    np.testing.assert_array_equal(fast.ub, slow.ub)
    assert np.all(fast.lb < fast.ub)


@pytest.mark.parametrize(
    "kwargs", [{"joint_limit_horizon_s": 0.0}, {"joint_limit_horizon_s": np.nan}, {"joint_limit_margin": -0.1}]
)
def test_config_is_validated(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        WBCConfig(**kwargs)


def test_batched_wbc_refuses_the_joint_limits(g1) -> None:
    from dataclasses import replace

    from wbc.batched import BatchedClassicalController
    from wbc.classical import default_classical_config

    cfg = default_classical_config(g1)
    cfg = replace(cfg, wbc=replace(cfg.wbc, joint_limit_horizon_s=H))
    with pytest.raises(ValueError, match="joint_limit_horizon_s"):
        BatchedClassicalController(g1, n=1, config=cfg)
