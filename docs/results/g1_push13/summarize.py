"""Print a time table of a diagnose.py recording around an event (push start .. fall).

PYTHONPATH=$PWD /work/main/.venv/bin/python docs/results/g1_push13/summarize.py /tmp/g1push13/push_s1.npz T0 T1 [EVERY]
"""

from __future__ import annotations

import sys

import numpy as np


def tilt_rp(quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T,) roll, pitch [rad] of (T, 4) wxyz quaternions."""
    w, x, y, z = quat.T
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))
    return roll, pitch


def main() -> None:
    d = np.load(sys.argv[1])
    t0, t1 = float(sys.argv[2]), float(sys.argv[3])
    every = int(sys.argv[4]) if len(sys.argv) > 4 else 10
    t = d["t"]
    roll, pitch = tilt_rp(d["quat"])
    yaw = np.unwrap(
        np.arctan2(
            2 * (d["quat"][:, 0] * d["quat"][:, 3] + d["quat"][:, 1] * d["quat"][:, 2]),
            1 - 2 * (d["quat"][:, 2] ** 2 + d["quat"][:, 3] ** 2),
        )
    )
    sel = np.where((t >= t0) & (t <= t1))[0][::every]
    print(
        "t      z     roll  pitch  yaw   vx    vy   |dcm_ex dcm_ey| rec clk  plan  fz_L  ft/fn_L fz_R  ft/fn_R "
        "| step_L(x,y) step_R(x,y) rel to base  wbc mu"
    )
    for i in sel:
        fh = d["footholds"][i]
        pb = d["p_base"][i]
        c, s = np.cos(yaw[i]), np.sin(yaw[i])
        rel = [(c * (f[0] - pb[0]) + s * (f[1] - pb[1]), -s * (f[0] - pb[0]) + c * (f[1] - pb[1])) for f in fh]
        ff = d["foot_f"][i]
        ratio = [ff[k, 1] / ff[k, 0] if ff[k, 0] > 5 else np.nan for k in range(2)]
        plan = "".join("S" if x else "-" for x in d["contact_plan"][i])
        dcm = d["dcm_err"][i]
        print(
            f"{t[i]:6.3f} {pb[2]:.3f} {np.degrees(roll[i]):5.1f} {np.degrees(pitch[i]):5.1f} {np.degrees(yaw[i]):6.1f} "
            f"{d['v_base'][i][0]:5.2f} {d['v_base'][i][1]:5.2f} | {dcm[0]:6.3f} {dcm[1]:6.3f} | "
            f"{int(d['recovering'][i])} {d['clock_rate'][i]:.2f} {plan} "
            f"{ff[0, 0]:5.0f} {ratio[0]:5.2f} {ff[1, 0]:5.0f} {ratio[1]:5.2f} | "
            f"({rel[0][0]:5.2f},{rel[0][1]:5.2f}) ({rel[1][0]:5.2f},{rel[1][1]:5.2f}) "
            f"{int(d['wbc_ok'][i])}{int(d['wbc_relaxed'][i])} {d['mu_scale'][i]:.2f}"
        )


if __name__ == "__main__":
    main()
