"""Enqueue two hypotheses into the session-10 G1 study: session 9's trial 18 with the two factors the Go2's
diagnosis blamed at high speed set back (wbc_mu_ratio 1, raibert_gain 1), and the geometric midpoint
between the untuned point and trial 18.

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
a = {**t18, "wbc_mu_ratio": 1.0, "raibert_gain": 1.0}
mid = {k: (0.5 * (1.0 + v) if k == "wbc_mu_ratio" else math.sqrt(v)) for k, v in t18.items()}
study.enqueue_trial(a, user_attrs={"enqueued": "session 9 trial 18 with wbc_mu_ratio 1 and raibert_gain 1"})
study.enqueue_trial(mid, user_attrs={"enqueued": "geometric midpoint of the untuned point and session 9 trial 18"})
print(len(study.trials))
