"""WBC solve time (build + QP) in a TSID-style loop: the state is integrated with the WBC's accelerations.

Always run as a smoke check with a loose bound (600 solves, median < 1.5 ms: CI machines are noisy).
``WBC_BENCH=1 pytest tests/test_wbc_timing.py -s`` runs the reported benchmark: 2000 timed solves after
100 warm-ups per case and prints median / p99.
"""

from __future__ import annotations

import os
import time

import numpy as np
import pinocchio as pin
import pytest

from robots import load_robot
from wbc.whole_body import WBCConfig, WBCReference, WholeBodyController

FULL = os.environ.get("WBC_BENCH") == "1"
N_WARM, N_TIMED = (100, 2000) if FULL else (50, 550)
DT = 0.002
STEP = 0.2  # trot half-period [s]


def run_loop(robot_name: str, gait: str, solver: str) -> tuple[np.ndarray, int, tuple[int, int, int]]:
    """Solve times [s] of the timed solves, failure count and the last QP size.

    Stand: base target = start + (0, 0.03, 0.02) sin(2 pi 0.25 t) (the TSID/placo anchor's motion).
    Trot (Go2): diagonal pairs alternate every 0.2 s in place, swing feet rise 6 cm on a sine arc.
    """
    robot = load_robot(robot_name)
    wbc = WholeBodyController(robot, WBCConfig(solver=solver, dt=DT))
    q, v = robot.q_nominal.copy(), np.zeros(robot.nv)
    nc = len(robot.contact_frame_ids)
    trot_pairs = [np.array([1, 0, 0, 1], dtype=bool), np.array([0, 1, 1, 0], dtype=bool)]
    masks = [np.ones(nc, dtype=bool)] if gait == "stand" else trot_pairs
    refs = [WBCReference.standing(robot, stance=m) for m in masks]
    p_base0, p_swing0 = refs[0].p_base_world.copy(), refs[0].p_swing_world.copy()
    amp, w = np.array([0.0, 0.03, 0.02]), 2 * np.pi * 0.25
    times, fails = [], 0
    for k in range(N_WARM + N_TIMED):
        t = k * DT
        ref = refs[int(t / STEP) % len(refs)]
        if gait == "stand":
            ref.p_base_world = p_base0 + amp * np.sin(w * t)
            ref.v_base_world = amp * w * np.cos(w * t)
            ref.a_base_world = -amp * w * w * np.sin(w * t)
        else:
            s = (t % STEP) / STEP
            ref.p_swing_world = p_swing0 + np.array([0.0, 0.0, 0.06 * np.sin(np.pi * s)])
            ref.v_swing_world = np.tile([0.0, 0.0, 0.06 * np.pi / STEP * np.cos(np.pi * s)], (len(p_swing0), 1))
        t0 = time.perf_counter()
        sol = wbc.solve(q, v, ref)
        elapsed = time.perf_counter() - t0
        if k >= N_WARM:
            times.append(elapsed)
            fails += not sol.success
        v = v + sol.a * DT
        q = pin.integrate(robot.model, q, v * DT)
    return np.array(times), fails, sol.problem.dims


@pytest.mark.parametrize(
    ("robot_name", "gait", "solver"),
    [("go2", "stand", "proxqp"), ("go2", "trot", "proxqp"), ("g1", "stand", "proxqp")]
    + ([("go2", "stand", "daqp"), ("go2", "trot", "daqp"), ("g1", "stand", "daqp")] if FULL else []),
)
def test_solve_time(robot_name: str, gait: str, solver: str) -> None:
    times, fails, dims = run_loop(robot_name, gait, solver)
    median, p99 = np.median(times) * 1e6, np.percentile(times, 99) * 1e6
    print(
        f"\n{robot_name} {gait} {solver}: QP (n, n_eq, n_in) = {dims}, median {median:.0f} us, "
        f"p99 {p99:.0f} us, failures {fails}/{len(times)}"
    )
    assert fails == 0
    assert median < 1500.0
