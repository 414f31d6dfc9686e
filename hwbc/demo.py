"""``make demo``: the classical controller against the shipped hybrid policy on Go2, side by side.

Runs the comparison on a short set of scenarios (one seed), prints the table and writes the plots
under ``out/demo/``. Without a shipped hybrid policy it compares the classical controller alone.
"""

from __future__ import annotations

from pathlib import Path

from hwbc.compare import compare
from hwbc.runner import default_policy

SCENARIOS = ["nominal", "push", "payload", "low_friction", "latency", "sensor_noise"]


def demo(out_dir: str | Path = "out/demo", seeds: int = 1, workers: int | None = 2) -> int:
    out = Path(out_dir)
    controllers = ["classical"]
    if default_policy("go2", "hybrid").is_file():
        controllers.append("hybrid")
    else:
        print(f"no shipped hybrid policy at {default_policy('go2', 'hybrid')}: comparing the classical controller only")
    print(f"Go2: {', '.join(controllers)} on {', '.join(SCENARIOS)} ({seeds} seed(s)); results in {out}/")
    results = compare("go2", controllers, SCENARIOS, seeds=seeds, out_dir=out, workers=workers, overwrite=True)
    print((out / "results.md").read_text())
    for f in results["files"]:
        print(f"wrote {f}")
    return 0
