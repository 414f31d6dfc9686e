"""Where the batched classical controller's time goes, per robot per control step, beside N independent
controllers on the same states in the same process.

python benchmarks/profile_batched.py [--robot go2|g1] [--robots 16] [--duration 2] [--qp sequential|pool]
    [--clock cpu|wall] [--json out.json]

N robots walk (Go2 trot, G1 walk; commands spread over the walking range, a push each, so that their
contact states differ) in their own MuJoCo plants, driven by one
:class:`wbc.batched.BatchedClassicalController`; at every control step N independent
:class:`wbc.ClassicalController` compute the commands of the same states (checked equal), timed
alternately with the batched call. Stages of the batched step, summed over the robots and divided by
robots x steps [us]: the per-robot stages of :meth:`ClassicalController._compute_begin` (state +
kinematics, command + contacts, footholds + swing, MPC assembly + solve at its rate), the WBC reference,
the grouped WBC assembly (``BatchedClassicalController.timing["wbc_assembly"]``: targets, frame-term
copies, one :func:`wbc.assembly.assemble` per stance group, checks) and the WBC solves with the
solution's unpacking; the output stage (PD gains, the friction observers: one update of every robot's
row per step, ``BatchedClassicalController._observed_outputs``; the commands). ``mj_step`` per robot in
the same run. ``--clock cpu`` (default) times thread CPU time, which other jobs on the cores hardly move.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import mujoco
import numpy as np

from robots import load_robot
from robots.io import atomic_write_json
from robots.plant import Perturbations, Plant, Push
from wbc import ClassicalController
from wbc.batched import BatchedClassicalController

STAGES = (
    ("_stage_state", "state + kinematics"),
    ("_stage_command", "command + contacts"),
    ("_stage_contacts", "command + contacts"),
    ("_stage_reference", "command + contacts"),
    ("_stage_footholds", "footholds + swing"),
    ("_stage_swing", "footholds + swing"),
    ("_solve_mpc", "MPC assembly + solve"),
    ("_wbc_reference", "WBC reference"),
    ("_stage_output", "command output"),
)


def _wrap(obj: object, attr: str, key: str, acc: dict[str, float], clock) -> None:
    fn = getattr(obj, attr)

    def timed(*args, **kwargs):
        t0 = clock()
        out = fn(*args, **kwargs)
        acc[key] = acc.get(key, 0.0) + clock() - t0
        return out

    setattr(obj, attr, timed)


def profile(robot_name: str, n: int, duration_s: float, qp: str, clock_name: str, seed: int = 0) -> dict:
    """Run the closed loop; returns per-robot-per-step figures [us] and the equality check."""
    clock = time.thread_time if clock_name == "cpu" else time.perf_counter
    robot = load_robot(robot_name)
    rng = np.random.default_rng(seed)
    vx = 0.5 if robot_name == "go2" else 0.3
    cmds = [np.array([rng.uniform(0.0, vx), rng.uniform(-0.1, 0.1), rng.uniform(-0.3, 0.3)]) for _ in range(n)]
    plants = []
    for i in range(n):
        f = rng.uniform(-30.0, 30.0, 2)
        plants.append(Plant(robot, Perturbations(pushes=(Push(0.2 + 0.05 * i, 0.1, (f[0], f[1], 0.0)),))))
    batched = BatchedClassicalController(robot, n, qp=qp)
    independent = [ClassicalController(robot) for _ in range(n)]
    period = batched.controllers[0].gait.period_s
    for i in range(n):
        # Gait phases spread over the period (a start time shifted back): the robots' contact states differ.
        s = replace(plants[i].observe(cmds[i]), t=-period * i / n)
        batched.reset(i, s)
        independent[i].reset(s)
    acc: dict[str, float] = {}
    for c in batched.controllers:
        for attr, key in STAGES:
            _wrap(c, attr, key, acc, clock)
    # With friction observers the output stage runs batched (one observer update for every robot).
    _wrap(batched, "_observed_outputs", "command output", acc, clock)
    batched.timing = dict.fromkeys(batched.timing, 0.0)
    batched.clock = clock
    batched_clock = {"batched": 0.0, "independent": 0.0, "mj_step": 0.0}
    dec = int(round(batched.control_dt / robot.dt))
    steps, diff = 0, 0.0
    stance_groups = []
    for k in range(int(round(duration_s / robot.dt))):
        if k % dec == 0:
            states = [p.observe(c) for p, c in zip(plants, cmds, strict=True)]
            ts = [s.t for s in states]
            t0 = clock()
            out = batched.compute(states, ts)
            t1 = clock()
            ref = [c.compute(s, s.t) for c, s in zip(independent, states, strict=True)]
            t2 = clock()
            batched_clock["batched"] += t1 - t0
            batched_clock["independent"] += t2 - t1
            steps += 1
            for a, b in zip(out, ref, strict=True):
                diff = max(diff, float(np.abs(a.tau_ff - b.tau_ff).max()), float(np.abs(a.q_des - b.q_des).max()))
            stance_groups.append(len({c._contact_eff.tobytes() for c in independent}))
            for p, cmd in zip(plants, out, strict=True):
                p.set_command(cmd)
        for p in plants:
            p.actuate()
            t0 = clock()
            mujoco.mj_step(p.model, p.data)
            batched_clock["mj_step"] += clock() - t0
    per = 1e6 / (n * steps)
    stages = {key: acc.get(key, 0.0) * per for key in dict.fromkeys(k for _, k in STAGES)}
    wbc_solve = batched.timing["wbc_solve"] * per - stages["command output"]
    stages["WBC assembly (grouped)"] = batched.timing["wbc_assembly"] * per
    stages["WBC solve + unpack"] = wbc_solve
    total = batched_clock["batched"] * per
    stages["other"] = total - sum(stages.values())
    return {
        "robot": robot_name,
        "robots": n,
        "control_steps": steps,
        "qp": qp,
        "clock": clock_name,
        "stance_groups_mean": float(np.mean(stance_groups)),
        "max_abs_command_diff": diff,
        "fallen": int(sum(p.fallen() for p in plants)),
        "stages_us": stages,
        "batched_step_us": total,
        "independent_step_us": batched_clock["independent"] * per,
        "speedup": batched_clock["independent"] / batched_clock["batched"],
        "mj_step_us": batched_clock["mj_step"] / (n * int(round(duration_s / robot.dt))) * 1e6,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", default="go2")
    parser.add_argument("--robots", type=int, default=16, help="robots in the batch")
    parser.add_argument("--duration", type=float, default=2.0, help="simulated seconds")
    parser.add_argument("--qp", default="sequential", choices=("sequential", "pool"))
    parser.add_argument("--clock", default="cpu", choices=("cpu", "wall"))
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    try:
        load_robot(args.robot)
    except Exception as e:
        parser.error(f"--robot: {e}")
    if args.robots < 1 or not args.duration > 0.0:
        parser.error("--robots must be >= 1 and --duration > 0")
    r = profile(args.robot, args.robots, args.duration, args.qp, args.clock)
    print(
        f"{r['robot']}: {r['robots']} robots, {r['control_steps']} control steps, qp={r['qp']}, "
        f"clock={r['clock']}, {r['stance_groups_mean']:.2f} stance groups per step, max |diff| "
        f"{r['max_abs_command_diff']:.1e}, fallen {r['fallen']}"
    )
    print(f"{'stage (per robot per control step)':>36} {'us':>8}")
    for k, v in r["stages_us"].items():
        print(f"{k:>36} {v:>8.1f}")
    print(f"{'batched step':>36} {r['batched_step_us']:>8.1f}")
    print(f"{'independent controllers':>36} {r['independent_step_us']:>8.1f}  ({r['speedup']:.2f}x)")
    print(f"{'mj_step':>36} {r['mj_step_us']:>8.1f}")
    if args.json:
        atomic_write_json(args.json, r)


if __name__ == "__main__":
    main()
