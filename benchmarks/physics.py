"""Raw MuJoCo step time of each robot's scene (standing: PD + gravity compensation), medians over repeats.

python benchmarks/physics.py [--steps 4000] [--repeats 5] [--json out.json]
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # small matrices: no threaded BLAS/OpenMP
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import time

import mujoco
import numpy as np

from robots import apply_actuator_law, available_robots, load_robot
from robots.io import atomic_write_json
from robots.sim import Simulator
from wbc import StandController


def time_mj_step(robot_name: str, steps: int, repeats: int) -> dict:
    """Median and p99 of one ``mj_step`` [us] and of one step plus the Python actuator law [us]."""
    robot = load_robot(robot_name)
    m = robot.mj_model
    stand = StandController(robot)
    sim = Simulator(robot, stand)
    d = sim.data
    cmd = stand.compute(sim.observe(), 0.0)
    for _ in range(500):  # settle on the floor
        d.ctrl[robot.mj_ctrl_idx] = apply_actuator_law(
            cmd, d.qpos[robot.mj_qpos_idx], d.qvel[robot.mj_qvel_idx], robot.limits.tau_max
        )
        mujoco.mj_step(m, d)
    raw, with_law = [], []
    for _ in range(repeats):
        for k in range(steps):
            if k % 10 == 0:  # the stand controller at 50 Hz, outside the timed region
                cmd = stand.compute(sim.observe(), d.time)
            t0 = time.perf_counter()
            mujoco.mj_step(m, d)
            t1 = time.perf_counter()
            d.ctrl[robot.mj_ctrl_idx] = apply_actuator_law(
                cmd, d.qpos[robot.mj_qpos_idx], d.qvel[robot.mj_qvel_idx], robot.limits.tau_max
            )
            t2 = time.perf_counter()
            raw.append(t1 - t0)
            with_law.append(t2 - t0)
    raw_us, law_us = np.array(raw) * 1e6, np.array(with_law) * 1e6
    return {
        "robot": robot_name,
        "ncon": int(d.ncon),
        "mj_step_us_median": float(np.median(raw_us)),
        "mj_step_us_p99": float(np.percentile(raw_us, 99)),
        "step_plus_actuator_law_us_median": float(np.median(law_us)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=4000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", help="write the figures to this file")
    args = parser.parse_args()
    rows = [time_mj_step(r, args.steps, args.repeats) for r in available_robots()]
    print(f"{'robot':6s} {'ncon':>4s} {'mj_step median us':>18s} {'p99 us':>8s} {'+ actuator law us':>18s}")
    for r in rows:
        us = (r["mj_step_us_median"], r["mj_step_us_p99"], r["step_plus_actuator_law_us_median"])
        print(f"{r['robot']:6s} {r['ncon']:4d} {us[0]:18.1f} {us[1]:8.1f} {us[2]:18.1f}")
    if args.json:
        atomic_write_json(args.json, rows, indent=2)


if __name__ == "__main__":
    main()
