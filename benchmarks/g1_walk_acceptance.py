"""Issue 15's G1 classical-walk acceptance runs, as a markdown table (the same runs as ``hwbc run``).

    python benchmarks/g1_walk_acceptance.py [--state truth|estimated|both] [--seeds 1 2 3]
        [--cases vx08 vy03 ...] [--duration 10] [--workers 2] [--json out.json] [--classical JSON]
        [--controller classical|classical_tuned|classical_untuned]

Each case is one ``hwbc run g1 --controller classical ...`` command (printed in the table), run for every
seed in worker processes. Tracking metrics skip the first 2 s (as ``hwbc run``'s); ``vy_rmse`` is computed
here from the run's log like ``vx_rmse`` (0.2 s moving average of the heading-frame velocity).
Acceptance (issue 15): no fall anywhere; vx RMSE < 0.1 at vx 0.8, vy RMSE < 0.1 at vy 0.3, yaw-rate RMSE
< 0.1 at 0.5 rad/s.
"""

from __future__ import annotations

import argparse
import json
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # small matrices: threaded BLAS only costs here
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace

import numpy as np

from hwbc.runner import EpisodeSpec, run_episode
from robots import load_robot, profiles
from robots.io import atomic_write_json
from robots.metrics import heading_velocity, moving_average
from robots.sim import Perturbations, Push, constant_command
from wbc import default_classical_config


@dataclass(frozen=True)
class Case:
    """One acceptance run: command (vx [m/s], vy [m/s], yaw rate [rad/s]), perturbations and the flags
    ``hwbc run`` takes for them."""

    name: str
    vx: float = 0.0
    vy: float = 0.0
    yaw_rate: float = 0.0
    obs_noise: float = 0.0
    friction: float = 1.0
    push_n: tuple[float, float] = (0.0, 0.0)  # (x, y) force [N], heading frame, at 5 s for 0.2 s
    limit: tuple[str, float] | None = None  # (metric, bound) the issue asks for

    def flags(self) -> str:
        out = ""
        for flag, value in (("--vx", self.vx), ("--vy", self.vy), ("--yaw-rate", self.yaw_rate)):
            if value:
                out += f" {flag} {value:g}"
        if self.obs_noise:
            out += f" --obs-noise {self.obs_noise:g}"
        if self.friction != 1.0:
            out += f" --friction {self.friction:g}"
        fx, fy = self.push_n
        if fx or fy:
            axis, force = ("x", fx) if fx else ("y", fy)
            out += f" --push-force {force:g} --push-time 5 --push-duration 0.2 --push-direction {axis}"
        return out


CASES = {
    c.name: c
    for c in (
        Case("vx08", vx=0.8, limit=("vx_rmse", 0.1)),
        Case("vy03", vy=0.3, limit=("vy_rmse", 0.1)),
        Case("yaw05", yaw_rate=0.5, limit=("yaw_rate_rmse", 0.1)),
        Case("noise", vx=0.3, obs_noise=1.0),
        Case("friction05", vx=0.3, friction=0.5),
        Case("push_x", vx=0.3, push_n=(150.0, 0.0)),
        Case("push_+y", vx=0.3, push_n=(0.0, 150.0)),
        Case("push_-y", vx=0.3, push_n=(0.0, -150.0)),
    )
}


def set_classical_overrides(overrides: dict) -> None:
    """Merge ``overrides`` (a partial ``ClassicalConfig`` dict) into the G1 profile's ``classical`` part, in
    this process (also the workers' initializer: every run then builds its controller with them)."""
    if overrides:
        prof = profiles.get_profile("g1")
        profiles.PROFILES["g1"] = replace(prof, classical=profiles.merge_dicts(prof.classical, overrides))


def run_case(args: tuple) -> dict:
    """One episode: (case name, state, seed, duration [s][, controller]) -> a row dict (controller:
    ``classical`` unless given, e.g. ``classical_tuned`` to measure the shipped tuned file before the switch)."""
    name, state, seed, duration = args[:4]
    controller = args[4] if len(args) > 4 else "classical"
    c = CASES[name]
    fx, fy = c.push_n
    pushes = (Push(5.0, 0.2, (fx, fy, 0.0)),) if (fx or fy) else ()
    spec = EpisodeSpec(
        robot="g1",
        controller=controller,
        duration_s=duration,
        command=constant_command(c.vx, c.vy, c.yaw_rate),
        perturbations=Perturbations(pushes=pushes, friction_scale=c.friction, obs_noise=c.obs_noise),
        seed=seed,
        state=state,
    )
    res = run_episode(spec, return_log=True)
    log = res.pop("_log")
    m = res["metrics"]
    t = log.t
    mask = t >= t[0] + min(2.0, 0.5 * (t[-1] - t[0]))
    v = moving_average(heading_velocity(log), int(round(0.2 / log.dt)))
    vy_rmse = float(np.sqrt(np.mean((v[mask, 1] - log.command[mask, 1]) ** 2)))
    return {
        "case": name,
        "state": state,
        "seed": seed,
        "fell": res["fell"],
        "fall_time_s": res["fall_time_s"],
        "vx_rmse": m["vx_rmse"],
        "vy_rmse": vy_rmse,
        "lin_vel_rmse": m["lin_vel_rmse"],
        "yaw_rate_rmse": m["yaw_rate_rmse"],
        "qp_failures": m["qp_failures"],
        "push_recoveries": res["controller_info"].get("push_recoveries"),  # ClassicalConfig.push_recovery's gate
        "command": f"hwbc run g1 --controller {controller} --duration {duration:g} --seed {seed}{c.flags()}"
        + ("" if state == "truth" else f" --state {state}"),
    }


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


def table(rows: list[dict]) -> str:
    """Markdown: one line per (case, state), seeds side by side."""
    out = [
        "| case | state | flags | falls (fall time s) | vx RMSE | vy RMSE | yaw RMSE | limit | pass |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    keys = list(dict.fromkeys((r["case"], r["state"]) for r in rows))
    for name, state in keys:
        rs = sorted((r for r in rows if r["case"] == name and r["state"] == state), key=lambda r: r["seed"])
        c = CASES[name]
        falls = ", ".join(f"{r['fall_time_s']:.2f}" if r["fell"] else "-" for r in rs)
        ok = not any(r["fell"] for r in rs)
        lim = "-"
        if c.limit is not None:
            metric, bound = c.limit
            lim = f"{metric} < {bound:g}"
            ok = ok and all(r[metric] < bound for r in rs)
        cols = [" / ".join(_fmt(r[k]) for r in rs) for k in ("vx_rmse", "vy_rmse", "yaw_rate_rmse")]
        verdict = "yes" if ok else "NO"
        out.append(f"| {name} | {state} | `{c.flags().strip()}` | {falls} | {' | '.join(cols)} | {lim} | {verdict} |")
    return "\n".join(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--state", choices=("truth", "estimated", "both"), default="both")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--cases", nargs="+", choices=sorted(CASES), default=list(CASES))
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", help="write the rows to this file")
    parser.add_argument(
        "--controller",
        default="classical",
        choices=("classical", "classical_tuned", "classical_untuned"),
        help="the classical controller to run (classical_tuned: wbc/tuned/g1.json whatever its default flag)",
    )
    parser.add_argument(
        "--classical",
        default="{}",
        help="JSON: a partial ClassicalConfig over the G1 profile's (e.g. "
        "'{\"com_joint_velocity_filter_hz\": 1.0}'), to measure an option that is off by default",
    )
    args = parser.parse_args()
    try:
        overrides = json.loads(args.classical)
        if not isinstance(overrides, dict):
            raise ValueError("not a JSON object")
        set_classical_overrides(overrides)
        default_classical_config(load_robot("g1"))  # a bad key or value fails here, named
    except ValueError as e:
        parser.error(f"--classical: {e}")
    states = ("truth", "estimated") if args.state == "both" else (args.state,)
    jobs = [(c, s, seed, args.duration, args.controller) for s in states for c in args.cases for seed in args.seeds]
    if args.workers > 1:
        with ProcessPoolExecutor(args.workers, initializer=set_classical_overrides, initargs=(overrides,)) as pool:
            rows = list(pool.map(run_case, jobs))
    else:
        rows = [run_case(j) for j in jobs]
    print(table(rows))
    if args.json:
        atomic_write_json(args.json, rows)


if __name__ == "__main__":
    main()
