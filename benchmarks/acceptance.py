"""The classical controller's acceptance runs, as a markdown table (the same runs as ``hwbc run``).

    python benchmarks/acceptance.py [--robot go2|g1] [--controller classical] [--json out.json] [--classical JSON]

Each row is one ``hwbc run`` command (shown in the table); metrics skip the first 2 s.
"""

from __future__ import annotations

import argparse
import json
import os
from dataclasses import replace

os.environ.setdefault("OMP_NUM_THREADS", "1")  # small matrices: no threaded BLAS/OpenMP
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from hwbc.runner import EpisodeSpec, run_episode
from robots import load_robot, profiles
from robots.io import atomic_write_json
from robots.sim import Perturbations, Push, constant_command
from wbc import default_classical_config

# (label, vx, vy, yaw_rate, duration, lateral push [N] at 5 s for 0.2 s)
CASES = {
    "go2": [
        ("stand still", 0.0, 0.0, 0.0, 20.0, 0.0),
        ("trot forward", 0.5, 0.0, 0.0, 20.0, 0.0),
        ("trot sideways", 0.0, 0.3, 0.0, 20.0, 0.0),
        ("turn", 0.0, 0.0, 0.8, 20.0, 0.0),
        ("trot + 40 N push", 0.5, 0.0, 0.0, 20.0, 40.0),
    ],
    "g1": [
        ("stand still", 0.0, 0.0, 0.0, 20.0, 0.0),
        ("walk forward", 0.3, 0.0, 0.0, 20.0, 0.0),
        ("turn", 0.0, 0.0, 0.5, 20.0, 0.0),
        ("walk + 60 N push", 0.3, 0.0, 0.0, 20.0, 60.0),
        ("walk + 100 N push", 0.3, 0.0, 0.0, 20.0, 100.0),
    ],
}


def command_line(robot: str, controller: str, vx: float, vy: float, wz: float, dur: float, push: float) -> str:
    cmd = f"hwbc run {robot} --controller {controller} --duration {dur:g}"
    for flag, value in (("--vx", vx), ("--vy", vy), ("--yaw-rate", wz)):
        if value:
            cmd += f" {flag} {value:g}"
    if push:
        cmd += f" --push-force {push:g} --push-time 5 --push-duration 0.2 --push-direction y"
    return cmd


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", default="go2", choices=sorted(CASES))
    parser.add_argument("--controller", default="classical")
    parser.add_argument("--json", help="write the result objects to this file")
    parser.add_argument(
        "--classical",
        default="{}",
        help="JSON: a partial ClassicalConfig over the robot profile's, to measure an option that is off by default",
    )
    args = parser.parse_args()
    try:
        overrides = json.loads(args.classical)
        if not isinstance(overrides, dict):
            raise ValueError("not a JSON object")
        if overrides:
            prof = profiles.get_profile(args.robot)
            merged = profiles.merge_dicts(prof.classical, overrides)
            profiles.PROFILES[args.robot] = replace(prof, classical=merged)
            default_classical_config(load_robot(args.robot))  # a bad key or value fails here, named
    except ValueError as e:
        parser.error(f"--classical: {e}")
    rows, results = [], []
    for label, vx, vy, wz, dur, push in CASES[args.robot]:
        pushes = (Push(5.0, 0.2, (0.0, push, 0.0)),) if push else ()
        spec = EpisodeSpec(
            robot=args.robot,
            controller=args.controller,
            duration_s=dur,
            command=constant_command(vx, vy, wz),
            perturbations=Perturbations(pushes=pushes),
        )
        r = run_episode(spec)
        m = r["metrics"]
        results.append({"label": label, **r})
        rows.append(
            f"| {label} | `{command_line(args.robot, args.controller, vx, vy, wz, dur, push)}` | "
            f"{'yes' if r['fell'] else 'no'} | {m['vx_rmse']:.3f} | {m['lin_vel_rmse']:.3f} | "
            f"{m['yaw_rate_rmse']:.3f} | {m['qp_failures']} | {m['control_ms_median']:.2f} | "
            f"{r['realtime_factor']:.1f}x |"
        )
        print(rows[-1], flush=True)
    print()
    print(
        "| run | command | fell | vx RMSE [m/s] | lin. vel. RMSE [m/s] | yaw-rate RMSE [rad/s] | QP failures | "
        "control ms (median) | real-time factor |"
    )
    print("|---|---|---|---:|---:|---:|---:|---:|---:|")
    print("\n".join(rows))
    if args.json:
        atomic_write_json(args.json, results, indent=2)


if __name__ == "__main__":
    main()
