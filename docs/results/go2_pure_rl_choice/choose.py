"""Apply rule.md to the candidates' validation runs and print the ranking (no simulation).

    python docs/results/go2_pure_rl_choice/choose.py RUNS_DIR

RUNS_DIR holds one folder per candidate, named by its iteration, each the ``--out`` of the command in
rule.md (``results.json``).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path


def score(results: dict) -> dict:
    eps = results["episodes"]
    nominal = [e for e in eps if e["scenario"] == "val_nominal"]
    by: dict[str, list[dict]] = {}
    for e in eps:
        by.setdefault(e["scenario"], []).append(e)
    return {
        "survived": sum(not e["fell"] for e in eps),
        "episodes": len(eps),
        "eligible": bool(nominal) and not any(e["fell"] for e in nominal),
        "tie_break": sum(math.log(e["metrics"]["lin_vel_rmse"]) + math.log(e["metrics"]["yaw_rate_rmse"]) for e in eps)
        / len(eps),
        "falls": {s: [e["fall_time_s"] for e in v if e["fell"]] for s, v in by.items() if any(e["fell"] for e in v)},
        "nominal": [sum(e["metrics"][m] for e in nominal) / len(nominal) for m in ("lin_vel_rmse", "yaw_rate_rmse")],
    }


def main() -> int:
    if len(sys.argv) != 2 or not Path(sys.argv[1]).is_dir():
        raise SystemExit("usage: choose.py RUNS_DIR (a folder of <iteration>/results.json)")
    rows = []
    for d in sorted(Path(sys.argv[1]).iterdir(), key=lambda p: int(p.name) if p.name.isdigit() else -1):
        if d.name.isdigit() and (d / "results.json").is_file():
            rows.append((int(d.name), score(json.loads((d / "results.json").read_text()))))
    if not rows:
        raise SystemExit(f"error: no <iteration>/results.json under {sys.argv[1]}")
    chosen = max((r for r in rows if r[1]["eligible"]), key=lambda r: (r[1]["survived"], -r[1]["tie_break"]))
    head = ["checkpoint", "episodes without a fall", "eligible", "tie-break (lower is better)", "falls [s]"]
    print("| " + " | ".join([*head, "val_nominal lin. / yaw-rate RMSE"]) + " |")
    print("|---:|---:|---|---:|---|---|")
    for n, s in rows:
        falls = "; ".join(f"{k}: {', '.join(f'{t:.1f}' for t in v)}" for k, v in s["falls"].items()) or "none"
        name = f"**{n}**" if n == chosen[0] else str(n)
        print(
            f"| {name} | {s['survived']}/{s['episodes']} | {'yes' if s['eligible'] else 'no'} | {s['tie_break']:.3f} "
            f"| {falls} | {s['nominal'][0]:.3f} / {s['nominal'][1]:.3f} |"
        )
    print(f"\nchosen: model_{chosen[0]}.pt")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
