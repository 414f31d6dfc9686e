"""Session 13: the re-shipped Go2 pure-RL policy's row in README's two Go2 three-row tables (no simulation).

    python docs/results/session13_pure_rl_rows.py [--seeds 3|5] [PURE_RL_5SEEDS.json]

PURE_RL_5SEEDS.json (default ``docs/results/compare_go2_estimated_pure_rl_5seeds_session13/results.json``):
``hwbc compare go2 --controllers pure_rl --scenarios all --seeds 5`` with the shipped
``hwbc/policies/go2_pure_rl``. A compare's seed ``i`` is the same episode in a 3- and a 5-seed run, so
``--seeds 3`` keeps its seeds 0-2 and prints them beside the 3-seed classical and hybrid rows (session 9's
merged file, as ``session12_three_rows.py`` does); ``--seeds 5`` (default) puts them in place of the
pure-RL row of session 12's five-seed three-row run, whose classical and hybrid rows ran the same code.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from replace_row import replace_row
from session9_tables import standing, table
from session12_three_rows import merge

from hwbc.compare import aggregate

ROOT = Path(__file__).resolve().parents[2]
PURE = ROOT / "docs/results/compare_go2_estimated_pure_rl_5seeds_session13/results.json"
THREE_SEEDS = ROOT / "docs/results/compare_go2_estimated_session9_merged.json"
FIVE_SEEDS = ROOT / "docs/results/compare_go2_estimated_3rows_5seeds_session12/results.json"


def keep_seeds(results: dict, seeds: list[int]) -> dict:
    """``results`` with only the episodes of ``seeds`` (and their aggregates); refuses a seed it lacks."""
    missing = set(seeds) - set(results["meta"]["seeds"])
    if missing:
        raise SystemExit(f"error: the file has no seed {sorted(missing)}")
    episodes = [e for e in results["episodes"] if e["seed"] in seeds]
    meta = {**results["meta"], "seeds": list(seeds)}
    return {"meta": meta, "episodes": episodes, "aggregates": aggregate(episodes)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("pure", nargs="?", type=Path, default=PURE, help="the 5-seed pure-RL compare's results.json")
    parser.add_argument("--seeds", type=int, choices=(3, 5), default=5)
    args = parser.parse_args()
    pure = json.loads(args.pure.read_text())
    if args.seeds == 3:
        r = merge(json.loads(THREE_SEEDS.read_text()), keep_seeds(pure, [0, 1, 2]))
        ctrls = ["classical_untuned", "classical", "hybrid", "pure_rl"]
    else:
        r = replace_row(json.loads(FIVE_SEEDS.read_text()), pure, "pure_rl")
        ctrls = ["classical", "hybrid", "pure_rl"]
    print(f"state: {r['meta'].get('state')}, seeds {r['meta']['seeds']}\n")
    table(r, ctrls)
    print("\nagainst classical (the tuned default): hybrid / pure_rl; pure_rl against hybrid:")
    for sc, by in r["aggregates"].items():
        vs = [standing(by[c], by["classical"]) for c in ("hybrid", "pure_rl")]
        print(f"- {sc}: {vs[0]} / {vs[1]}; {standing(by['pure_rl'], by['hybrid'])}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
