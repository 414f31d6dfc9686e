"""Per push of diagnose.py recordings: its delta-v and direction, the largest DCM error and whether the push
recovery switched on in the 1 s after it, the footholds' largest step from the base, the joint-limit contacts
(knees, waist) and the WBC's relaxed answers in the 1.5 s after it.

    PYTHONPATH=$PWD /work/main/.venv/bin/python docs/results/g1_push13/push_table.py /tmp/g1push13/push_s0.npz ...
(the pushes are read from the .json line diagnose.py printed, saved beside the .npz)
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from robots import load_robot
from wbc.classical import default_classical_config

MASS_NOTE = "delta-v = |F| x 0.1 s / m"


def main() -> None:
    robot = load_robot("g1")
    cfg = default_classical_config(robot)
    lo = robot.model.lowerPositionLimit[7:]
    knees = [robot.joint_names.index(n) for n in ("left_knee_joint", "right_knee_joint")]
    waist = [robot.joint_names.index(n) for n in ("waist_roll_joint", "waist_pitch_joint")]
    print(
        f"step bounds: max_step_length {cfg.max_step_length} m, width {cfg.min_step_width}..{cfg.max_step_width} m;"
        f" push recovery min_dcm_error {cfg.push_recovery.min_dcm_error} m; mass {robot.mass:.1f} kg ({MASS_NOTE})"
    )
    for f in sys.argv[1:]:
        d = np.load(f)
        t, q = d["t"], d["q"]
        info = json.loads(Path(f).with_suffix(".json").read_text().strip().splitlines()[-1])
        print(f"{Path(f).name}: fell {info['fell']} at {info['fall_time_s']}")
        for t0, force in info["pushes"]:
            if t0 > t[-1]:
                break
            dv = math.hypot(*force) * 0.1 / robot.mass
            direction = math.degrees(math.atan2(force[1], force[0]))
            m1 = (t >= t0) & (t < t0 + 1.0)
            m15 = (t >= t0) & (t < t0 + 1.5)
            dcm = np.hypot(d["dcm_err"][m1, 0], d["dcm_err"][m1, 1])
            rec = bool(d["recovering"][m1].any())
            knee_at = (q[m15][:, knees] <= lo[knees] + 0.03).any()
            waist_at = np.abs(q[m15][:, waist]).max(axis=0)
            # the footholds' distance from the base (heading frame not needed for the magnitude)
            rel = d["footholds"][m1][:, :, :2] - d["p_base"][m1][:, None, :2]
            step = np.hypot(rel[..., 0], rel[..., 1]).max()
            print(
                f"    push {t0:6.2f} s dv {dv:.2f} m/s dir {direction:6.0f} deg: DCM error max {dcm.max():.3f} m, "
                f"recovery {'on' if rec else 'off'}, foothold <= {step:.2f} m from the base; 1.5 s after: knee at "
                f"its limit {'yes' if knee_at else 'no'}, waist |roll|,|pitch| max {waist_at.round(2)} (limit 0.52), "
                f"WBC relaxed {int(d['wbc_relaxed'][m15].sum())}"
            )


if __name__ == "__main__":
    main()
