"""Controller timings, measured in one run: MPC and WBC solves, a full control step, the closed-loop
real-time factor, the raw ``mj_step`` time, and placo's DynamicsSolver on the same standing task.

    python benchmarks/controllers.py [--robot go2] [--duration 10] [--vx 0.5] [--json out.json]

Medians and p99 are over every call of the closed-loop run (trotting at ``--vx``); the standing
WBC is timed on repeated solves of the nominal standing problem (warm-started), beside placo.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # small matrices: no threaded BLAS/OpenMP
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.physics import time_mj_step
from robots import load_robot
from robots.io import atomic_write_json
from robots.sim import Simulator, constant_command
from wbc import ClassicalController, WBCReference, WholeBodyController
from wbc.search_space import classical_config


class _Timed:
    """Wraps a bound method and records its wall time per call [s]."""

    def __init__(self, fn):
        self.fn = fn
        self.times: list[float] = []

    def __call__(self, *args, **kwargs):
        t0 = time.perf_counter()
        out = self.fn(*args, **kwargs)
        self.times.append(time.perf_counter() - t0)
        return out


def _stats_ms(times: list[float]) -> tuple[float, float]:
    a = np.asarray(times) * 1e3
    return float(np.median(a)), float(np.percentile(a, 99))


def closed_loop(robot_name: str, duration: float, vx: float) -> dict:
    robot = load_robot(robot_name)
    # The ``classical`` controller's config (the shipped tuned parameters where they are the default).
    controller = ClassicalController(robot, config=classical_config(robot))
    mpc_timer = _Timed(controller.mpc.solve)
    wbc_timer = _Timed(controller.wbc.solve)
    controller.mpc.solve = mpc_timer
    controller.wbc.solve = wbc_timer
    sim = Simulator(robot, controller, command=constant_command(vx, 0.0, 0.0))
    t0 = time.perf_counter()
    log = sim.run(duration)
    wall = time.perf_counter() - t0
    mpc_med, mpc_p99 = _stats_ms(mpc_timer.times)
    wbc_med, wbc_p99 = _stats_ms(wbc_timer.times)
    step_med, step_p99 = _stats_ms(log.control_time_s)
    return {
        "fell": bool(sim.fell),
        "simulated_s": float(log.n * robot.dt),
        "mpc_hz": 1.0 / (controller.config.control_dt * controller.config.mpc_every),
        "wbc_hz": 1.0 / controller.config.control_dt,
        "mpc_solve_ms_median": mpc_med,
        "mpc_solve_ms_p99": mpc_p99,
        "wbc_solve_ms_median": wbc_med,
        "wbc_solve_ms_p99": wbc_p99,
        "control_step_ms_median": step_med,
        "control_step_ms_p99": step_p99,
        "realtime_factor": float(log.n * robot.dt / wall),
        "qp_failures": controller.info()["qp_failures"],
    }


def standing_wbc(robot_name: str, n: int) -> dict:
    """Our WBC on the standing problem (all contacts, hold the nominal pose), repeated n times."""
    robot = load_robot(robot_name)
    wbc = WholeBodyController(robot)
    ref = WBCReference.standing(robot)
    q, v = robot.q_nominal, np.zeros(robot.nv)
    for _ in range(50):
        wbc.solve(q, v, ref)
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        wbc.solve(q, v, ref)
        times.append(time.perf_counter() - t0)
    med, p99 = _stats_ms(times)
    return {"wbc_standing_ms_median": med, "wbc_standing_ms_p99": p99}


def placo_standing(robot_name: str, n: int) -> dict:
    """placo's DynamicsSolver on the same standing task (point contacts, CoM/base + posture tasks)."""
    try:
        from benchmarks.crosscheck.placo_wbc import placo_standing_solver
    except ImportError as exc:  # placo is a dependency, but keep the benchmark usable without it
        return {"placo_wbc_ms_median": None, "placo_error": str(exc)}
    robot = load_robot(robot_name)
    step = placo_standing_solver(robot)
    for _ in range(50):
        step()
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        step()
        times.append(time.perf_counter() - t0)
    med, p99 = _stats_ms(times)
    return {"placo_wbc_ms_median": med, "placo_wbc_ms_p99": p99}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", default="go2")
    parser.add_argument("--duration", type=float, default=10.0, help="closed-loop simulated time [s]")
    parser.add_argument("--vx", type=float, default=0.5, help="forward command of the closed-loop run [m/s]")
    parser.add_argument("--solves", type=int, default=2000, help="standing WBC / placo solves")
    parser.add_argument("--json", help="write the figures to this file")
    args = parser.parse_args()

    out = {"robot": args.robot, "vx": args.vx}
    phys = time_mj_step(args.robot, steps=4000, repeats=3)
    out["mj_step_us_median"] = phys["mj_step_us_median"]
    out["mj_step_us_p99"] = phys["mj_step_us_p99"]
    out.update(closed_loop(args.robot, args.duration, args.vx))
    out.update(standing_wbc(args.robot, args.solves))
    out.update(placo_standing(args.robot, args.solves))
    if out.get("placo_wbc_ms_median"):
        out["wbc_standing_over_placo"] = out["wbc_standing_ms_median"] / out["placo_wbc_ms_median"]

    print(f"{args.robot}: closed loop at vx = {args.vx} m/s for {out['simulated_s']:.1f} s, fell = {out['fell']}")
    rows = [
        ("mj_step (raw physics)", out["mj_step_us_median"] / 1e3, out["mj_step_us_p99"] / 1e3),
        (f"MPC solve ({out['mpc_hz']:.0f} Hz)", out["mpc_solve_ms_median"], out["mpc_solve_ms_p99"]),
        (f"WBC solve ({out['wbc_hz']:.0f} Hz)", out["wbc_solve_ms_median"], out["wbc_solve_ms_p99"]),
        ("full control step", out["control_step_ms_median"], out["control_step_ms_p99"]),
        ("WBC standing (ours)", out["wbc_standing_ms_median"], out["wbc_standing_ms_p99"]),
        ("WBC standing (placo)", out.get("placo_wbc_ms_median"), out.get("placo_wbc_ms_p99")),
    ]
    print(f"{'':28s} {'median ms':>10s} {'p99 ms':>10s}")
    for name, med, p99 in rows:
        if med is None:
            print(f"{name:28s} {'n/a':>10s}")
        else:
            print(f"{name:28s} {med:10.4f} {p99:10.4f}")
    print(f"closed-loop real-time factor: {out['realtime_factor']:.2f}x   QP failures: {out['qp_failures']}")
    if out.get("wbc_standing_over_placo"):
        print(f"standing WBC ours / placo: {out['wbc_standing_over_placo']:.2f}")
    if args.json:
        atomic_write_json(args.json, out, indent=2)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
