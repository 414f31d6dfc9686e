"""Tables of issue 21's acceptance comparison from ``hwbc compare`` result files (no simulation).

    python docs/results/tune_go2/tables.py out/compare_go2_tune/results.json [more results.json ...]

Prints, per scenario, survival and the linear / yaw-rate RMSE (means over the seeds) of every controller
of every file, the sum of both RMSEs over the scenarios, and the acceptance check of issue 21: the tuned
row (``classical_tuned``, else ``classical``) at least as good as ``classical_untuned`` on every scenario's
survival and on the sum of tracking errors, with the seeds that lose.
"""

from __future__ import annotations

import json
import sys


def _mean(agg: dict, m: str) -> float | None:
    e = agg.get(m)
    return e.get("mean") if isinstance(e, dict) else None


def main(paths: list[str]) -> int:
    aggs: dict[str, dict[str, dict]] = {}
    episodes: list[dict] = []
    for p in paths:
        r = json.loads(open(p).read())
        episodes += r["episodes"]
        for sc, by_ctrl in r["aggregates"].items():
            aggs.setdefault(sc, {}).update(by_ctrl)
    ctrls = list(dict.fromkeys(c for by in aggs.values() for c in by))
    head = ["scenario"] + [f"{w} {c}" for w in ("survival", "lin. RMSE", "yaw RMSE") for c in ctrls]
    print("| " + " | ".join(head) + " |")
    print("|---|" + "---:|" * (len(head) - 1))
    sums = dict.fromkeys(ctrls, 0.0)
    for sc, by in aggs.items():
        cells = [sc]
        for c in ctrls:
            a = by[c]
            falls = [e["fall_time_s"] for e in episodes if e["scenario"] == sc and e["controller"] == c and e["fell"]]
            cells.append(
                f"{a['survival_rate']:.2f}" + (f" (falls at {', '.join(f'{t:.1f}' for t in falls)} s)" if falls else "")
            )
        for m in ("lin_vel_rmse", "yaw_rate_rmse"):
            for c in ctrls:
                v = _mean(by[c], m)
                cells.append("–" if v is None else f"{v:.3f}")
                sums[c] += v or 0.0
        print("| " + " | ".join(cells) + " |")
    print("\nsum of lin. + yaw-rate RMSE over the scenarios: " + ", ".join(f"{c} {sums[c]:.4f}" for c in ctrls))
    tuned = "classical_tuned" if "classical_tuned" in ctrls else "classical"
    if "classical_untuned" in ctrls and tuned in ctrls:
        lost = [
            (sc, e["seed"], e["fall_time_s"])
            for sc, by in aggs.items()
            if by[tuned]["survival_rate"] < by["classical_untuned"]["survival_rate"] - 1e-9
            for e in episodes
            if e["scenario"] == sc and e["controller"] == tuned and e["fell"]
        ]
        ok = not lost and sums[tuned] <= sums["classical_untuned"] + 1e-12
        print(f"{tuned} at least as good as classical_untuned (survival per scenario, tracking sum): {ok}")
        for sc, seed, t in lost:
            print(f"  survival loss: {sc} seed {seed} falls at {t:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
