"""Where a classical control step spends its time: the stages of ``ClassicalController.compute``.

    python benchmarks/profile_control.py [--robot go2|g1] [--duration S] [--vx V] [--repeats K] [--json OUT]

Runs the closed-loop classical walk (``robots.sim.Simulator`` + ``ClassicalController`` with the
robot's default config and rates, forward command ``--vx``) and times every control step's stages by
wrapping the controller's stage methods on the instance (nothing is timed when this script does not
run, and the controller's arithmetic is untouched). Stages (exclusive times, microseconds):

    state + kinematics       velocity filters, q/v, the step's one Pinocchio pass (computeAllTerms: CoM,
                             frames, M, h, joint Jacobians; shared with the WBC), MPC state, contact
                             and swing-frame positions
    command + contacts       command rate limit, gait contact logic, reference pose integrator
    footholds + swing        footholds (Raibert / capture point), swing trajectories
    MPC assembly             MPC reference, contact plan, lever arms, condensed QP, warm start, wrap-up
    MPC solve                ProxQP update + solve (only on MPC steps)
    WBC assembly             WBC reference, input checks, frame Jacobians and drifts, QP assembly into
                             preallocated arrays (wbc/assembly.py), torques
    WBC solve                ProxQP (and a relaxed QP when one is needed)
    command output           PD gains, the friction observer's update (its RNEA and RLS; on by default)
                             and feed-forward, and the JointCommand
    other                    the rest of compute (state check, calls, the timing wrappers themselves)

Medians and p99 are over the calls of a stage (MPC stages: the MPC steps only); ``mean_us_per_step``
spreads a stage over every control step. ``mj_step`` is timed in the same process, before the loop.
With ``--repeats K`` the loop runs K times and each figure is the lowest of the K (a shared machine).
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
from wbc import ClassicalController
from wbc.search_space import classical_config

#: Forward command of the closed loop per robot [m/s] (the README's acceptance walks); others: 0.3.
DEFAULT_VX = {"go2": 0.5, "g1": 0.3}

#: Reported stages, in control-step order.
STAGES = (
    "state + kinematics",
    "command + contacts",
    "footholds + swing",
    "MPC assembly",
    "MPC solve",
    "WBC assembly",
    "WBC solve",
    "command output",
    "other",
)

#: Stage clock [ns]: wall time by default; ``--clock cpu`` uses this thread's CPU time, which a
#: shared, overloaded machine inflates far less (time waiting for a core is not counted).
_CLOCKS = {"wall": time.perf_counter_ns, "cpu": time.thread_time_ns}
_clock = _CLOCKS["wall"]


class _StepProfile:
    """Inclusive times [ns] of the wrapped calls of one control step, by wrapper key."""

    def __init__(self) -> None:
        self.steps: list[dict[str, int]] = []
        self._now: dict[str, int] = {}

    def wrap(self, obj: object, attr: str, key: str) -> None:
        """Replace ``obj.attr`` (a bound method) by a timed call adding to ``key`` (instance attribute)."""
        fn = getattr(obj, attr)
        now = self._now

        def timed(*args, **kwargs):
            t0 = _clock()
            out = fn(*args, **kwargs)
            now[key] = now.get(key, 0) + _clock() - t0
            return out

        setattr(obj, attr, timed)

    def wrap_step(self, obj: object, attr: str) -> None:
        """The outer call (``compute``): one record per call."""
        fn = getattr(obj, attr)

        def timed(*args, **kwargs):
            self._now.clear()
            t0 = _clock()
            out = fn(*args, **kwargs)
            self._now["total"] = _clock() - t0
            self.steps.append(dict(self._now))
            return out

        setattr(obj, attr, timed)


def _instrument(controller: ClassicalController) -> _StepProfile:
    prof = _StepProfile()
    for attr, key in (
        ("_stage_state", "state"),
        ("_stage_command", "contacts"),
        ("_stage_contacts", "contacts"),
        ("_stage_reference", "contacts"),
        ("_stage_footholds", "swing"),
        ("_stage_swing", "swing"),
        ("_solve_mpc", "mpc"),
        ("_stage_wbc", "wbc"),
        ("_stage_output", "output"),
    ):
        prof.wrap(controller, attr, key)
    if controller.mpc.config.backend != "proxqp":
        raise SystemExit("profile_control: only the ProxQP MPC backend is profiled")
    prof.wrap(controller.mpc._solver, "solve", "mpc_qp")
    prof.wrap(controller.wbc.solver, "solve", "wbc_qp")
    if controller.wbc._relaxed_solver is not None:
        prof.wrap(controller.wbc._relaxed_solver, "solve", "wbc_qp")
    prof.wrap_step(controller, "compute")
    return prof


def _exclusive(step: dict[str, int]) -> dict[str, int | None]:
    """Stage times [ns] of one step (None: the stage did not run)."""
    mpc, wbc = step.get("mpc"), step.get("wbc", 0)
    out: dict[str, int | None] = {
        "state + kinematics": step.get("state", 0),
        "command + contacts": step.get("contacts", 0),
        "footholds + swing": step.get("swing", 0),
        "MPC assembly": None if mpc is None else mpc - step.get("mpc_qp", 0),
        "MPC solve": None if mpc is None else step.get("mpc_qp", 0),
        "WBC assembly": wbc - step.get("wbc_qp", 0),
        "WBC solve": step.get("wbc_qp", 0),
        "command output": step.get("output", 0),
    }
    inner = sum(step.get(k, 0) for k in ("state", "contacts", "swing", "mpc", "wbc", "output"))
    out["other"] = step["total"] - inner
    return out


def _stats(values_ns: list[int], n_steps: int) -> dict:
    a = np.asarray(values_ns, dtype=float) / 1e3
    if a.size == 0:
        return {"calls": 0, "median_us": None, "p99_us": None, "mean_us_per_step": 0.0}
    return {
        "calls": int(a.size),
        "median_us": float(np.median(a)),
        "p99_us": float(np.percentile(a, 99)),
        "mean_us_per_step": float(a.sum() / n_steps),
    }


def profile_once(robot_name: str, duration: float, vx: float) -> dict:
    """One closed loop; per-stage statistics [us] and the whole control step's."""
    robot = load_robot(robot_name)
    # The ``classical`` controller's config (the shipped tuned parameters where they are the default).
    controller = ClassicalController(robot, config=classical_config(robot))
    prof = _instrument(controller)
    sim = Simulator(robot, controller, command=constant_command(vx, 0.0, 0.0))
    sim.run(duration)
    steps = prof.steps
    n = len(steps)
    per_stage = {name: [] for name in STAGES}
    for s in steps:
        for name, ns in _exclusive(s).items():
            if ns is not None:
                per_stage[name].append(ns)
    mpc_steps = [s["total"] for s in steps if "mpc" in s]
    plain_steps = [s["total"] for s in steps if "mpc" not in s]
    return {
        "fell": bool(sim.fell),
        "control_steps": n,
        "mpc_solves": len(mpc_steps),
        "qp_failures": controller.info()["qp_failures"],
        "stages": {name: _stats(v, n) for name, v in per_stage.items()},
        "control_step": _stats([s["total"] for s in steps], n),
        "control_step_with_mpc": _stats(mpc_steps, n),
        "control_step_without_mpc": _stats(plain_steps, n),
    }


def _lowest(runs: list[dict]) -> dict:
    """Per figure, the lowest over the runs (medians and p99 separately)."""
    best = dict(runs[0])

    def low(dicts: list[dict]) -> dict:
        out = dict(dicts[0])
        for key in ("median_us", "p99_us", "mean_us_per_step"):
            vals = [d[key] for d in dicts if d[key] is not None]
            out[key] = min(vals) if vals else None
        return out

    best["stages"] = {name: low([r["stages"][name] for r in runs]) for name in STAGES}
    for key in ("control_step", "control_step_with_mpc", "control_step_without_mpc"):
        best[key] = low([r[key] for r in runs])
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", default="go2")
    parser.add_argument("--duration", type=float, default=10.0, help="closed-loop simulated time [s]")
    parser.add_argument("--vx", type=float, default=None, help="forward command [m/s] (go2 0.5, g1 0.3)")
    parser.add_argument("--repeats", type=int, default=1, help="closed loops; the lowest figures are kept")
    parser.add_argument("--clock", choices=sorted(_CLOCKS), default="wall", help="stage clock (cpu: thread CPU time)")
    parser.add_argument("--json", help="write the figures to this file (not overwritten without --overwrite)")
    parser.add_argument("--overwrite", action="store_true")
    args = parser.parse_args()
    try:
        load_robot(args.robot)
    except (KeyError, ValueError) as exc:
        print(f"profile_control: {exc}", file=sys.stderr)
        sys.exit(2)
    vx = DEFAULT_VX.get(args.robot, 0.3) if args.vx is None else args.vx
    if not (np.isfinite(vx) and args.duration > 0.0 and np.isfinite(args.duration) and args.repeats >= 1):
        print("profile_control: --vx must be finite, --duration > 0, --repeats >= 1", file=sys.stderr)
        sys.exit(2)
    if args.json and Path(args.json).exists() and not args.overwrite:
        print(f"profile_control: {args.json} exists (use --overwrite)", file=sys.stderr)
        sys.exit(2)

    global _clock
    _clock = _CLOCKS[args.clock]
    phys = time_mj_step(args.robot, steps=2000, repeats=3)
    runs = [profile_once(args.robot, args.duration, vx) for _ in range(args.repeats)]
    out = {"robot": args.robot, "vx": vx, "duration_s": args.duration, "repeats": args.repeats, "clock": args.clock}
    out["mj_step_us_median"] = phys["mj_step_us_median"]
    out["mj_step_us_p99"] = phys["mj_step_us_p99"]
    out.update(_lowest(runs))

    print(
        f"{args.robot}: vx {vx:g} m/s, {out['control_steps']} control steps ({out['mpc_solves']} with MPC), "
        f"fell = {out['fell']}, lowest of {args.repeats}"
    )
    print(f"{'stage':28s} {'calls':>6s} {'median us':>10s} {'p99 us':>10s} {'mean us/step':>13s}")
    rows = [(name, out["stages"][name]) for name in STAGES]
    rows += [
        ("full control step", out["control_step"]),
        ("  steps without MPC", out["control_step_without_mpc"]),
        ("  steps with MPC", out["control_step_with_mpc"]),
    ]
    for name, st in rows:
        med = "n/a" if st["median_us"] is None else f"{st['median_us']:10.1f}"
        p99 = "n/a" if st["p99_us"] is None else f"{st['p99_us']:10.1f}"
        print(f"{name:28s} {st['calls']:6d} {med:>10s} {p99:>10s} {st['mean_us_per_step']:13.1f}")
    print(f"{'mj_step':28s} {'':6s} {out['mj_step_us_median']:10.1f} {out['mj_step_us_p99']:10.1f}")
    if args.json:
        atomic_write_json(args.json, out, indent=2)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
