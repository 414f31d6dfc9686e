"""WBC solve time (build + QP) in a TSID-style loop: the state is integrated with the WBC's accelerations.

By default only the loop's physics runs (no failed solve, the base follows its target). The wall-clock
bound (600 solves, median < 1.5 ms) is a ``benchmark`` test, off by default: ``pytest -m benchmark``
(``make bench-tests``). ``WBC_BENCH=1 pytest -m benchmark tests/test_wbc_timing.py -s`` runs the
reported benchmark: 2000 timed solves after 100 warm-ups per case, and prints median / p99.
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
# Largest base position error over the loop: measured 0.2 cm (Go2 stand), 1.1 cm (Go2 trot), 0.6 cm
# (G1 stand); the stand target moves 2.5 cm over the 0.4 s loop, so a WBC that ignored it would fail.
ERR_BASE_MAX_M = 0.02


def run_loop(
    robot_name: str, gait: str, solver: str, n_warm: int = N_WARM, n_timed: int = N_TIMED
) -> tuple[np.ndarray, int, tuple[int, int, int], float]:
    """Solve times [s] of the timed solves, failure count, the last QP size and the largest base
    position error [m] against its target over the timed solves.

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
    times, fails, err_base = [], 0, 0.0
    for k in range(n_warm + n_timed):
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
        if k >= n_warm:
            times.append(elapsed)
            fails += not sol.success
            err_base = max(err_base, float(np.linalg.norm(q[:3] - ref.p_base_world)))
        v = v + sol.a * DT
        q = pin.integrate(robot.model, q, v * DT)
    return np.array(times), fails, sol.problem.dims, err_base


@pytest.mark.parametrize(("robot_name", "gait"), [("go2", "stand"), ("go2", "trot"), ("g1", "stand")])
def test_loop_solves_and_tracks(robot_name: str, gait: str) -> None:
    _, fails, _, err_base = run_loop(robot_name, gait, "proxqp", n_warm=50, n_timed=150)
    assert fails == 0
    assert err_base < ERR_BASE_MAX_M, err_base


@pytest.mark.parametrize(
    ("robot_name", "gait", "solver"),
    [("go2", "stand", "proxqp"), ("go2", "trot", "proxqp"), ("g1", "stand", "proxqp")]
    + ([("go2", "stand", "daqp"), ("go2", "trot", "daqp"), ("g1", "stand", "daqp")] if FULL else []),
)
@pytest.mark.benchmark
def test_solve_time(robot_name: str, gait: str, solver: str) -> None:
    times, fails, dims, _ = run_loop(robot_name, gait, solver)
    median, p99 = np.median(times) * 1e6, np.percentile(times, 99) * 1e6
    print(
        f"\n{robot_name} {gait} {solver}: QP (n, n_eq, n_in) = {dims}, median {median:.0f} us, "
        f"p99 {p99:.0f} us, failures {fails}/{len(times)}"
    )
    assert fails == 0
    assert median < 1500.0
