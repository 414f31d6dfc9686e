"""Joint-limit events of diagnose.py recordings: when the waist and the knees reach their position limits,
and for how long, against the pushes and the fall.

    PYTHONPATH=$PWD /work/main/.venv/bin/python docs/results/g1_push13/limit_events.py /tmp/g1push13/push_s0.npz ...
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from robots import load_robot


def main() -> None:
    robot = load_robot("g1")
    lo, hi = robot.model.lowerPositionLimit[7:], robot.model.upperPositionLimit[7:]
    names = robot.joint_names
    margin = 0.03  # [rad] "at the limit": within this of it (or beyond)
    for f in sys.argv[1:]:
        d = np.load(f)
        t, q = d["t"], d["q"]
        dt = float(np.median(np.diff(t)))
        js = Path(f).with_suffix(".json")
        pushes = ""
        if js.is_file():
            try:
                info = json.loads(js.read_text().strip().splitlines()[-1])
                pushes = " pushes " + " ".join(f"{p[0]:.2f}" for p in info["pushes"] if p[0] < t[-1])
            except (ValueError, KeyError):
                pass
        print(f"{Path(f).name}: end {t[-1]:.2f} s{pushes}")
        at = (q <= lo + margin) | (q >= hi - margin)
        for j in np.where(at.any(axis=0))[0]:
            idx = np.where(at[:, j])[0]
            beyond = max(float((lo[j] - q[:, j]).max()), float((q[:, j] - hi[j]).max()))
            print(
                f"    {names[j]:26s} first at {t[idx[0]]:6.2f} s, {len(idx) * dt:5.2f} s in all, "
                f"{np.sum(at[t >= t[-1] - 1.0, j]) * dt:4.2f} s of the last 1 s; beyond it by up to {beyond:.3f} rad"
            )
        print(f"    waist |q| max (yaw, roll, pitch) {np.abs(q[:, 12:15]).max(axis=0).round(2)} rad")


if __name__ == "__main__":
    main()
