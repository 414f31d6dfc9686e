"""In-process A/B of the fast single-robot path against the code it replaced, on captured closed-loop states.

    python benchmarks/wbc_fast_ab.py [--robot go2|g1] [--steps 300] [--rounds 5] [--json OUT]

A closed-loop walk (the robot's default classical controller, profile_control's command) is run and
every control step's WBC inputs (q, v, reference) are captured. Then, alternating A and B ``--rounds``
times on the same captured steps in one process (a shared machine's load hits both alike), it times
the parts this path changed against their previous form, still in the tree:

    kinematics   A: mpc.srb_state (centerOfMass) + framesForwardKinematics + the WBC's computeAllTerms;
                 B: the one computeAllTerms pass (WholeBodyController.update_state) and the MPC state from it
    WBC build    A: the task objects + wbc.qp.build_qp (``build_reference``, with its computeAllTerms);
                 B: update_state + the preallocated assembly (wbc/assembly.py)
    WBC          the same inside WholeBodyController.solve (checks, ProxQP, torques included)
    swing        A: SwingTrajectory.retarget + evaluate in numpy (``git show e445d96:mpc/swing.py``, loaded
                 from --old-swing when given); B: retarget_evaluate in floats

Figures: per part, the median over steps of the per-step time [us], lowest over the rounds.
"""

from __future__ import annotations

import argparse
import importlib.util
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from mpc import SwingTrajectory, srb_state, srb_state_from_com
from robots import load_robot
from robots.io import atomic_write_json
from robots.sim import Simulator, constant_command
from wbc import ClassicalController

DEFAULT_VX = {"go2": 0.5, "g1": 0.3}


def capture(robot_name: str, steps: int) -> tuple[ClassicalController, list]:
    robot = load_robot(robot_name)
    ctrl = ClassicalController(robot)
    seen = []
    solve = ctrl.wbc.solve

    def spy(q, v, ref, **kw):
        seen.append((q.copy(), v.copy(), ref))
        return solve(q, v, ref, **kw)

    ctrl.wbc.solve = spy
    sim = Simulator(robot, ctrl, command=constant_command(DEFAULT_VX.get(robot_name, 0.3), 0.0, 0.0))
    sim.run(2.0 + steps * ctrl.control_dt)
    ctrl.wbc.solve = solve
    return ctrl, seen[-steps:]


def _median_us(fn, items) -> float:
    ts = []
    for it in items:
        t0 = time.perf_counter_ns()
        fn(*it)
        ts.append(time.perf_counter_ns() - t0)
    return float(np.median(ts)) / 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", default="go2")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--old-swing", help="path of the previous mpc/swing.py (numpy form) for the swing A/B")
    parser.add_argument("--json")
    args = parser.parse_args()
    ctrl, steps = capture(args.robot, args.steps)
    robot, wbc = ctrl.robot, ctrl.wbc
    model, data = robot.model, robot.model.createData()
    frames = tuple(dict.fromkeys((*robot.contact_frame_ids, *wbc.swing_frame_ids)))

    def kin_a(q, v, ref):
        srb_state(model, data, q, v)
        pin.framesForwardKinematics(model, data, q)
        [data.oMf[f].translation for f in robot.contact_frame_ids]
        [data.oMf[f].translation for f in wbc.swing_frame_ids]
        wbc.update_state(q, v)

    def kin_b(q, v, ref):
        wbc.update_state(q, v)
        d = wbc.state.data
        srb_state_from_com(q, v, d)
        np.array([d.oMf[f].translation for f in frames])

    fast_build = wbc.build

    def wbc_a(q, v, ref):
        wbc.build = lambda q, v, r, state_ready=False: wbc.build_reference(q, v, r)
        try:
            wbc.solve(q, v, ref)
        finally:
            wbc.build = fast_build

    def wbc_b(q, v, ref):
        wbc.update_state(q, v)
        wbc.solve(q, v, ref, state_ready=True)

    def build_a(q, v, ref):
        wbc.build_reference(q, v, ref)

    def build_b(q, v, ref):
        wbc.update_state(q, v)
        wbc.build(q, v, ref, state_ready=True)

    parts = {
        "kinematics": (kin_a, kin_b),
        "WBC QP build (+ update)": (build_a, build_b),
        "WBC (update + solve)": (wbc_a, wbc_b),
    }
    swing_items = None
    if args.old_swing:
        spec = importlib.util.spec_from_file_location("_old_swing", args.old_swing)
        old = importlib.util.module_from_spec(spec)
        sys.modules["_old_swing"] = old  # dataclasses look their module up
        spec.loader.exec_module(old)
        rng = np.random.default_rng(0)
        p0, pf = np.array([0.2, 0.1, 0.02]), np.array([0.3, 0.12, 0.02])
        trajs_a = [old.SwingTrajectory(p0, pf, 0.25) for _ in range(args.steps)]
        trajs_b = [SwingTrajectory(p0, pf, 0.25) for _ in range(args.steps)]
        swing_items = [(float(t), pf + 0.01 * rng.standard_normal(3)) for t in rng.uniform(0.0, 0.2, args.steps)]

        def sw_a(i, t, target):
            trajs_a[i].retarget(t, target)
            trajs_a[i].evaluate(t)

        def sw_b(i, t, target):
            trajs_b[i].retarget_evaluate(t, target)

        parts["swing (one foot)"] = (sw_a, sw_b)
    best = {name: [np.inf, np.inf] for name in parts}
    for _ in range(args.rounds):
        for name, (fa, fb) in parts.items():
            items = [(i, *it) for i, it in enumerate(swing_items)] if name.startswith("swing") else steps
            for k, fn in enumerate((fa, fb)):
                best[name][k] = min(best[name][k], _median_us(fn, items))
    out = {"robot": args.robot, "steps": len(steps), "rounds": args.rounds, "parts_us": {}}
    print(f"{args.robot}: {len(steps)} captured steps, lowest of {args.rounds} alternated rounds (median us)")
    for name, (a, b) in best.items():
        out["parts_us"][name] = {"before": a, "after": b, "ratio": a / b}
        print(f"  {name:24s} before {a:8.1f}  after {b:8.1f}  ({a / b:.2f}x)")
    if args.json:
        atomic_write_json(args.json, out, indent=2)


if __name__ == "__main__":
    main()
