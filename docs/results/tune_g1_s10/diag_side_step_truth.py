"""Which factor of a study trial makes the true-state side-step fall (``hwbc run g1 --vy 0.3 --duration 10
--seed 1``, truth)? The trial with one parameter at a time set back to untuned (1; ``wbc_mu_ratio`` 1).

    python docs/results/tune_g1_s10/diag_side_step_truth.py TRIAL
"""

import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).parent))
from screen import job

if __name__ == "__main__":
    import optuna

    out = Path(__file__).parent
    desc = json.loads((out / "study.json").read_text())
    st = optuna.load_study(
        study_name=f"g1-classical-{desc['fingerprint']}", storage=f"sqlite:///{(out / 'study.db').resolve()}"
    )
    params = dict(st.trials[int(sys.argv[1])].params)
    jobs = [("as is", params, 0, 0.3, 0, 0, 10.0, 1, "truth")]
    jobs += [(f"{k} = 1", {**params, k: 1.0}, 0, 0.3, 0, 0, 10.0, 1, "truth") for k in params]
    with ProcessPoolExecutor(2) as pool:
        for row in pool.map(job, jobs):
            print(" | ".join(str(round(x, 4)) if isinstance(x, float) else str(x) for x in row), flush=True)
