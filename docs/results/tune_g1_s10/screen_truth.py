"""Screen study trials on the two true-state issue-15 cases trial 23 split on: vy 0.3 and vx 0.8 (10 s, seed 1)."""

import json
import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, "docs/results/tune_g1_s10")
from screen import job

if __name__ == "__main__":
    import optuna

    out = Path("docs/results/tune_g1_s10")
    desc = json.loads((out / "study.json").read_text())
    st = optuna.load_study(
        study_name=f"g1-classical-{desc['fingerprint']}", storage=f"sqlite:///{(out / 'study.db').resolve()}"
    )
    jobs = []
    for n in sys.argv[1:]:
        params = dict(st.trials[int(n)].params)
        jobs += [
            (f"t{n} vy03 truth s1", params, 0, 0.3, 0, 0, 10.0, 1, "truth"),
            (f"t{n} vx08 truth s1", params, 0.8, 0, 0, 0, 10.0, 1, "truth"),
        ]
    with ProcessPoolExecutor(2) as pool:
        for row in pool.map(job, jobs):
            print(" | ".join(str(round(x, 4)) if isinstance(x, float) else str(x) for x in row), flush=True)
