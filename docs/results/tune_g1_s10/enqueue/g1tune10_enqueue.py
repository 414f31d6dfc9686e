"""Enqueue session 9's trial 18 (wbc/tuned/g1.json as shipped at 66062c8) into the session-10 G1 study.

Usage: python THIS.py docs/results/tune_g1_s10 docs/results/tune_g1/best_config.json
(session 9's trial 18 = that file's params).
"""

import json
import sys
from pathlib import Path

import optuna

out = Path(sys.argv[1])
desc = json.loads((out / "study.json").read_text())
name = f"g1-classical-{desc['fingerprint']}"
study = optuna.load_study(study_name=name, storage=f"sqlite:///{(out / 'study.db').resolve()}")
params = json.loads(Path(sys.argv[2]).read_text())["params"]
study.enqueue_trial(params, user_attrs={"enqueued": "session 9 trial 18 (wbc/tuned/g1.json)"})
print(name, len(study.trials), "trials; enqueued", params)
