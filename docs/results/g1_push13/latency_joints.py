"""Per-joint 10-16 Hz velocity power, latency 20 ms over none (same seed, t 2-4.8 s).

PYTHONPATH=$PWD /work/main/.venv/bin/python docs/results/g1_push13/latency_joints.py /tmp/g1push13 2
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from robots import load_robot


def band(x: np.ndarray, dt: float, lo: float, hi: float) -> np.ndarray:
    """(k,) power of (T, k) signals in [lo, hi) Hz."""
    x = x - x.mean(axis=0)
    f = np.fft.rfftfreq(len(x), dt)
    p = np.abs(np.fft.rfft(x, axis=0)) ** 2 / len(x) ** 2
    return p[(f >= lo) & (f < hi)].sum(axis=0)


def main() -> None:
    root, seed = Path(sys.argv[1]), sys.argv[2]
    names = load_robot("g1").joint_names
    out = {}
    for tag in ("_nolat", ""):
        d = np.load(root / f"latency{tag}_s{seed}.npz")
        t = d["t"]
        m = (t >= 2.0) & (t < 4.8)
        dt = float(np.median(np.diff(t)))
        out[tag] = (band(d["qd"][m], dt, 10, 16), band(d["tau_applied"][m], dt, 10, 16))
    ratio = out[""][0] / np.maximum(out["_nolat"][0], 1e-9)
    for j in np.argsort(out[""][0])[::-1][:10]:
        print(
            f"{names[j]:28s} qd 10-16 Hz power {out['_nolat'][0][j]:.5f} -> {out[''][0][j]:.5f} (x{ratio[j]:.1f}); "
            f"tau {out['_nolat'][1][j]:.2f} -> {out[''][1][j]:.2f} (N m)^2"
        )


if __name__ == "__main__":
    main()
