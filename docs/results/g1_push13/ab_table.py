"""Markdown table of ab_validation.sh outputs: per scenario and variant, each seed's outcome (fall time or
"ok") and the mean lin-vel RMSE of the seeds that recorded it.

    PYTHONPATH=$PWD /work/main/.venv/bin/python docs/results/g1_push13/ab_table.py /tmp/g1push13/ab_*.txt
"""

from __future__ import annotations

import re
import sys
from collections import defaultdict

LINE = re.compile(r"^(\S+) seed (\d+) (\S+): \{\"fell\": (true|false), \"fall_time_s\": ([0-9.]+|null)(.*)$")
RMSE = re.compile(r"\"lin_vel_rmse\": ([0-9.]+)")


def main() -> None:
    rows: dict[tuple[str, str], dict[int, tuple[str, float | None]]] = defaultdict(dict)
    for path in sys.argv[1:]:
        tag = "+20ms" if "lat20" in path else ""
        for line in open(path):
            m = LINE.match(line.strip())
            if not m:
                continue
            sc, seed, var, fell, t_fall, rest = m.groups()
            r = RMSE.search(rest)
            outcome = f"fell {float(t_fall):.2f}" if fell == "true" else "ok"
            rows[(sc + tag, var)][int(seed)] = (outcome, float(r.group(1)) if r else None)
    print("| scenario | variant | seed 0 | seed 1 | seed 2 | survived | lin-vel RMSE mean |")
    print("|---|---|---|---|---|---|---|")
    for (sc, var), seeds in rows.items():
        cells = [seeds.get(s, ("-", None))[0] for s in (0, 1, 2)]
        ok = sum(c == "ok" for c in cells)
        rmse = [v for _, v in seeds.values() if v is not None]
        mean = f"{sum(rmse) / len(rmse):.3f} ({len(rmse)})" if rmse else "-"
        print(f"| {sc} | {var} | {' | '.join(cells)} | {ok}/{len(seeds)} | {mean} |")


if __name__ == "__main__":
    main()
