"""Enqueue a one-at-a-time screen into the session-11 G1 study: each sampled parameter at x1.3 and /1.3
of its untuned value, the others untuned (36 points, hypotheses, not samples).

Why: of the first 12 random samples of the local (x1.4) space, every one fell on a scenario the untuned
walk survives (the side-step and val_push above all); a screen says which parameters the walk is fragile
to and which ones win a scenario alone, so that a combination can be tried.

Usage: python docs/results/tune_g1_s11/enqueue_oat.py docs/results/tune_g1_s11/study [FACTOR]
"""

import json
import sys
from pathlib import Path

import optuna

out = Path(sys.argv[1])
factor = float(sys.argv[2]) if len(sys.argv) > 2 else 1.3
desc = json.loads((out / "study.json").read_text())
name = f"g1-classical-{desc['fingerprint']}"
study = optuna.load_study(study_name=name, storage=f"sqlite:///{(out / 'study.db').resolve()}")
center = study.trials[0].params  # the untuned point of the sampled parameters
space = {p["name"]: p for p in desc["search_space"]}
n = 0
for pname in space:
    for f in (factor, 1.0 / factor):
        point = dict(center)
        point[pname] = min(max(center[pname] * f, space[pname]["low"]), space[pname]["high"])
        if point[pname] == center[pname]:
            continue  # at a range bound (wbc_mu_ratio is fixed in this study)
        study.enqueue_trial(point, user_attrs={"enqueued": f"one at a time: {pname} x{f:.3g}"})
        n += 1
print(name, len(study.trials), "trials; enqueued", n)
