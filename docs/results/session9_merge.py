"""Merge ``hwbc compare`` result files row by row (no simulation), recording where each row came from.

    python docs/results/session9_merge.py OUT.json NEW:SRC.json[:FROM][:SCENARIO,...] ...

Each argument after OUT.json takes controller ``FROM`` (default ``NEW``) of ``SRC.json``, on the listed
scenarios (default all of that file), and files it as controller ``NEW``; a later argument replaces an
earlier one's scenarios (e.g. the session-7 re-run of ``joint_friction``). Episodes and per-scenario
aggregates are copied unchanged (aggregates are per controller and scenario, so nothing is recomputed);
``meta.sources`` lists each row's file and scenarios. Session 9 used it because the loaded machine had
no time for a 3-controller comparison: the untuned and hybrid rows are older runs of unchanged code
(checked bit for bit on a subset, see README notes).
"""

from __future__ import annotations

import json
import sys


def main(argv: list[str]) -> int:
    out, specs = argv[0], argv[1:]
    merged: dict = {"meta": None, "episodes": [], "aggregates": {}}
    rows: dict[tuple[str, str], tuple[dict, list[dict], str]] = {}
    sources = []
    for spec in specs:
        parts = spec.split(":")
        new, src = parts[0], parts[1]
        frm = parts[2] if len(parts) > 2 and parts[2] else new
        r = json.loads(open(src).read())
        scen = parts[3].split(",") if len(parts) > 3 else list(r["aggregates"])
        if merged["meta"] is None:
            merged["meta"] = {k: v for k, v in r["meta"].items() if k != "controllers"}
        elif r["meta"].get("state") != merged["meta"].get("state"):
            raise SystemExit(f"{src}: state {r['meta'].get('state')} != {merged['meta'].get('state')}")
        for sc in scen:
            eps = [dict(e, controller=new) for e in r["episodes"] if e["scenario"] == sc and e["controller"] == frm]
            if not eps:
                raise SystemExit(f"{src}: no episodes of {frm} on {sc}")
            rows[(sc, new)] = (r["aggregates"][sc][frm], eps, src)
        sources.append({"controller": new, "file": src, "from": frm, "scenarios": scen})
    ctrls = list(dict.fromkeys(c for _, c in rows))
    order = list(dict.fromkeys(sc for sc, _ in rows))
    for sc in order:
        for c in ctrls:
            if (sc, c) in rows:
                agg, eps, _ = rows[(sc, c)]
                merged["aggregates"].setdefault(sc, {})[c] = agg
                merged["episodes"] += eps
    merged["meta"]["controllers"] = ctrls
    merged["meta"]["sources"] = sources
    with open(out, "w") as f:
        json.dump(merged, f, indent=1)
    print(f"{out}: {len(merged['episodes'])} episodes, controllers {ctrls}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
