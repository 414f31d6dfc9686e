"""One compare row re-measured: put it in place of the same row of an earlier run (no simulation).

    python docs/results/replace_row.py BASE.json NEW.json ROW OUT.json

BASE.json and NEW.json are ``hwbc compare`` results of the same robot, scenarios, seeds and state;
NEW.json holds ROW (e.g. ``classical``, re-run after its controller changed). OUT.json (refused if it
exists) is BASE with ROW's episodes and aggregates taken from NEW; its ``meta.replaced`` says which row
came from which file. Then e.g. ``python docs/results/session12_three_rows.py --one OUT.json``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def replace_row(base: dict, new: dict, row: str) -> dict:
    """``base`` with ``row`` from ``new``; refuses files of another robot, seeds, state or scenarios."""
    for key in ("robot", "seeds", "state", "sensors", "dt", "scenarios"):  # scenarios: their definitions
        if base["meta"].get(key) != new["meta"].get(key):
            raise SystemExit(f"error: the files differ in {key}")
    if set(base["aggregates"]) != set(new["aggregates"]):
        raise SystemExit("error: the files have different scenarios")
    if row not in new["meta"]["controllers"]:
        raise SystemExit(f"error: NEW has no row {row!r} (it has {new['meta']['controllers']})")
    controllers = list(base["meta"]["controllers"])
    if row not in controllers:
        controllers.append(row)
    meta = {**base["meta"], "controllers": controllers}
    episodes = [e for e in base["episodes"] if e["controller"] != row]
    episodes += [e for e in new["episodes"] if e["controller"] == row]
    aggregates = {sc: {**by, row: new["aggregates"][sc][row]} for sc, by in base["aggregates"].items()}
    return {"meta": meta, "episodes": episodes, "aggregates": aggregates}


def main() -> int:
    if len(sys.argv) != 5:
        raise SystemExit("usage: replace_row.py BASE.json NEW.json ROW OUT.json")
    base_path, new_path, row, out = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3], Path(sys.argv[4])
    if out.exists():
        raise SystemExit(f"error: {out} exists (not overwritten)")
    try:
        base, new = (json.loads(f.read_text()) for f in (base_path, new_path))
    except (OSError, ValueError) as e:
        raise SystemExit(f"error: {e}") from None
    merged = replace_row(base, new, row)
    merged["meta"]["replaced"] = {"base_file": str(base_path), "row": row, "row_file": str(new_path)}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(merged, indent=1) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
