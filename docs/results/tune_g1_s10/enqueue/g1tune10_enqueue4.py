"""Enqueue the quarter point (trial-18 factors^0.25, wbc_mu_ratio 1 - 0.25 (1 - 0.80)) with the swing group untuned:
the line from the untuned point toward trial 18, one step closer than the midpoint (trial 18 of this study).

Usage: python THIS.py docs/results/tune_g1_s10 docs/results/tune_g1/best_config.json
(session 9's trial 18 = that file's params).
"""

import json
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
q = {k: (1.0 - 0.25 * (1.0 - v) if k == "wbc_mu_ratio" else v**0.25) for k, v in t18.items()}
study.enqueue_trial({**q, **swing}, user_attrs={"enqueued": "untuned/trial-18 quarter point, swing group untuned"})
print(len(study.trials))
