"""Enqueue combinations of the one-at-a-time screen's single changes that stayed within the nominal bound
with no survival loss (trials 17, 19, 22, 34 of the session-11 G1 study): hypotheses, not samples.

Usage: python docs/results/tune_g1_s11/enqueue_combo.py docs/results/tune_g1_s11/study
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
center = study.trials[0].params
f = 1.3
combos = {
    "screen combo A: mpc_w_angular_velocity /1.3, mpc_w_position /1.3": {
        "mpc_w_angular_velocity": 1 / f,
        "mpc_w_position": 1 / f,
    },
    "screen combo B: A + mpc_alpha x1.3": {"mpc_w_angular_velocity": 1 / f, "mpc_w_position": 1 / f, "mpc_alpha": f},
    "screen combo C: B + wbc_w_posture x1.3": {
        "mpc_w_angular_velocity": 1 / f,
        "mpc_w_position": 1 / f,
        "mpc_alpha": f,
        "wbc_w_posture": f,
    },
}
for label, change in combos.items():
    study.enqueue_trial({**center, **change}, user_attrs={"enqueued": label})
print(len(study.trials), "trials; enqueued", len(combos))
