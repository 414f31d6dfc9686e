"""Sequential ProxQPSolvers vs one BatchProxQP (proxsuite BatchQP + solve_in_parallel) on real QPs.

    python benchmarks/batched_qp.py [--robot go2|g1] [--sizes 1 4 16 64] [--steps 30] [--json]

The QPs are captured from a closed loop of the classical controller (``hwbc run``'s controller, trot at
0.5 m/s for Go2, walk at 0.3 m/s for G1): the WBC's QPs (Go2: 24 variables in trot) and the MPC's. Each
of the N streams replays the captured sequence from its own offset (its own warm starts). The MPC's QP
carries box bounds, which proxsuite 0.8's BatchQP cannot hold, so here both paths solve its box-free
form (the f_z bounds as extra C rows; same minimiser). For every N, the two paths run interleaved in one
process on the same problems: ``sequential`` (N ProxQPSolvers, one after the other) and ``batch_t1`` /
``batch_t2`` (one ``BatchProxQP.solve`` call with 1 / 2 threads); times are per call (all N problems),
median over the steps [us]. The machine may be shared: read the ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

# One BLAS thread (as hwbc sets): the only threads measured here are solve_in_parallel's.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from qp import BatchProxQP, ProxQPSolver, QPProblem


def capture(robot_name: str, duration: float) -> tuple[list[QPProblem], list[tuple[QPProblem, np.ndarray | None]]]:
    """WBC problems and (box-free MPC problem, warm start) pairs from a closed loop."""
    from robots import load_robot
    from robots.sim import Simulator, constant_command
    from wbc import ClassicalController

    robot = load_robot(robot_name)
    controller = ClassicalController(robot)
    wbc_problems: list[QPProblem] = []
    mpc_problems: list[tuple[QPProblem, np.ndarray | None]] = []
    wbc_solve, mpc_solve = controller.wbc.solver.solve, controller.mpc._solver.solve

    def wbc_rec(problem, **kw):
        wbc_problems.append(problem)
        return wbc_solve(problem, **kw)

    def mpc_rec(problem, **kw):
        mpc_problems.append((rows_form(problem), kw.get("x0")))
        return mpc_solve(problem, **kw)

    controller.wbc.solver.solve = wbc_rec
    controller.mpc._solver.solve = mpc_rec
    vx = 0.5 if robot_name == "go2" else 0.3
    Simulator(robot, controller, command=constant_command(vx, 0.0, 0.0)).run(duration)
    return wbc_problems, mpc_problems


def rows_form(p: QPProblem) -> QPProblem:
    """The problem with its finite box bounds moved into C rows (no box)."""
    if p.lb is None:
        return p
    keep = np.isfinite(p.lb) | np.isfinite(p.ub)
    eye = np.eye(p.H.shape[0])[keep]
    return QPProblem(
        p.H, p.g, p.A_eq, p.b_eq, np.vstack([p.C, eye]), np.concatenate([p.l, p.lb[keep]]),
        np.concatenate([p.u, p.ub[keep]]),
    )  # fmt: skip


def bench(stream: list, n: int, steps: int, settings: dict, given: bool) -> dict:
    """Median per-call time [us] of the sequential and batched paths for n streams, and their agreement."""
    offsets = [(7 * i) % max(1, len(stream) - steps) for i in range(n)]
    seq = [ProxQPSolver(**settings) for _ in range(n)]
    batches = {t: BatchProxQP(n, **settings) for t in (1, 2)}
    times: dict[str, list[float]] = {"sequential": [], "batch_t1": [], "batch_t2": []}
    max_diff = 0.0
    for k in range(steps):
        items = [stream[o + k] for o in offsets]
        problems = [p for p, _ in items]
        x0s = [x for _, x in items] if given else None
        t0 = time.perf_counter()
        starts = x0s if x0s is not None else [None] * n
        ref = [s.solve(p, checked=True, x0=x) for s, p, x in zip(seq, problems, starts)]
        times["sequential"].append(time.perf_counter() - t0)
        for t, batch in batches.items():
            t0 = time.perf_counter()
            out = batch.solve(problems, x0s=x0s, num_threads=t, checked=True)
            times[f"batch_t{t}"].append(time.perf_counter() - t0)
            max_diff = max(max_diff, max(float(np.max(np.abs(a.x - b.x), initial=0.0)) for a, b in zip(out, ref)))
    # The first call of every stream is a cold init (sequential in both paths): left out.
    med = {k: float(np.median(v[1:]) * 1e6) if len(v) > 1 else float(v[0] * 1e6) for k, v in times.items()}
    return {
        "n": n,
        "n_variables": problems[0].dims[0],
        **{f"{k}_us": v for k, v in med.items()},
        "speedup_t1": med["sequential"] / med["batch_t1"],
        "speedup_t2": med["sequential"] / med["batch_t2"],
        "max_abs_diff_x": max_diff,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robot", default="go2", choices=["go2", "g1"])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 4, 16, 64])
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--capture-s", type=float, default=1.0, help="closed-loop seconds captured")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.steps < 2 or any(n < 1 for n in args.sizes) or not args.capture_s > 0.0:
        print("batched_qp: need --steps >= 2, --sizes >= 1, --capture-s > 0", file=sys.stderr)
        return 2
    wbc, mpc = capture(args.robot, args.capture_s)
    if len(wbc) <= args.steps or len(mpc) <= args.steps:
        print(f"batched_qp: {len(wbc)} WBC / {len(mpc)} MPC QPs captured, need > --steps", file=sys.stderr)
        return 2
    wbc_settings = {"max_iter": 20, "max_iter_in": 20}
    mpc_settings = {"eps_abs": 1e-6, "max_iter": 100, "max_iter_in": 100, "warm_start": "given",
                    "eps_infeasible": 1e-12, "max_cached": 32}  # fmt: skip
    out = {
        "robot": args.robot,
        "wbc": [bench([(p, None) for p in wbc], n, args.steps, wbc_settings, False) for n in args.sizes],
        "mpc_rows_form": [bench(mpc, n, min(args.steps, len(mpc) - 1), mpc_settings, True) for n in args.sizes],
    }
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for part in ("wbc", "mpc_rows_form"):
            print(f"{args.robot} {part}: per call [us] (median), speed-up over sequential")
            for r in out[part]:
                print(
                    f"  N={r['n']:3d} (n={r['n_variables']:3d}): sequential {r['sequential_us']:9.0f}  "
                    f"batch 1 thread {r['batch_t1_us']:9.0f} ({r['speedup_t1']:.2f}x)  "
                    f"2 threads {r['batch_t2_us']:9.0f} ({r['speedup_t2']:.2f}x)  max |dx| {r['max_abs_diff_x']:.1e}"
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
