"""Go2 gaits on the classical controller: fall time and tracking per gait and speed (issue 16).

    OPENBLAS_NUM_THREADS=1 python benchmarks/go2_gaits.py [--duration 10] [--workers 2] [--state truth]
        [--controller classical] [--seeds 0] [--json out.json] [RUN ...]

RUN: ``gait:vx`` (e.g. ``bound:1.0``) or a gait schedule ``trot>bound>trot:1.0`` (switch at equal
intervals); default: the acceptance set below. One episode per run and seed, in worker processes.
Prints a table: gait, vx [m/s], fall time [s] (``-`` = no fall), vx RMSE, lin RMSE, vy RMSE (the lateral
sway) and yaw-rate RMSE (metrics skip the first 2 s, velocities averaged over 0.2 s: robots.metrics).
"""

from __future__ import annotations

import argparse
import json
import math
from concurrent.futures import ProcessPoolExecutor

#: The acceptance runs of issue 16 and the speeds around them.
DEFAULT_RUNS = (
    "trot:0.5",
    "trot:1.5",
    "trot:2.0",
    "trot:2.5",
    "walking_trot:0.5",
    "walk:0.3",
    "pace:0.5",
    "bound:1.0",
    "bound:1.5",
    "pronk:0.5",
    "trot>bound>trot:1.0",
)


def _episode(job: tuple[str, float, float, int, str, str]) -> dict:
    """One episode ``(gaits, vx, duration, seed, state, controller)`` -> its table row."""
    from hwbc.runner import EpisodeSpec, run_episode
    from robots.sim import constant_command

    gaits, vx, duration, seed, state, controller = job
    names = gaits.split(">")
    options: dict = {"gait": names[0]}
    if len(names) > 1:
        options["gait_schedule"] = tuple((i * duration / len(names), g) for i, g in enumerate(names))
    spec = EpisodeSpec(
        robot="go2",
        controller=controller,
        duration_s=duration,
        command=constant_command(vx),
        seed=seed,
        controller_options=options,
        state=state,
    )
    r = run_episode(spec)
    m = r["metrics"]
    lin, vxe = m["lin_vel_rmse"], m["vx_rmse"]
    vy = math.sqrt(max(lin**2 - vxe**2, 0.0)) if lin is not None and vxe is not None else None
    return {
        "gait": gaits,
        "vx": vx,
        "seed": seed,
        "state": state,
        "controller": controller,
        "fell": r["fell"],
        "fall_time_s": r["fall_time_s"],
        "vx_rmse": vxe,
        "lin_vel_rmse": lin,
        "vy_rmse": vy,
        "yaw_rate_rmse": m["yaw_rate_rmse"],
        "qp_failures": m["qp_failures"],
        "gait_switches": r["controller_info"].get("gait_switches"),
    }


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="*", default=list(DEFAULT_RUNS))
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--state", default="truth", choices=("truth", "estimated"))
    p.add_argument("--controller", default="classical")
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--json", default=None)
    args = p.parse_args()
    jobs = []
    for run in args.runs:
        gaits, _, vx = run.rpartition(":")
        jobs += [(gaits, float(vx), args.duration, s, args.state, args.controller) for s in args.seeds]
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        rows = list(pool.map(_episode, jobs))
    print(f"go2 {args.controller}, state {args.state}, {args.duration:g} s")
    print(
        f"{'gait':22s} {'vx':>5s} {'seed':>4s} {'fall_s':>7s} {'vx_rmse':>8s} {'lin_rmse':>8s} {'vy_rmse':>8s} "
        f"{'yaw_rmse':>8s} {'qp_fail':>7s} {'switches':>8s}"
    )
    for r in rows:
        fall = "-" if not r["fell"] else f"{r['fall_time_s']:.2f}"
        print(
            f"{r['gait']:22s} {r['vx']:5.2f} {r['seed']:4d} {fall:>7s} {_fmt(r['vx_rmse']):>8s} "
            f"{_fmt(r['lin_vel_rmse']):>8s} {_fmt(r['vy_rmse']):>8s} {_fmt(r['yaw_rate_rmse']):>8s} "
            f"{r['qp_failures']!s:>7s} {r['gait_switches']!s:>8s}"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
