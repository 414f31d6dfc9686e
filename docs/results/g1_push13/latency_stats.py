"""Latency (20 ms) against no latency, same walk and seed: base height, knee limit, impacts, spectra.

PYTHONPATH=$PWD /work/main/.venv/bin/python docs/results/g1_push13/latency_stats.py /tmp/g1push13 0 2
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

KNEE_LOWER = -0.087  # [rad] the G1 knee's lower position limit (URDF)
LEG = slice(0, 12)


def spectrum_peaks(x: np.ndarray, dt: float, fmin: float = 2.0, n: int = 3) -> list[tuple[float, float]]:
    """The ``n`` largest peaks (frequency [Hz], amplitude share) of (T, k) signals' summed spectrum above fmin."""
    x = x - x.mean(axis=0)
    win = np.hanning(len(x))[:, None]
    p = (np.abs(np.fft.rfft(x * win, axis=0)) ** 2).sum(axis=1)
    f = np.fft.rfftfreq(len(x), dt)
    m = f >= fmin
    p, f = p[m], f[m]
    idx = np.argsort(p)[::-1]
    out, total = [], p.sum()
    for i in idx:
        if all(abs(f[i] - g) > 1.0 for g, _ in out):
            out.append((float(f[i]), float(p[i] / total)))
        if len(out) == n:
            break
    return out


def band_power(x: np.ndarray, dt: float, lo: float, hi: float) -> float:
    """Mean power of (T, k) signals in [lo, hi) Hz [unit^2]."""
    x = x - x.mean(axis=0)
    f = np.fft.rfftfreq(len(x), dt)
    p = (np.abs(np.fft.rfft(x, axis=0)) ** 2).sum(axis=1) / len(x) ** 2
    return float(p[(f >= lo) & (f < hi)].sum())


def main() -> None:
    root = Path(sys.argv[1])
    for seed in sys.argv[2:]:
        for tag in ("_nolat", ""):
            f = root / f"latency{tag}_s{seed}.npz"
            if not f.is_file():
                continue
            d = np.load(f)
            t = d["t"]
            dt = float(np.median(np.diff(t)))
            end = t[-1]
            m = (t >= 2.0) & (t < min(end - 0.5, 2.0 + 4.0))  # walking, before the last 0.5 s
            q, qd = d["q"][m], d["qd"][m]
            z = d["p_base"][m, 2]
            knee = np.minimum(q[:, 3], q[:, 9])
            fz = d["foot_f"][m][:, :, 0].max(axis=1)
            w = np.gradient(np.unwrap(2 * np.arctan2(d["quat"][m, 1], d["quat"][m, 0])), dt)
            tau = d["tau_applied"][m][:, LEG] if "tau_applied" in d else d["tau"][m][:, LEG]
            print(
                f"seed {seed} {'latency 20 ms' if not tag else 'no latency  '} (t {t[m][0]:.1f}-{t[m][-1]:.1f} s, "
                f"end {end:.2f} s): base z mean {z.mean():.3f} max {z.max():.3f} m; stance knee < 0.05 rad "
                f"{100 * np.mean(knee < 0.05):.1f} % of the time, min {knee.min():.2f} (limit {KNEE_LOWER}); "
                f"foot fz p99 {np.percentile(fz, 99):.0f} N max {fz.max():.0f} N"
            )
            peaks = [(round(a, 1), round(b, 2)) for a, b in spectrum_peaks(qd[:, LEG], dt)]
            roll_peaks = [(round(a, 1), round(b, 2)) for a, b in spectrum_peaks(w[:, None], dt)]
            qd_lo, qd_hi = band_power(qd[:, LEG], dt, 5, 15), band_power(qd[:, LEG], dt, 15, 40)
            tau_lo, tau_hi = band_power(tau, dt, 5, 15), band_power(tau, dt, 15, 40)
            print(
                f"    leg joint velocity spectrum peaks (Hz, share) {peaks}; power 5-15 Hz {qd_lo:.4f} "
                f"15-40 Hz {qd_hi:.4f} (rad/s)^2; leg torque 5-15 Hz {tau_lo:.2f} 15-40 Hz {tau_hi:.2f} (N m)^2; "
                f"roll rate peaks {roll_peaks}"
            )


if __name__ == "__main__":
    main()
