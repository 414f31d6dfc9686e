"""Session 12: the Go2 comparison's three rows, classical, hybrid and pure RL (no simulation).

    python docs/results/session12_three_rows.py [MERGED.json] [PURE_RL.json]
    python docs/results/session12_three_rows.py --one RESULTS.json   # one run, three rows (G1: external)

MERGED.json (default ``docs/results/compare_go2_estimated_session9_merged.json``): the classical and
hybrid rows (session 9; the code they run has not changed since for the comparison's scenarios, README
"Results: classical vs hybrid on Go2"). PURE_RL.json (default
``docs/results/compare_go2_estimated_pure_rl_session12/results.json``): ``hwbc compare go2 --controllers
pure_rl --scenarios all --seeds 3`` with the shipped ``hwbc/policies/go2_pure_rl``. Both on the same
scenarios, seeds and state. Prints the table of ``session9_tables.table`` with the four rows, and the
pure-RL policy's standing per scenario against the classical default and the hybrid (``standing``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from session9_tables import standing, table

ROOT = Path(__file__).resolve().parents[2]


def merge(merged: dict, pure: dict) -> dict:
    """One results dict with the pure-RL row added; refuses files of different scenarios, seeds or state."""
    for key in ("seeds", "state", "robot", "sensors", "dt", "scenarios"):
        if merged["meta"].get(key) != pure["meta"].get(key):
            raise SystemExit(f"error: the files differ in {key}")
    if set(merged["aggregates"]) != set(pure["aggregates"]):
        raise SystemExit("error: the files have different scenarios")
    out = {"meta": dict(merged["meta"]), "episodes": merged["episodes"] + pure["episodes"], "aggregates": {}}
    out["meta"]["controllers"] = [*merged["meta"]["controllers"], "pure_rl"]
    for sc, by in merged["aggregates"].items():
        out["aggregates"][sc] = {**by, "pure_rl": pure["aggregates"][sc]["pure_rl"]}
    return out


def main() -> int:
    if sys.argv[1:2] == ["--one"]:
        if len(sys.argv) != 3:
            raise SystemExit("usage: session12_three_rows.py --one RESULTS.json")
        r = json.loads(Path(sys.argv[2]).read_text())
        # The G1's pure-RL row is unitree_rl_gym's policy, run as ``external``.
        rows = ("classical_untuned", "classical", "hybrid", "pure_rl", "external")
        ctrls = [c for c in rows if c in r["meta"]["controllers"]]
        if not {"classical", "hybrid"} <= set(ctrls) or not {"pure_rl", "external"} & set(ctrls):
            raise SystemExit(f"error: {sys.argv[2]} lacks one of the rows classical, hybrid, pure_rl (or external)")
    else:
        args = sys.argv[1:] + [None, None]
        merged_path = Path(args[0] or ROOT / "docs/results/compare_go2_estimated_session9_merged.json")
        pure_path = Path(args[1] or ROOT / "docs/results/compare_go2_estimated_pure_rl_session12/results.json")
        r = merge(json.loads(merged_path.read_text()), json.loads(pure_path.read_text()))
        ctrls = ["classical_untuned", "classical", "hybrid", "pure_rl"]
    print(f"state: {r['meta'].get('state')}, seeds {r['meta']['seeds']}\n")
    table(r, ctrls)
    pure = ctrls[-1]
    print(f"\nagainst classical (the tuned default): hybrid / {pure}; {pure} against hybrid:")
    for sc, by in r["aggregates"].items():
        vs = [standing(by[c], by["classical"]) for c in ("hybrid", pure)]
        print(f"- {sc}: {vs[0]} / {vs[1]}; {standing(by[pure], by['hybrid'])}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
