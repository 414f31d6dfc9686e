"""QP failures of the classical controller under randomised hard perturbations (a soak).

    python benchmarks/qp_failures.py --robot g1|go2 [--steps 6000] [--episode-s 3] [--seed 0] [--json out.json]

Seeded episodes of ``--episode-s`` seconds through ``robots.sim.Simulator`` + ``wbc.ClassicalController``
(the ``classical`` controller's config, ``wbc.search_space.classical_config``) until ``--steps`` control
steps have run. Each episode draws
(``numpy.random.default_rng([seed, episode])``): one push of 0-150 N in a random horizontal direction
for 0.1-0.3 s at 0.5 s to 1 s before the end, friction scale 0.2-1.2, actuator latency 0-30 ms,
observation noise 0-2, payload 0-6 kg at the base origin, and a command (vx, vy, yaw rate) within the
robot's walking range. An episode stops at a fall. Control steps after a fall are not run.

Every WBC and MPC solve is recorded (wrappers around ``controller.wbc.solve`` and
``controller.mpc.solve``, which change nothing) and classified:

* ``primal_infeasible``, ``max_iter``: ProxQP's status of the primary QP;
* ``nonfinite``: NaN/inf state, reference or QP data (rejected before the solver);
* ``constraint_violation``: the solver's answer broke a hard constraint by more than the tolerance;
* ``other``: anything else.

Worst times: the whole WBC call (build, ProxQP's warm attempt and cold retry, the relaxed QP) and the
MPC's QP solve (``MPCSolution.solve_time_s``), on this machine.

Reported per 1,000 control steps: primary WBC failures (by class), those answered by the relaxed
fallback QP (``relaxed``, when the WBC has one), by the two-stage lexicographic QP (``lexicographic``,
``wbc/fallback.py``) and those that fell back to the previous torques (``fallback``; among them those
whose relaxed solution had a slack above ``relaxed_max_slack``), MPC failures, and the worst WBC / MPC
solve times seen. Timings are this machine's.

Per failure (``failures`` in the JSON; summary in ``failure_context``, :func:`summarise_failures`): sim
time, the plant's true base tilt, tilt rate and height, the feet in stance, what answered it, the
episode's observation noise, friction and push, and the time to the episode's fall (None: it survived).
A failure within ``RECOVERY_S`` (0.3 s) before a fall counts as late (beyond recovery, in hindsight);
every other one as up and recoverable.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")  # small matrices: no threaded BLAS/OpenMP
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from robots import load_robot
from robots.sim import Perturbations, Push, Simulator, constant_command
from wbc import ClassicalController
from wbc.search_space import classical_config

# Command ranges per robot: (vx, vy, yaw_rate) lower / upper [m/s, m/s, rad/s].
COMMAND_RANGE = {
    "go2": ((-0.3, -0.2, -0.5), (0.8, 0.2, 0.5)),
    "g1": ((0.0, -0.1, -0.3), (0.4, 0.1, 0.3)),
}


def classify(status: str) -> str:
    """Failure class of a WBC/MPC status text."""
    s = status.upper()
    if "PRIMAL_INFEASIBLE" in s or "INFEASIBLE" in s:
        return "primal_infeasible"
    if "MAX_ITER" in s:
        return "max_iter"
    if "NAN" in s or "NON-FINITE" in s or "NONFINITE" in s or "INVALID INPUT" in s:
        return "nonfinite"
    if "CONSTRAINT VIOLATION" in s:
        return "constraint_violation"
    return "other"


def draw_episode(robot: str, seed: int, episode: int, duration_s: float) -> tuple[Perturbations, np.ndarray]:
    rng = np.random.default_rng([seed, episode])
    angle = rng.uniform(-np.pi, np.pi)
    force = rng.uniform(0.0, 150.0)
    push = Push(
        start_s=float(rng.uniform(max(0.3, duration_s - 1.0), max(0.4, duration_s - 0.5))),
        duration_s=float(rng.uniform(0.1, 0.3)),
        force=(float(force * np.cos(angle)), float(force * np.sin(angle)), 0.0),
    )
    pert = Perturbations(
        pushes=(push,),
        payload_kg=float(rng.uniform(0.0, 6.0)),
        friction_scale=float(rng.uniform(0.2, 1.2)),
        latency_s=float(rng.uniform(0.0, 0.03)),
        obs_noise=float(rng.uniform(0.0, 2.0)),
    )
    lo, hi = COMMAND_RANGE[robot]
    return pert, rng.uniform(lo, hi)


class Recorder:
    """Records every WBC and MPC solve of one controller (wraps the bound methods; results unchanged)."""

    def __init__(self, controller: ClassicalController) -> None:
        self.sim: Simulator | None = None  # set after the Simulator is built: the true state for the context
        self.failures: list[dict] = []  # one context record per failed primary WBC QP (see failure_context)
        self._contact_foot = np.asarray(controller.robot.contact_foot_index)
        self.wbc: Counter[str] = Counter()
        self.mpc: Counter[str] = Counter()
        self.wbc_worst_s = self.mpc_worst_s = 0.0
        self.wbc_worst_iter = self.mpc_worst_iter = 0
        self.wbc_worst_cpu_s = self.mpc_worst_cpu_s = 0.0  # time.thread_time: not the wait for a core
        self.slack_max = 0.0
        self.lex_slack_max = 0.0  # largest held-contact error of a lexicographic answer [m/s^2, rad/s^2]
        wbc_solve, mpc_solve = controller.wbc.solve, controller.mpc.solve

        def wbc(*args, **kwargs):
            c0 = time.thread_time()
            sol = wbc_solve(*args, **kwargs)
            self.wbc_worst_cpu_s = max(self.wbc_worst_cpu_s, time.thread_time() - c0)
            # The whole call: build, ProxQP (warm, then the cold retry) and the relaxed QP.
            self.wbc_worst_s = max(self.wbc_worst_s, sol.solve_time)
            self.wbc_worst_iter = max(self.wbc_worst_iter, sol.iterations)
            if sol.success:
                self.wbc["ok"] += 1
                return sol
            self.wbc[classify(sol.status)] += 1
            self.failures.append(self.failure_context(controller, args, sol))
            if getattr(sol, "relaxed", False) and sol.status.startswith("lexicographic"):
                self.wbc["lexicographic"] += 1
                self.lex_slack_max = max(self.lex_slack_max, float(sol.slack))
            elif getattr(sol, "relaxed", False):
                self.wbc["relaxed"] += 1
                if sol.status.startswith("torque-relaxed"):
                    self.wbc["torque_relaxed"] += 1
                self.slack_max = max(self.slack_max, float(sol.slack))
            else:
                self.wbc["fallback"] += 1
                if "relaxed QP slack" in sol.status:
                    self.wbc["relaxed_rejected"] += 1
            return sol

        def mpc(*args, **kwargs):
            c0 = time.thread_time()
            sol = mpc_solve(*args, **kwargs)
            self.mpc_worst_cpu_s = max(self.mpc_worst_cpu_s, time.thread_time() - c0)
            self.mpc_worst_s = max(self.mpc_worst_s, sol.solve_time_s)
            self.mpc_worst_iter = max(self.mpc_worst_iter, sol.iterations)
            self.mpc["ok" if sol.success else classify(sol.status)] += 1
            return sol

        controller.wbc.solve = wbc
        controller.mpc.solve = mpc

    def failure_context(self, controller: ClassicalController, args: tuple, sol) -> dict:
        """Where a failed WBC QP happened: sim time [s], the true base tilt [rad] and height [m] (the
        plant's, not the noisy state the controller saw), its tilt rate [rad/s], the feet in stance
        (support phase), the held contact points and what answered it (``answer``: relaxed, torque_relaxed,
        lexicographic, previous). ``time_to_fall_s`` is added when the episode ends."""
        ref = args[2] if len(args) > 2 else None
        stance = np.asarray(ref.stance, dtype=bool) if ref is not None else np.zeros(0, dtype=bool)
        feet = len(set(self._contact_foot[stance].tolist())) if stance.size else -1
        ctx: dict = {"t": float("nan"), "tilt": float("nan"), "height": float("nan"), "tilt_rate": float("nan")}
        if self.sim is not None:
            qpos, qvel = self.sim.data.qpos, self.sim.data.qvel
            _, x, y, _ = qpos[3:7]
            ctx["t"] = float(self.sim.plant.time)
            ctx["tilt"] = float(np.arccos(np.clip(1.0 - 2.0 * (x * x + y * y), -1.0, 1.0)))
            ctx["height"] = float(qpos[2])
            ctx["tilt_rate"] = float(np.linalg.norm(qvel[3:5]))  # MuJoCo free joint: body-frame angular velocity
        answer = "previous"
        if getattr(sol, "relaxed", False):
            answer = sol.status.split(" ", 1)[0]  # "relaxed", "torque-relaxed", "lexicographic"
        ctx.update(
            feet_in_stance=feet,
            held_points=int(stance.sum()),
            cls=classify(sol.status),
            answer=answer,
            slack=float(sol.slack) if np.isfinite(sol.slack) else None,
            relaxed_slack_rejected=(
                float(controller.wbc._last_relaxed_slack) if "relaxed QP slack" in sol.status else None
            ),
        )
        return ctx


# Time-before-fall buckets [s] of the failure context; a failure in the last RECOVERY_S before a fall counts
# as "beyond recovery" (measured: see the docstring of summarise_failures).
FALL_BUCKETS_S = (0.1, 0.2, 0.3, 0.5, 1.0)
RECOVERY_S = 0.3


def summarise_failures(failures: list[dict], fall_tilt: float) -> dict:
    """Counts of the failed WBC QPs by context.

    ``before_fall``: failures by time before the episode's fall (``<0.1`` s, ..., ``>=1.0``) and
    ``no_fall`` (the episode ran to its end). ``late`` (beyond recovery): within ``RECOVERY_S`` of a fall,
    in hindsight; ``up_recoverable``: every other failure (the episode survived, or fell later than that).
    ``by_obs_noise``: by the episode's observation-noise level (0-0.5, 0.5-1, 1-1.5, 1.5-2).
    ``by_support``: feet in stance (1: single support). ``tilt_deg``: quantiles of the true base tilt at
    the failure, and how many were past half the robot's fall tilt. ``by_answer``: what answered them.
    """

    def bucket(f: dict) -> str:
        if f["time_to_fall_s"] is None:
            return "no_fall"
        for b in FALL_BUCKETS_S:
            if f["time_to_fall_s"] < b:
                return f"<{b}"
        return f">={FALL_BUCKETS_S[-1]}"

    late = [f for f in failures if f["time_to_fall_s"] is not None and f["time_to_fall_s"] < RECOVERY_S]
    tilt = np.array([f["tilt"] for f in failures], dtype=float)
    noise_edges = (0.5, 1.0, 1.5, 2.0)

    def noise_bin(x: float) -> str:
        lo = 0.0
        for hi in noise_edges:
            if x < hi:
                return f"{lo:g}-{hi:g}"
            lo = hi
        return f">={noise_edges[-1]:g}"

    return {
        "n": len(failures),
        "recovery_window_s": RECOVERY_S,
        "late_beyond_recovery": len(late),
        "up_recoverable": len(failures) - len(late),
        "before_fall": dict(Counter(bucket(f) for f in failures)),
        "by_obs_noise": dict(sorted(Counter(noise_bin(f["obs_noise"]) for f in failures).items())),
        "by_support": {str(k): v for k, v in sorted(Counter(f["feet_in_stance"] for f in failures).items())},
        "by_answer": dict(Counter(f["answer"] for f in failures)),
        "episodes_with_failures": len({f["episode"] for f in failures}),
        "tilt_deg": {
            "median": float(np.degrees(np.median(tilt))) if tilt.size else None,
            "p90": float(np.degrees(np.quantile(tilt, 0.9))) if tilt.size else None,
            "past_half_fall_tilt": int(np.count_nonzero(tilt > 0.5 * fall_tilt)),
        },
    }


def soak(robot_name: str, steps: int, episode_s: float, seed: int, wbc_overrides: dict | None = None) -> dict:
    robot = load_robot(robot_name)
    # The ``classical`` controller's config: the shipped tuned parameters where they are the default.
    config = classical_config(robot)
    if wbc_overrides:
        config = replace(config, wbc=replace(config.wbc, **wbc_overrides))
    total = Counter()
    mpc_total = Counter()
    n_steps = n_episodes = falls = 0
    worst = {
        "wbc_cpu_s": 0.0,
        "mpc_cpu_s": 0.0,
        "wbc_s": 0.0,
        "mpc_s": 0.0,
        "wbc_iter": 0,
        "mpc_iter": 0,
        "slack_max": 0.0,
        "lex_slack_max": 0.0,
    }
    nonfinite_inputs = 0
    failures: list[dict] = []
    t0 = time.perf_counter()
    while n_steps < steps:
        pert, cmd = draw_episode(robot_name, seed, n_episodes, episode_s)
        controller = ClassicalController(robot, config=config)
        rec = Recorder(controller)
        sim = Simulator(robot, controller, perturbations=pert, command=constant_command(*cmd), seed=n_episodes)
        rec.sim = sim
        sim.run(episode_s)
        end_s = sim.fall_time_s if sim.fell else episode_s
        for f in rec.failures:
            f.update(
                episode=n_episodes,
                obs_noise=pert.obs_noise,
                friction=pert.friction_scale,
                push_N=float(np.hypot(*pert.pushes[0].force[:2])),
                fell=bool(sim.fell),
                time_to_end_s=float(end_s - f["t"]),
                time_to_fall_s=float(sim.fall_time_s - f["t"]) if sim.fell else None,
            )
        failures.extend(rec.failures)
        info = controller.info()
        n_steps += info["control_calls"]
        nonfinite_inputs += int(info.get("nonfinite_inputs", 0))
        n_episodes += 1
        falls += int(sim.fell)
        total.update(rec.wbc)
        mpc_total.update(rec.mpc)
        worst["wbc_s"] = max(worst["wbc_s"], rec.wbc_worst_s)
        worst["mpc_s"] = max(worst["mpc_s"], rec.mpc_worst_s)
        worst["wbc_cpu_s"] = max(worst["wbc_cpu_s"], rec.wbc_worst_cpu_s)
        worst["mpc_cpu_s"] = max(worst["mpc_cpu_s"], rec.mpc_worst_cpu_s)
        worst["wbc_iter"] = max(worst["wbc_iter"], rec.wbc_worst_iter)
        worst["mpc_iter"] = max(worst["mpc_iter"], rec.mpc_worst_iter)
        worst["slack_max"] = max(worst["slack_max"], rec.slack_max)
        worst["lex_slack_max"] = max(worst["lex_slack_max"], rec.lex_slack_max)
    per_k = 1000.0 / max(n_steps, 1)
    classes = ("primal_infeasible", "max_iter", "nonfinite", "constraint_violation", "other")
    wbc_primary = sum(total[c] for c in classes)
    return {
        "robot": robot_name,
        "seed": seed,
        "episodes": n_episodes,
        "episode_s": episode_s,
        "falls": falls,
        "control_steps": n_steps,
        "wbc_primary_failures": wbc_primary,
        "wbc_primary_failures_per_1000": wbc_primary * per_k,
        "wbc_classes": {c: total[c] for c in classes},
        "wbc_relaxed": total["relaxed"],
        "wbc_torque_relaxed": total["torque_relaxed"],
        "wbc_lexicographic": total["lexicographic"],
        "wbc_fallback_previous_torques": total["fallback"],
        "wbc_relaxed_rejected_large_slack": total["relaxed_rejected"],
        "wbc_fallback_per_1000": total["fallback"] * per_k,
        "mpc_solves": sum(mpc_total.values()),
        "mpc_failures": sum(v for k, v in mpc_total.items() if k != "ok"),
        "mpc_classes": {k: v for k, v in mpc_total.items() if k != "ok"},
        "mpc_failures_per_1000": sum(v for k, v in mpc_total.items() if k != "ok") * per_k,
        "nonfinite_inputs": nonfinite_inputs,
        "worst_wbc_solve_ms": 1e3 * worst["wbc_s"],
        "worst_mpc_solve_ms": 1e3 * worst["mpc_s"],
        "worst_wbc_cpu_ms": 1e3 * worst["wbc_cpu_s"],
        "worst_mpc_cpu_ms": 1e3 * worst["mpc_cpu_s"],
        "worst_wbc_iterations": worst["wbc_iter"],
        "worst_mpc_iterations": worst["mpc_iter"],
        "relaxed_slack_max": worst["slack_max"],
        "lexicographic_slack_max": worst["lex_slack_max"],
        "failure_context": summarise_failures(failures, robot.config.fall_tilt),
        "failures": failures,
        "wall_s": time.perf_counter() - t0,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robot", choices=sorted(COMMAND_RANGE), default="g1")
    p.add_argument("--steps", type=int, default=6000, help="control steps in total (>= 1)")
    p.add_argument("--episode-s", type=float, default=3.0, help="episode length [s] (>= 1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path, default=None, help="write the result here (must not exist)")
    p.add_argument("--wbc-max-iter", type=int, default=None, help="override WBCConfig.max_iter")
    p.add_argument("--wbc-max-iter-in", type=int, default=None, help="override WBCConfig.max_iter_in")
    p.add_argument("--w-torque-slack", type=float, default=None, help="override WBCConfig.w_torque_slack")
    p.add_argument(
        "--lexicographic", action="store_true", help="WBCConfig.lexicographic_fallback=True (wbc/fallback.py)"
    )
    p.add_argument("--no-relaxed", action="store_true", help="WBCConfig.relaxed_fallback=False (the old behaviour)")
    p.add_argument(
        "--relaxed-max-slack", type=float, default=None, help="override WBCConfig.relaxed_max_slack (inf: always)"
    )
    args = p.parse_args(argv)
    if args.steps < 1 or not args.episode_s >= 1.0:
        print("error: --steps must be >= 1 and --episode-s >= 1", file=sys.stderr)
        return 2
    if args.json is not None and args.json.exists():
        print(f"error: {args.json} exists; not overwriting it", file=sys.stderr)
        return 2
    overrides: dict = {}
    if args.wbc_max_iter is not None:
        overrides["max_iter"] = args.wbc_max_iter
    if args.wbc_max_iter_in is not None:
        overrides["max_iter_in"] = args.wbc_max_iter_in
    if args.no_relaxed:
        overrides["relaxed_fallback"] = False
    if args.lexicographic:
        overrides["lexicographic_fallback"] = True
    if args.w_torque_slack is not None:
        overrides["w_torque_slack"] = args.w_torque_slack
    if args.relaxed_max_slack is not None:
        overrides["relaxed_max_slack"] = args.relaxed_max_slack
    try:
        out = soak(args.robot, args.steps, args.episode_s, args.seed, overrides)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out["wbc_overrides"] = overrides
    k = out["control_steps"] / 1000.0
    print(
        f"{out['robot']}: {out['control_steps']} control steps, {out['episodes']} episodes, {out['falls']} falls\n"
        f"  WBC primary failures: {out['wbc_primary_failures']} ({out['wbc_primary_failures_per_1000']:.2f} / 1000)"
        f" {out['wbc_classes']}\n"
        f"  answered by the relaxed QP: {out['wbc_relaxed']}; lexicographic: {out['wbc_lexicographic']} "
        f"(max contact slack {out['lexicographic_slack_max']:.3g}); previous torques: "
        f"{out['wbc_fallback_previous_torques']} ({out['wbc_fallback_per_1000']:.2f} / 1000)\n"
        f"  MPC failures: {out['mpc_failures']} / {out['mpc_solves']} solves "
        f"({out['mpc_failures'] / k:.2f} / 1000 control steps) {out['mpc_classes']}\n"
        f"  worst call: WBC {out['worst_wbc_solve_ms']:.2f} ms ({out['worst_wbc_iterations']} it), "
        f"MPC {out['worst_mpc_solve_ms']:.2f} ms ({out['worst_mpc_iterations']} it); CPU time: WBC "
        f"{out['worst_wbc_cpu_ms']:.2f} ms, MPC {out['worst_mpc_cpu_ms']:.2f} ms; "
        f"max relaxed slack {out['relaxed_slack_max']:.3g}; wall {out['wall_s']:.0f} s\n"
        f"  failure context: {json.dumps(out['failure_context'])}"
    )
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2, allow_nan=False) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
