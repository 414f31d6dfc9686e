"""Enqueue: session 9's trial 18 and the untuned/trial-18 midpoint, each with the swing-leg group
(wbc_kp_swing, kp_swing, kd_swing, swing_height) set back to untuned: the truth walk-forward sway of
trial 18 (lin. 0.114) falls to 0.046 with that group reset (one-at-a-time diagnosis, 12 s, seed 1).

Usage: python THIS.py docs/results/tune_g1_s10 docs/results/tune_g1/best_config.json
(session 9's trial 18 = that file's params).
"""

import json
import math
import sys
from pathlib import Path

import optuna

out = Path(sys.argv[1])
desc = json.loads((out / "study.json").read_text())
study = optuna.load_study(
    study_name=f"g1-classical-{desc['fingerprint']}", storage=f"sqlite:///{(out / 'study.db').resolve()}"
)
t18 = json.loads(Path(sys.argv[2]).read_text())["params"]
swing = {"wbc_kp_swing": 1.0, "kp_swing": 1.0, "kd_swing": 1.0, "swing_height": 1.0}
mid = {k: (0.5 * (1.0 + v) if k == "wbc_mu_ratio" else math.sqrt(v)) for k, v in t18.items()}
study.enqueue_trial({**t18, **swing}, user_attrs={"enqueued": "session 9 trial 18, swing group untuned"})
study.enqueue_trial({**mid, **swing}, user_attrs={"enqueued": "untuned/trial-18 midpoint, swing group untuned"})
print(len(study.trials))
