"""Go2 gaits on the classical controller: fall time and tracking per gait and speed (issue 16).

    OPENBLAS_NUM_THREADS=1 python benchmarks/go2_gaits.py [--duration 10] [--workers 2] [--state truth]
        [--controller classical] [--seeds 0] [--json out.json] [RUN ...]

RUN: ``gait:vx`` (e.g. ``bound:1.0``) or a gait schedule ``trot>bound>trot:1.0`` (switch at equal
intervals); default: the acceptance set below. One episode per run and seed, in worker processes.
Prints a table: gait, vx [m/s], fall time [s] (``-`` = no fall), vx RMSE, lin RMSE, vy RMSE (the lateral
sway) and yaw-rate RMSE (metrics skip the first 2 s, velocities averaged over 0.2 s: robots.metrics).

``--sway``: for each run also where the lateral velocity error comes from: the vy RMSE in the heading and
world frames and the part the yaw wobble makes (``-sin(yaw) vx``), the vy RMSE once averaged over a whole
gait cycle (what is left is drift, not sway), the frequency of its largest oscillation, and, over the
phases where exactly one diagonal pair stands, the base's mean lateral velocity, its lead on the pair's
midpoint [cm] and its mean distance from the pair's support line [cm].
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


def _sway(log, period_s: float) -> dict:
    """The lateral-sway decomposition of ``--sway`` (see the module docstring) from a run log."""
    import numpy as np

    from robots.metrics import heading_velocity, moving_average

    dt = log.dt
    m = log.t >= 2.0
    n = int(round(0.2 / dt))
    v_head = heading_velocity(log)
    vy_head = moving_average(v_head, n)[m, 1]
    vy_world = moving_average(log.v_base_world[:, :2], n)[m, 1]
    vy_yaw = moving_average((-np.sin(log.yaw) * log.v_base_world[:, 0])[:, None], n)[m, 0]
    vy_cycle = moving_average(v_head, int(round(period_s / dt)))[m, 1]
    spectrum = np.abs(np.fft.rfft(vy_head - vy_head.mean()))
    freqs = np.fft.rfftfreq(vy_head.size, dt)
    out = {
        "vy_rmse_heading": float(np.sqrt(np.mean(vy_head**2))),
        "vy_rmse_world": float(np.sqrt(np.mean(vy_world**2))),
        "vy_rmse_from_yaw": float(np.sqrt(np.mean(vy_yaw**2))),
        "vy_rmse_cycle_avg": float(np.sqrt(np.mean(vy_cycle**2))),
        "vy_peak_hz": float(freqs[1 + np.argmax(spectrum[1:])]),
        "gait_hz": 1.0 / period_s,
    }
    touch = log.point_contact  # (T, 4) FL, FR, RL, RR
    for name, (a, b), (c, d) in (("FL-RR", (0, 3), (1, 2)), ("FR-RL", (1, 2), (0, 3))):
        sel = m & touch[:, a] & touch[:, b] & ~touch[:, c] & ~touch[:, d]
        if not sel.any():
            continue
        pa, pb, p = log.p_contact_world[sel, a, :2], log.p_contact_world[sel, b, :2], log.p_base_world[sel, :2]
        u = (pb - pa) / np.linalg.norm(pb - pa, axis=1, keepdims=True)
        left = u[:, 0] * (p - pa)[:, 1] - u[:, 1] * (p - pa)[:, 0]
        out[name] = {
            "mean_vy": float(log.v_base_world[sel, 1].mean()),
            "lead_cm": float(100 * (p - 0.5 * (pa + pb))[:, 0].mean()),
            "left_of_line_cm": float(100 * left.mean()),
        }
    return out


def _episode(job: tuple[str, float, float, int, str, str, bool]) -> dict:
    """One episode ``(gaits, vx, duration, seed, state, controller, sway)`` -> its table row."""
    from hwbc.runner import EpisodeSpec, run_episode
    from robots.sim import constant_command

    gaits, vx, duration, seed, state, controller, sway = job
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
    r = run_episode(spec, return_log=sway)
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
        **({"sway": _sway(r["_log"], r["controller_info"]["gait_period_s"])} if sway else {}),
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
    p.add_argument("--sway", action="store_true", help="also decompose the lateral velocity error (see above)")
    args = p.parse_args()
    jobs = []
    for run in args.runs:
        gaits, _, vx = run.rpartition(":")
        jobs += [(gaits, float(vx), args.duration, s, args.state, args.controller, args.sway) for s in args.seeds]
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
        if "sway" in r:
            print("    sway:", json.dumps(r["sway"], separators=(",", ":")))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
