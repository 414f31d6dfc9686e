"""Reliability soak: every controller on both robots under randomised perturbations and NaN bursts.

    python benchmarks/reliability.py --json OUT.json [--steps N] [--quick] [--workers W]
                                     [--robots go2,g1] [--controllers classical,hybrid,...]

For each robot and controller (``classical``, ``hybrid``, ``pure_rl`` where a policy exists, ``stand``,
``external`` where its policy file is found), seeded episodes of ``--episode-s`` seconds run until at
least ``--steps`` control steps (default 20,000) have been taken. Each episode draws from its own seed
(crc32 of robot/controller/index): a random velocity command, a push of 0-150 N (random direction and
time, 0.1-0.2 s), friction x0.2-1.2, actuator latency 0-30 ms, observation noise 0-2, payload 0-6 kg,
and 1-2 NaN bursts: for 1-5 control steps the controller sees a RobotState whose command, quaternion,
velocities or joint angles are NaN or +-inf (a wrapper around the controller's ``compute``; the
harness is unchanged). Every episode goes through ``hwbc.runner.make_controller`` / ``run_episode``.

Counted per robot and controller (the JSON's ``rows``; the markdown table is printed):

- ``nonfinite_tau``: physics steps whose logged motor torques are not all finite;
- ``overlimit_tau``: physics steps with a logged ``|tau| > tau_max``;
- ``invalid_commands``: commands the harness refused (NaN or wrong shape) and replaced by a PD hold;
- ``qp_failures`` and ``qp_failures_per_1k``: from ``controller.info()`` (None: no QP): control steps
  without a QP solution. They are split into ``nonfinite_inputs`` (a NaN/inf state, command or time:
  the damped stand, no QP built) and ``qp_failures_finite_input`` (a QP built on finite input that was
  neither solved nor answered by a fallback QP: previous torques, or an MPC that kept its forces);
  ``fallback_qp_answers``: failed WBC QPs answered by a fallback QP (the weighted relaxation with slack
  <= 1 m/s^2, or the two-stage lexicographic QP of ``wbc/fallback.py``), not in ``qp_failures``;
- ``exceptions``: episodes that raised (the first message of each kind is kept);
- ``hangs``: control steps whose CPU time (``time.thread_time`` around the controller's ``compute``)
  is over ``--step-budget-ms`` (100 ms), the first call of an episode (solver set-up) excepted, plus
  the steps the watchdog stopped; ``timeouts``: episodes the watchdog killed (one control step over
  ``--step-timeout`` s, or the episode over ``--episode-timeout`` s), and ``crashes``: workers that died;
- ``slow_wall_steps``: control steps over the budget in wall-clock time (``hwbc``'s own step timer),
  which on a shared machine includes the time the worker waited for a core;
- ``falls`` over ``episodes``, and ``control_steps``, ``nan_steps`` (steps with a corrupted state),
  ``max_step_ms`` (wall clock) and ``max_step_cpu_ms``.

The hang budget, 100 ms of CPU time per control step, is 50 periods of the 2 ms control step
(classical, hybrid, stand; 5 periods of the external policy's 20 ms) and about 3x the worst control
step measured: 32 ms of CPU time (G1 hybrid: an MPC solve, then a WBC call with ProxQP's cold retry
and the relaxed QP; G1 classical 23 ms, Go2 at most 7 ms; docs/results/reliability.md). CPU time, not
wall time: on the shared 2-core machine a worker can wait longer for a core than its step computes
(in that soak, at load ~12, 176 G1 steps took over 100 ms of wall time, up to 358 ms, while no step
used more than 32 ms of CPU), and that is not the controller's fault. A G1 MPC solve that failed at
ProxQP's former 100 outer iterations used about 300 ms of CPU; the G1 profile's limit of 20 cuts that to
about a fifth (README, "Failed QPs and non-finite input"). A step over the budget is a controller that
computed too long; a step that never returns is a true hang, and the watchdog
(``--step-timeout``, wall clock) stops it and counts it here too.

Episodes run in worker processes (``--workers``, default 2); a worker stuck in one episode is killed
by the watchdog and replaced, so a true hang cannot block the soak. Control-step times are wall-clock
on a shared machine: a loaded machine adds steps over the budget that are not the controller's fault.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import multiprocessing as mp
import os
import sys
import time
import traceback
import zlib
from collections.abc import Sequence
from multiprocessing.connection import wait
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")  # small matrices: no threaded BLAS/OpenMP
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

ROBOTS = ("go2", "g1")
CONTROLLERS = ("classical", "hybrid", "pure_rl", "stand", "external")

#: Ranges each episode draws from (uniform).
PUSH_N = (0.0, 150.0)
PUSH_DURATION_S = (0.1, 0.2)
FRICTION = (0.2, 1.2)
LATENCY_S = (0.0, 0.03)
OBS_NOISE = (0.0, 2.0)
PAYLOAD_KG = (0.0, 6.0)
COMMAND = {"vx": (0.0, 0.5), "vy": (-0.15, 0.15), "yaw_rate": (-0.4, 0.4)}
NAN_BURSTS = (1, 2)  # bursts per episode
NAN_BURST_STEPS = (1, 5)  # control steps per burst
#: What a burst corrupts: RobotState fields.
NAN_TARGETS = {
    "command": ("command",),
    "quaternion": ("quat_base_wxyz",),
    "velocities": ("v_base_world", "w_base_world", "v_base_body", "w_base_body", "qd_joints"),
    "joints": ("q_joints",),
}
NAN_VALUES = (math.nan, math.inf, -math.inf)

#: Count keys of a row (integers); rows also carry rates and times.
COUNT_KEYS = (
    "episodes",
    "control_steps",
    "physics_steps",
    "nan_steps",
    "nonfinite_tau",
    "overlimit_tau",
    "invalid_commands",
    "exceptions",
    "hangs",
    "slow_wall_steps",
    "timeouts",
    "crashes",
    "falls",
)


# ------------------------------------------------------------------------------------------ episodes
@dataclasses.dataclass(frozen=True)
class EpisodePlan:
    """One seeded episode (picklable; drawn in the parent, run in a worker).

    Attributes:
        robot, controller: registered names. index: episode number within its (robot, controller).
        seed: the episode's seed (noise). duration_s: simulated time [s].
        command: (vx [m/s], vy [m/s], yaw_rate [rad/s]). push: (start_s, duration_s, fx, fy) [s, s, N, N]
            in the heading frame. friction, latency_s, obs_noise, payload_kg: perturbations.
        bursts: ((start_step, n_steps, target, value), ...) NaN bursts in control steps.
        step_budget_s: control steps whose CPU time exceeds this [s] count as hangs.
    """

    robot: str
    controller: str
    index: int
    seed: int
    duration_s: float
    command: tuple[float, float, float]
    push: tuple[float, float, float, float]
    friction: float
    latency_s: float
    obs_noise: float
    payload_kg: float
    bursts: tuple[tuple[int, int, str, float], ...]
    step_budget_s: float


def plan_episode(
    robot: str, controller: str, index: int, duration_s: float, control_dt: float, step_budget_s: float
) -> EpisodePlan:
    """Draw one episode's perturbations from its own seed (crc32 of robot/controller/index)."""
    seed = zlib.crc32(f"{robot}/{controller}/{index}".encode())
    rng = np.random.default_rng(seed)

    def u(lo_hi: tuple[float, float]) -> float:
        return float(rng.uniform(*lo_hi))

    command = (u(COMMAND["vx"]), u(COMMAND["vy"]), u(COMMAND["yaw_rate"]))
    force, angle = u(PUSH_N), u((-math.pi, math.pi))
    push_duration = u(PUSH_DURATION_S)
    push_start = u((0.2 * duration_s, max(0.2 * duration_s, duration_s - push_duration)))
    push = (push_start, push_duration, force * math.cos(angle), force * math.sin(angle))
    n_control = max(1, int(round(duration_s / control_dt)))
    bursts = []
    for _ in range(int(rng.integers(NAN_BURSTS[0], NAN_BURSTS[1] + 1))):
        start = int(rng.integers(1, max(2, n_control)))
        bursts.append(
            (
                start,
                int(rng.integers(NAN_BURST_STEPS[0], NAN_BURST_STEPS[1] + 1)),
                str(rng.choice(list(NAN_TARGETS))),
                float(NAN_VALUES[int(rng.integers(len(NAN_VALUES)))]),
            )
        )
    return EpisodePlan(
        robot=robot,
        controller=controller,
        index=index,
        seed=seed % 2**31,
        duration_s=duration_s,
        command=command,
        push=push,
        friction=u(FRICTION),
        latency_s=u(LATENCY_S),
        obs_noise=u(OBS_NOISE),
        payload_kg=u(PAYLOAD_KG),
        bursts=tuple(bursts),
        step_budget_s=step_budget_s,
    )


class NaNBurstController:
    """Wraps a controller: during the plan's bursts its ``compute`` sees a corrupted copy of the state.

    Everything else (``name``, ``control_dt``, ``reset``, ``info``, other attributes) is the wrapped
    controller's. Counts the corrupted calls (``nan_steps``) and the calls (``calls``).
    """

    def __init__(self, inner, bursts: Sequence[tuple[int, int, str, float]]) -> None:
        self.inner = inner
        self.name = inner.name
        self.control_dt = inner.control_dt
        self._bursts = tuple(bursts)
        self.calls = 0
        self.nan_steps = 0
        self.cpu_s: list[float] = []  # CPU time [s] of each compute call (time.thread_time)

    def __getattr__(self, item: str):
        return getattr(self.inner, item)

    def reset(self, state) -> None:
        self.calls = 0
        self.nan_steps = 0
        self.cpu_s = []
        self.inner.reset(state)

    def info(self) -> dict:
        return self.inner.info() if hasattr(self.inner, "info") else {}

    def compute(self, state, t: float):
        k = self.calls
        self.calls += 1
        if _HEARTBEAT is not None:  # for the parent's watchdog: when this step started, and its number
            _HEARTBEAT[0], _HEARTBEAT[1] = time.monotonic(), float(self.calls)
        for start, n, target, value in self._bursts:
            if start <= k < start + n:
                bad = {f: np.full_like(np.asarray(getattr(state, f), dtype=float), value) for f in NAN_TARGETS[target]}
                state = dataclasses.replace(state, **bad)
                self.nan_steps += 1
                break
        t0 = time.thread_time()
        try:
            return self.inner.compute(state, t)
        finally:
            self.cpu_s.append(time.thread_time() - t0)


def _wrapped_factory(name: str, bursts, built: list):
    def factory(robot, **options):
        from hwbc.runner import make_controller

        controller = NaNBurstController(make_controller(name, robot, **options), bursts)
        built.append(controller)  # run_plan reads its CPU step times
        return controller

    return factory


def run_plan(plan: EpisodePlan) -> dict:
    """Run one episode through ``hwbc.runner.run_episode`` and count what went wrong (never raises)."""
    from hwbc.runner import CONTROLLERS, EpisodeSpec, run_episode
    from robots.sim import Perturbations, Push, constant_command

    out = dict.fromkeys(COUNT_KEYS, 0)
    out.update(episodes=1, qp_failures=None, max_step_ms=0.0, max_step_cpu_ms=0.0, error=None)
    # A registered name for the wrapped controller: run_episode builds it through the registry.
    key = f"reliability/{plan.controller}"
    built: list[NaNBurstController] = []
    CONTROLLERS[key] = _wrapped_factory(plan.controller, plan.bursts, built)
    start, duration, fx, fy = plan.push
    pert = Perturbations(
        pushes=(Push(start, duration, (fx, fy, 0.0)),) if fx or fy else (),
        payload_kg=plan.payload_kg,
        friction_scale=plan.friction,
        latency_s=plan.latency_s,
        obs_noise=plan.obs_noise,
    )
    spec = EpisodeSpec(
        robot=plan.robot,
        controller=key,
        duration_s=plan.duration_s,
        command=constant_command(*plan.command),
        perturbations=pert,
        seed=plan.seed,
    )
    try:
        result = run_episode(spec, return_log=True)
    except Exception as exc:  # counted, not raised: the soak goes on
        out["exceptions"] = 1
        out["error"] = f"{type(exc).__name__}: {exc}"[:300]
        out["traceback"] = traceback.format_exc()[-2000:]
        return out
    finally:
        CONTROLLERS.pop(key, None)
    log = result["_log"]
    from robots import load_robot

    tau_max = load_robot(plan.robot).limits.tau_max
    tau = log.tau
    finite = np.isfinite(tau)
    step_s = np.asarray(log.control_time_s[1:], dtype=float)  # the first call sets up solvers
    cpu_s = np.asarray(built[-1].cpu_s[1:] if built else [], dtype=float)
    out.update(
        control_steps=len(log.control_time_s),
        physics_steps=int(log.n),
        nonfinite_tau=int(np.count_nonzero(~finite.all(axis=1))),
        overlimit_tau=int(np.count_nonzero((np.where(finite, np.abs(tau), 0.0) > tau_max * (1 + 1e-9)).any(axis=1))),
        invalid_commands=int(result["invalid_commands"]),
        hangs=int(np.count_nonzero(cpu_s > plan.step_budget_s)),
        slow_wall_steps=int(np.count_nonzero(step_s > plan.step_budget_s)),
        falls=int(bool(result["fell"])),
        nan_steps=_nan_steps(plan, len(log.control_time_s)),
        max_step_ms=float(1e3 * step_s.max()) if step_s.size else 0.0,
        max_step_cpu_ms=float(1e3 * cpu_s.max()) if cpu_s.size else 0.0,
    )
    q = result["metrics"].get("qp_failures")
    out["qp_failures"] = None if q is None else int(q)
    # What the QP failures are made of (classical-based controllers report these): calls answered by the
    # damped stand because the state was NaN/inf (no QP was built), and the failed WBC QPs answered by a
    # fallback QP (the weighted relaxation or the two-stage lexicographic QP: a solution of a defined,
    # checked problem, not in qp_failures).
    info = result.get("controller_info") or {}
    out["nonfinite_inputs"] = int(info.get("nonfinite_inputs", 0)) if q is not None else None
    out["fallback_qp_answers"] = int(info.get("wbc_relaxed", 0)) if q is not None else None
    return out


def _burst_note(plan: EpisodePlan, step: int) -> str:
    """Where the stopped step is: in a NaN burst (and which), after one, or in none."""
    for start, n, target, _ in plan.bursts:
        if start <= step < start + n:
            return f" (in a NaN burst: {target})"
    after = [b for b in plan.bursts if b[0] + b[1] <= step]
    return f" (after a NaN burst: {after[-1][2]})" if after else " (no NaN burst before it)"


def _nan_steps(plan: EpisodePlan, n_calls: int) -> int:
    steps = set()
    for start, n, _, _ in plan.bursts:
        steps.update(k for k in range(start, start + n) if k < n_calls)
    return len(steps)


# ------------------------------------------------------------------------------------------ watchdog pool
#: In a worker: shared [monotonic time the current control step started (0: none yet), steps so far].
_HEARTBEAT = None


def _worker_main(conn, heartbeat) -> None:
    global _HEARTBEAT
    _HEARTBEAT = heartbeat
    import hwbc.runner  # noqa: F401  (imports before the first episode: not counted by the step watchdog)

    while True:
        try:
            plan = conn.recv()
        except EOFError:
            return
        if plan is None:
            return
        heartbeat[0], heartbeat[1] = 0.0, 0.0
        conn.send(run_plan(plan))


class _Worker:
    def __init__(self, ctx) -> None:
        self.conn, child = ctx.Pipe()
        self.heartbeat = ctx.Array("d", 2, lock=False)
        self.proc = ctx.Process(target=_worker_main, args=(child, self.heartbeat), daemon=True)
        self.proc.start()
        child.close()
        self.plan: EpisodePlan | None = None
        self.t0 = 0.0

    def start(self, plan: EpisodePlan) -> None:
        self.plan, self.t0 = plan, time.monotonic()
        self.heartbeat[0], self.heartbeat[1] = 0.0, 0.0  # until the first control step
        self.conn.send(plan)

    def stuck_s(self) -> float:
        """Seconds since the current control step started (0 during the set-up: the episode timeout's)."""
        hb = self.heartbeat[0]
        return time.monotonic() - hb if hb > 0.0 else 0.0

    def steps(self) -> int:
        """Control steps the current episode has started."""
        return int(self.heartbeat[1])

    def kill(self) -> None:
        self.proc.kill()
        self.proc.join(5)
        self.conn.close()


def _failed(plan: EpisodePlan, kind: str, message: str, control_steps: int = 0) -> dict:
    out = dict.fromkeys(COUNT_KEYS, 0)
    out.update(
        episodes=1, qp_failures=None, max_step_ms=0.0, max_step_cpu_ms=0.0, error=message, control_steps=control_steps
    )
    out["nan_steps"] = _nan_steps(plan, control_steps)
    out[kind] = 1
    out["hangs"] = int(kind == "timeouts")  # the step the watchdog stopped is a step over the budget
    return out


def soak(
    combos: Sequence[tuple[str, str, float]],
    steps: int,
    episode_s: float,
    workers: int,
    episode_timeout_s: float,
    step_timeout_s: float,
    step_budget_s: float,
    progress: bool = True,
) -> dict[tuple[str, str], list[dict]]:
    """Run episodes of each (robot, controller, control_dt) until ``steps`` control steps; per-episode dicts."""
    ctx = mp.get_context("spawn")
    expected = {(r, c): max(1, int(round(episode_s / dt))) for r, c, dt in combos}
    dts = {(r, c): dt for r, c, dt in combos}
    results: dict[tuple[str, str], list[dict]] = {k: [] for k in expected}
    done_steps = dict.fromkeys(expected, 0)
    in_flight = dict.fromkeys(expected, 0)
    next_index = dict.fromkeys(expected, 0)
    finished = dict.fromkeys(expected, 0)
    # Against a controller that fails every episode at once: at most 4x the episodes a clean run needs.
    max_episodes = {k: 4 * math.ceil(steps / n) for k, n in expected.items()}
    # Round-robin over the combinations, so a slow one does not run last alone.
    order = list(expected)

    def next_plan() -> EpisodePlan | None:
        for k in sorted(order, key=lambda k: done_steps[k] + in_flight[k] * expected[k]):
            if done_steps[k] + in_flight[k] * expected[k] < steps and next_index[k] < max_episodes[k]:
                i = next_index[k]
                next_index[k] += 1
                in_flight[k] += 1
                return plan_episode(k[0], k[1], i, episode_s, dts[k], step_budget_s)
        return None

    pool = [_Worker(ctx) for _ in range(max(1, workers))]
    t_start = time.monotonic()
    try:
        for w in pool:
            plan = next_plan()
            if plan is not None:
                w.start(plan)
        while any(w.plan is not None for w in pool):
            busy = [w for w in pool if w.plan is not None]
            ready = wait([w.conn for w in busy], timeout=0.5)
            for w in busy:
                plan = w.plan
                key = (plan.robot, plan.controller)
                res = None
                if w.conn in ready:
                    try:
                        res = w.conn.recv()
                    except (EOFError, OSError):
                        res = _failed(plan, "crashes", f"worker died (exit code {w.proc.exitcode})", w.steps())
                elif w.stuck_s() > step_timeout_s:
                    msg = f"a control step over {step_timeout_s:g} s"
                    res = _failed(plan, "timeouts", msg + _burst_note(plan, w.steps() - 1), w.steps())
                elif time.monotonic() - w.t0 > episode_timeout_s:
                    msg = f"episode over {episode_timeout_s:g} s"
                    res = _failed(plan, "timeouts", msg + (" (in its set-up)" if w.steps() == 0 else ""), w.steps())
                if res is None:
                    continue
                res["index"] = plan.index
                results[key].append(res)
                in_flight[key] -= 1
                done_steps[key] += res["control_steps"]
                finished[key] += 1
                w.plan = None
                nxt = next_plan()
                if res["timeouts"] or res["crashes"]:
                    w.kill()
                    pool.remove(w)
                    if nxt is not None:  # a fresh worker only when there is work left
                        w = _Worker(ctx)
                        pool.append(w)
                if nxt is not None:
                    w.start(nxt)
                if progress:
                    total = sum(min(v, steps) for v in done_steps.values())
                    print(
                        f"\r{total}/{steps * len(order)} control steps, {time.monotonic() - t_start:.0f} s",
                        end="",
                        file=sys.stderr,
                        flush=True,
                    )
    finally:
        for w in pool:
            if w.proc.is_alive() and not w.conn.closed:
                try:
                    w.conn.send(None)
                except (BrokenPipeError, OSError):
                    pass
                w.proc.join(2)
                if w.proc.is_alive():
                    w.kill()
        if progress:
            print(file=sys.stderr)
    return results


# ------------------------------------------------------------------------------------------ summary
def summarize(episodes: list[dict]) -> dict:
    """One row: summed counts (integers), QP failures per 1,000 control steps, the worst step time."""
    row = {k: int(sum(e[k] for e in episodes)) for k in COUNT_KEYS}
    qp = [e["qp_failures"] for e in episodes if e["qp_failures"] is not None]
    row["qp_failures"] = int(sum(qp)) if qp else None
    row["qp_failures_per_1k"] = 1e3 * row["qp_failures"] / row["control_steps"] if qp and row["control_steps"] else None
    # QP failures split: NaN/inf-input calls (damped stand, no QP built) and failures of a QP that was built
    # on finite input (neither solved nor answered by a fallback QP: the previous torques or an MPC that
    # kept its forces). Fallback-QP answers are counted beside them.
    for key in ("nonfinite_inputs", "fallback_qp_answers"):
        vals = [e.get(key) for e in episodes if e.get(key) is not None]
        row[key] = int(sum(vals)) if vals and qp else None
    if qp and row["control_steps"]:
        k = 1e3 / row["control_steps"]
        row["qp_failures_finite_input"] = row["qp_failures"] - (row["nonfinite_inputs"] or 0)
        row["qp_failures_finite_input_per_1k"] = k * row["qp_failures_finite_input"]
        row["nonfinite_inputs_per_1k"] = k * (row["nonfinite_inputs"] or 0)
        row["fallback_qp_answers_per_1k"] = k * (row["fallback_qp_answers"] or 0)
    else:
        row["qp_failures_finite_input"] = row["qp_failures_finite_input_per_1k"] = None
        row["nonfinite_inputs_per_1k"] = row["fallback_qp_answers_per_1k"] = None
    row["max_step_ms"] = max((e["max_step_ms"] for e in episodes), default=0.0)
    row["max_step_cpu_ms"] = max((e.get("max_step_cpu_ms", 0.0) for e in episodes), default=0.0)
    errors: dict[str, int] = {}
    for e in episodes:
        if e.get("error"):
            errors[e["error"]] = errors.get(e["error"], 0) + 1
    row["errors"] = errors
    return row


def available(robot: str, controller: str) -> tuple[float | None, str]:
    """(control_dt, "") if the controller can be built for the robot, else (None, the reason)."""
    from hwbc.runner import make_controller
    from robots import load_robot

    try:
        return float(make_controller(controller, load_robot(robot)).control_dt), ""
    except (FileNotFoundError, ValueError, ImportError, OSError) as exc:
        return None, f"{type(exc).__name__}: {exc}"


def markdown(rows: list[dict]) -> str:
    cols = [
        ("robot", "robot"),
        ("controller", "controller"),
        ("episodes", "episodes"),
        ("control_steps", "control steps"),
        ("nan_steps", "NaN steps"),
        ("nonfinite_tau", "non-finite tau"),
        ("overlimit_tau", "over-limit tau"),
        ("invalid_commands", "refused commands"),
        ("qp_failures_per_1k", "QP failures / 1k steps"),
        ("nonfinite_inputs_per_1k", "of them NaN input / 1k"),
        ("qp_failures_finite_input_per_1k", "failed QPs (finite input) / 1k"),
        ("fallback_qp_answers_per_1k", "fallback-QP answers / 1k"),
        ("exceptions", "exceptions"),
        ("hangs", "steps > budget (CPU)"),
        ("slow_wall_steps", "steps > budget (wall)"),
        ("timeouts", "watchdog kills"),
        ("crashes", "crashes"),
        ("falls", "falls"),
        ("max_step_ms", "max step wall [ms]"),
        ("max_step_cpu_ms", "max step CPU [ms]"),
    ]
    lines = ["| " + " | ".join(h for _, h in cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        cells = []
        for k, _ in cols:
            v = r.get(k)
            cells.append("-" if v is None else f"{v:.2f}" if isinstance(v, float) else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", type=Path, required=True, metavar="OUT.json", help="write the results here")
    parser.add_argument("--steps", type=int, default=20_000, help="control steps per robot and controller")
    parser.add_argument("--episode-s", type=float, default=3.0, help="simulated time per episode [s]")
    parser.add_argument("--quick", action="store_true", help="smoke test: 40 steps, 0.3 s episodes, Go2 only")
    parser.add_argument("--robots", default=",".join(ROBOTS))
    parser.add_argument("--controllers", default=",".join(CONTROLLERS))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--episode-timeout", type=float, default=None, metavar="S", help="watchdog per episode")
    parser.add_argument(
        "--step-timeout", type=float, default=None, metavar="S", help="watchdog per control step (and set-up)"
    )
    parser.add_argument(
        "--step-budget-ms", type=float, default=100.0, help="a control step over this much CPU time is a hang"
    )
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    if args.quick:
        args.steps, args.episode_s = min(args.steps, 40), 0.3
        if args.robots == ",".join(ROBOTS):
            args.robots = "go2"
        if args.controllers == ",".join(CONTROLLERS):
            args.controllers = "classical,stand"
    if args.steps < 1 or not args.episode_s > 0.0 or args.workers < 1:
        print("error: --steps, --episode-s and --workers must be positive", file=sys.stderr)
        return 2
    if args.json.exists():
        print(f"error: {args.json} exists; remove it or choose another path", file=sys.stderr)
        return 2
    timeout = args.episode_timeout if args.episode_timeout is not None else 30.0 + 10.0 * args.episode_s
    # The first step of an episode builds the robot and the controller in a fresh worker: seconds.
    step_timeout = args.step_timeout if args.step_timeout is not None else (3.0 if args.quick else 15.0)
    robots = [r for r in args.robots.split(",") if r]
    controllers = [c for c in args.controllers.split(",") if c]
    combos, skipped = [], []
    for r in robots:
        for c in controllers:
            dt, why = available(r, c)
            if dt is None:
                skipped.append({"robot": r, "controller": c, "reason": why})
            else:
                combos.append((r, c, dt))
    t0 = time.perf_counter()
    results = soak(
        combos,
        args.steps,
        args.episode_s,
        args.workers,
        timeout,
        step_timeout,
        args.step_budget_ms * 1e-3,
        not args.no_progress,
    )
    rows = [{"robot": r, "controller": c, **summarize(results[(r, c)])} for r, c, _ in combos]
    out = {
        "settings": {
            "steps": args.steps,
            "episode_s": args.episode_s,
            "workers": args.workers,
            "episode_timeout_s": timeout,
            "step_timeout_s": step_timeout,
            "step_budget_ms": args.step_budget_ms,
            "ranges": {
                "push_N": PUSH_N,
                "push_duration_s": PUSH_DURATION_S,
                "friction": FRICTION,
                "latency_s": LATENCY_S,
                "obs_noise": OBS_NOISE,
                "payload_kg": PAYLOAD_KG,
                "command": COMMAND,
                "nan_bursts": NAN_BURSTS,
                "nan_burst_steps": NAN_BURST_STEPS,
                "nan_targets": list(NAN_TARGETS),
            },
        },
        "wall_time_s": time.perf_counter() - t0,
        "rows": rows,
        "skipped": skipped,
        "episodes": {f"{r}/{c}": results[(r, c)] for r, c, _ in combos},
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.json.with_suffix(args.json.suffix + ".tmp")
    tmp.write_text(json.dumps(out, indent=1))
    tmp.replace(args.json)
    print(markdown(rows))
    for s in skipped:
        print(f"skipped {s['robot']}/{s['controller']}: {s['reason']}")
    print(f"wrote {args.json} ({out['wall_time_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
