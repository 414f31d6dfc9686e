"""The session-12 re-check of the tuned G1 default (rule.md): ``hwbc.tune.score_against_reference`` of
``classical_tuned`` against ``classical_untuned`` on a ``hwbc compare`` run of the study's validation files.

    python docs/results/tune_g1_s12_check/check.py docs/results/tune_g1_s12_check/results.json
"""

from __future__ import annotations

import json
import sys

from hwbc.scenarios import load_scenarios
from hwbc.tune import is_nominal, score_against_reference

FILES = (
    "examples/g1_validation_scenarios.yaml",
    "examples/g1_command_range_scenarios.yaml",
    "examples/g1_command_range_truth.yaml",
)


def _row(a: dict) -> str:
    return f"{a['survival_rate']:.2f} {a['lin_vel_rmse']['mean']:.3f} {a['yaw_rate_rmse']['mean']:.3f}"


def main() -> int:
    if len(sys.argv) != 2:
        raise SystemExit("usage: check.py RESULTS.json")
    agg = json.load(open(sys.argv[1]))["aggregates"]
    scs = {}
    for f in FILES:
        scs.update(load_scenarios(f))
    nominal = [k for k, s in scs.items() if is_nominal(s)]
    cand = {sc: by["classical_tuned"] for sc, by in agg.items()}
    ref = {sc: by["classical_untuned"] for sc, by in agg.items()}
    s = score_against_reference(cand, ref, nominal)
    print("nominal scenarios:", nominal)
    print({k: v for k, v in s.items() if k != "scenarios"})
    for sc in agg:
        print(f"{sc:22s} tuned {_row(agg[sc]['classical_tuned'])} | untuned {_row(agg[sc]['classical_untuned'])}")
    eligible = not s["losses"] and s["nominal_ok"] and s["tracking_sum"] <= s["reference_tracking_sum"] + 1e-12
    print("ELIGIBLE" if eligible else "NOT ELIGIBLE")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
