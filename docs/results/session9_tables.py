"""Session 9 tables: the Go2 comparison with the tuned classical default (no simulation).

    python docs/results/session9_tables.py RESULTS.json [--old OLD.json ...] [--tuned-base HYB.json]

RESULTS.json: ``hwbc compare go2 --controllers classical_untuned,classical,hybrid ...`` (``classical`` =
the shipped tuned config since session 9). Prints

* the README table (survival, linear / yaw-rate RMSE means over seeds, estimator velocity RMSE on the
  estimated state) of the three rows, with the best of each pair of RMSEs in bold;
* bit-identity of episodes shared with older files (``--old``: a file whose ``classical`` was the untuned
  config, or with ``classical_untuned`` / ``hybrid`` rows): same scenario, controller (``classical`` of an
  old file read as ``classical_untuned``), seed -> every metric equal;
* the hybrid's standing per scenario against the tuned row and against the untuned one, by the rule of
  ``hwbc tune``'s score: a win is more survival, or the same survival with both RMSEs lower; a loss is less
  survival, or the same survival with both RMSEs higher; else mixed;
* with ``--tuned-base``: the same for the residual on the tuned base (``hybrid_tuned_base``) against the
  tuned row.
"""

from __future__ import annotations

import argparse
import json
import math

METRICS = ("lin_vel_rmse", "yaw_rate_rmse")


def _mean(agg: dict, m: str) -> float:
    e = agg.get(m)
    return float(e["mean"]) if isinstance(e, dict) and e.get("mean") is not None else math.nan


def _falls(episodes: list[dict], scenario: str, controller: str) -> list[float]:
    return [
        e["fall_time_s"] for e in episodes if e["scenario"] == scenario and e["controller"] == controller and e["fell"]
    ]


def standing(a: dict, b: dict) -> str:
    """``a`` against ``b`` (aggregates of one scenario): win / loss / mixed / tie, by survival then both RMSEs."""
    sa, sb = a["survival_rate"], b["survival_rate"]
    if sa > sb + 1e-9:
        return "win (survival)"
    if sa < sb - 1e-9:
        return "loss (survival)"
    lower = [_mean(a, m) < _mean(b, m) for m in METRICS]
    higher = [_mean(a, m) > _mean(b, m) for m in METRICS]
    if all(lower):
        return "win (both RMSEs lower)"
    if all(higher):
        return "loss (both RMSEs higher)"
    if not any(lower) and not any(higher):
        return "tie"
    return "mixed (lin. " + ("lower" if lower[0] else "higher") + ", yaw " + ("lower" if lower[1] else "higher") + ")"


def table(r: dict, ctrls: list[str]) -> None:
    est = r["meta"].get("state") == "estimated"
    head = ["scenario"] + [f"survival {c}" for c in ctrls]
    head += [f"lin. vel. RMSE [m/s] {c}" for c in ctrls] + [f"yaw-rate RMSE [rad/s] {c}" for c in ctrls]
    if est:
        head += [f"estimator vel. RMSE [m/s] {c}" for c in ctrls]
    print("| " + " | ".join(head) + " |")
    print("|---|" + "---:|" * (len(head) - 1))
    sums = dict.fromkeys(ctrls, 0.0)
    for sc, by in r["aggregates"].items():
        cells = [sc]
        for c in ctrls:
            falls = _falls(r["episodes"], sc, c)
            s = f"{by[c]['survival_rate']:.2f}"
            cells.append(s + (f" (falls at {', '.join(f'{t:.1f}' for t in falls)} s)" if falls else ""))
        for m in METRICS:
            vals = {c: _mean(by[c], m) for c in ctrls}
            best = min(vals.values())
            for c in ctrls:
                sums[c] += vals[c]
                cells.append(f"**{vals[c]:.3f}**" if vals[c] == best else f"{vals[c]:.3f}")
        if est:
            cells += [f"{_mean(by[c], 'estimator_vel_rmse'):.3f}" for c in ctrls]
        print("| " + " | ".join(cells) + " |")
    print("\nsum of lin. + yaw-rate RMSE over the scenarios: " + ", ".join(f"{c} {sums[c]:.4f}" for c in ctrls))


def identity(r: dict, old_paths: list[str]) -> None:
    new = {(e["scenario"], e["controller"], e["seed"]): e for e in r["episodes"]}
    for p in old_paths:
        old = json.loads(open(p).read())
        same = diff = 0
        notes = []
        for e in old["episodes"]:
            c = e["controller"]
            if c == "classical":  # an old file: classical was the untuned config then
                c = "classical_untuned"
            if c == "classical_tuned":
                c = "classical"
            k = (e["scenario"], c, e["seed"])
            if k not in new:
                continue
            n = new[k]
            keys = [m for m in e["metrics"] if m not in ("control_ms_median", "control_ms_p99")]
            equal = n["fell"] == e["fell"] and all(
                (n["metrics"].get(m) == e["metrics"].get(m))
                or (
                    isinstance(e["metrics"].get(m), float)
                    and isinstance(n["metrics"].get(m), float)
                    and math.isnan(e["metrics"][m])
                    and math.isnan(n["metrics"][m])
                )
                for m in keys
            )
            same += equal
            diff += not equal
            if not equal:
                dm = {
                    m: (e["metrics"].get(m), n["metrics"].get(m))
                    for m in METRICS
                    if e["metrics"].get(m) != n["metrics"].get(m)
                }
                notes.append(f"{k}: fell {e['fell']} -> {n['fell']}, {dm}")
        print(f"{p}: {same} episodes identical (all metrics but control times), {diff} differ")
        for line in notes:
            print("  " + line)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("results")
    p.add_argument("--old", nargs="*", default=[])
    p.add_argument("--tuned-base", default=None)
    a = p.parse_args()
    r = json.loads(open(a.results).read())
    ctrls = [c for c in ("classical_untuned", "classical", "hybrid") if c in r["meta"]["controllers"]]
    print(f"state: {r['meta'].get('state')}, seeds {r['meta']['seeds']}\n")
    table(r, ctrls)
    print()
    identity(r, a.old)
    if not {"hybrid", "classical", "classical_untuned"} <= set(ctrls):
        return 0
    print("\nhybrid (shipped residual, untuned base) against:")
    print("| scenario | tuned `classical` | `classical_untuned` | baseline's tuning? |")
    print("|---|---|---|---|")
    for sc, by in r["aggregates"].items():
        t = standing(by["hybrid"], by["classical"])
        u = standing(by["hybrid"], by["classical_untuned"])
        gone = u.startswith("win") and not t.startswith("win")
        print(f"| {sc} | {t} | {u} | {'yes: a win over the untuned only' if gone else '-'} |")
    if a.tuned_base:
        hb = json.loads(open(a.tuned_base).read())
        print("\nhybrid_tuned_base (the residual on the tuned base, session 8) against the tuned `classical`:")
        print("| scenario | survival | lin. | yaw | standing |")
        print("|---|---|---|---|---|")
        for sc, by in r["aggregates"].items():
            h = hb["aggregates"][sc]["hybrid_tuned_base"]
            c = by["classical"]
            print(
                f"| {sc} | {h['survival_rate']:.2f} / {c['survival_rate']:.2f} | "
                f"{_mean(h, 'lin_vel_rmse'):.3f} / {_mean(c, 'lin_vel_rmse'):.3f} | "
                f"{_mean(h, 'yaw_rate_rmse'):.3f} / {_mean(c, 'yaw_rate_rmse'):.3f} | {standing(h, c)} |"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
