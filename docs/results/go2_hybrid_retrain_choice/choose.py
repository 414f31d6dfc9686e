"""Apply rule.md to the residual candidates' validation runs and print the ranking (no simulation).

    python docs/results/go2_hybrid_retrain_choice/choose.py RUNS_DIR [REFERENCE.json]

RUNS_DIR holds one folder per candidate (``shipped``, or the checkpoint's iteration), each the ``--out``
of the command in rule.md (``results.json``). REFERENCE.json (default
``docs/results/go2_pure_rl_choice/classical/results.json``): the classical default on the same
scenarios and seeds.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from session9_tables import standing

ROOT = Path(__file__).resolve().parents[3]
REFERENCE = ROOT / "docs/results/go2_pure_rl_choice/classical/results.json"
METRICS = ("lin_vel_rmse", "yaw_rate_rmse")


def score(candidate: dict, reference: dict) -> dict:
    """rule.md's eligibility, score and tie-break of one candidate's aggregates against the reference's."""
    for key in ("robot", "seeds", "state", "sensors", "dt", "scenarios"):  # the rule's runs, both of them
        if candidate["meta"].get(key) != reference["meta"].get(key):
            raise SystemExit(f"error: the candidate's run differs from the reference's in {key}")
    if "hybrid" not in candidate["meta"]["controllers"] or "classical" not in reference["meta"]["controllers"]:
        raise SystemExit("error: the candidate needs a hybrid row and the reference a classical one")
    ca = candidate["aggregates"]
    ra = {sc: by["classical"] for sc, by in reference["aggregates"].items()}
    if set(ca) != set(ra) or "val_nominal" not in ca:
        raise SystemExit(f"error: scenarios differ or lack val_nominal: {sorted(set(ca) ^ set(ra))}")
    hyb = {sc: by["hybrid"] for sc, by in ca.items()}
    nom, ref_nom = hyb["val_nominal"], ra["val_nominal"]
    ratios = [nom[m]["mean"] / ref_nom[m]["mean"] for m in METRICS]
    eligible = nom["survival_rate"] == 1.0 and all(r <= 1.10 for r in ratios)
    verdicts = {sc: standing(hyb[sc], ra[sc]) for sc in hyb if sc != "val_nominal"}
    wins = sum(v.startswith("win") for v in verdicts.values())
    losses = sum(v.startswith("loss") for v in verdicts.values())
    tie_break = sum(math.log(hyb[sc][m]["mean"] / ra[sc][m]["mean"]) for sc in verdicts for m in METRICS) / len(
        verdicts
    )
    survived = sum(not e["fell"] for e in candidate["episodes"])
    return {
        "eligible": eligible,
        "nominal_ratios": ratios,
        "wins": wins,
        "losses": losses,
        "score": wins - losses,
        "tie_break": tie_break,
        "survived": f"{survived}/{len(candidate['episodes'])}",
        "verdicts": verdicts,
    }


def main() -> int:
    if len(sys.argv) not in (2, 3):
        raise SystemExit("usage: choose.py RUNS_DIR [REFERENCE.json]")
    runs = Path(sys.argv[1])
    reference = json.loads(Path(sys.argv[2] if len(sys.argv) == 3 else REFERENCE).read_text())
    rows = {}
    for d in sorted(p for p in runs.iterdir() if (p / "results.json").is_file()):
        rows[d.name] = score(json.loads((d / "results.json").read_text()), reference)
    if not rows:
        raise SystemExit(f"error: no candidate results under {runs}")
    ranked = sorted(rows, key=lambda k: (not rows[k]["eligible"], -rows[k]["score"], rows[k]["tie_break"]))
    print("| candidate | survived | eligible (val_nominal lin. / yaw ratio) | wins | losses | score | tie-break |")
    print("|---|---:|---|---:|---:|---:|---:|")
    for k in ranked:
        r = rows[k]
        lin, yaw = r["nominal_ratios"]
        print(
            f"| {k} | {r['survived']} | {'yes' if r['eligible'] else 'no'} ({lin:.3f} / {yaw:.3f}) | {r['wins']} "
            f"| {r['losses']} | {r['score']} | {r['tie_break']:.3f} |"
        )
    print("\nper scenario, against the classical default:")
    for k in ranked:
        print(f"- {k}: " + "; ".join(f"{sc} {v}" for sc, v in rows[k]["verdicts"].items()))
    best = ranked[0]
    print(f"\nchosen: {best}" if rows[best]["eligible"] else "\nno eligible candidate")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
