"""Timing of the convex MPC: ``python -m benchmarks.mpc_solve [go2|g1] [gait]``.

Prints median / p99 of the full solve (build + ProxQP + wrap) over gait cycles at the nominal pose,
with a 0.3 m/s, 0.2 rad/s command.
Run with ``OPENBLAS_NUM_THREADS=1``: OpenBLAS threads on these small GEMMs cost more than they save.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from mpc.convex_mpc import ConvexMPC, MPCConfig, SRBModel, reference_trajectory, srb_state
from mpc.gait import GaitScheduler, get_gait


def benchmark(robot_name: str = "go2", gait_name: str = "stand", n_solves: int = 400) -> dict[str, float]:
    """Median and p99 [s] of ``ConvexMPC.solve`` (wall and thread CPU time) and of its build and solver parts.

    The CPU time is what the solve costs when other processes share the cores.
    """
    from robots import load_robot

    robot = load_robot(robot_name)
    data = robot.model.createData()
    config = MPCConfig.for_robot(robot)
    mpc = ConvexMPC(SRBModel.from_robot(robot), config, len(robot.contact_names))
    sched = GaitScheduler(get_gait(gait_name, len(robot.config.feet)))
    x0 = srb_state(robot.model, data, robot.q_nominal, np.zeros(robot.model.nv))
    x_ref = reference_trajectory(x0, np.array([0.3, 0.0]), 0.2, float(x0[5]), config.horizon, config.dt)
    p_contact = robot.contact_positions(robot.q_nominal)
    total, cpu, build, solve = [], [], [], []
    for i in range(n_solves):
        plan = sched.contact_plan(i * config.dt, config.dt, config.horizon)[:, robot.contact_foot_index]
        t0, c0 = time.perf_counter(), time.thread_time()
        sol = mpc.solve(x0, x_ref, plan, p_contact)
        total.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
        build.append(sol.build_time_s)
        solve.append(sol.solve_time_s)
        if not sol.success:
            raise RuntimeError(f"MPC failed at solve {i}: {sol.status}")
    out = {}
    for name, values in (("total", total), ("total_cpu", cpu), ("build", build), ("solver", solve)):
        v = np.asarray(values[20:])  # skip the first cycle's solver creations
        out[f"{name}_median_s"] = float(np.median(v))
        out[f"{name}_p99_s"] = float(np.percentile(v, 99))
    return out


def main() -> None:
    robot_name = sys.argv[1] if len(sys.argv) > 1 else "go2"
    gait_name = sys.argv[2] if len(sys.argv) > 2 else "stand"
    res = benchmark(robot_name, gait_name)
    print(f"{robot_name} {gait_name}: " + ", ".join(f"{k} {v * 1e3:.3f} ms" for k, v in res.items()))


if __name__ == "__main__":
    main()
