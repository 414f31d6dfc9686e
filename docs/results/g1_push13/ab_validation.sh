#!/bin/bash
# A/B on the G1 validation scenarios val_push and val_latency (examples/g1_validation_scenarios.yaml), seeds
# 0-2, estimated state, realistic sensors (as `hwbc compare`). A: the G1 profile as it is; each variant:
# one profile value changed (diagnose.py --profile). One JSON line per episode (fell, fall time, counters).
#   docs/results/g1_push13/ab_validation.sh                      # A, jl0.1 (joint limits, h 0.1 s), wbase10
#   SCENARIOS="val_nominal val_combined" docs/results/g1_push13/ab_validation.sh     # other scenarios
#   SCENARIOS=val_nominal SET=latency_s=0.02 TAG=_lat20 docs/results/g1_push13/ab_validation.sh  # + 20 ms
cd "$(dirname "$0")/../../.."
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 PYTHONPATH=$PWD
PY="nice -n 5 /work/main/.venv/bin/python docs/results/g1_push13/diagnose.py"
OUT=${OUT:-/tmp/g1push13/ab}
mkdir -p "$OUT"
VARIANTS=${VARIANTS:-"A jl0.1:wbc.joint_limit_horizon_s=0.1 wbase10:wbc.w_base=10.0"}
SET=${SET:+--set $SET}
for sc in ${SCENARIOS:-val_push val_latency}; do
  for seed in 0 1 2; do
    for var in $VARIANTS; do
      name=${var%%:*}
      args=()
      [[ $var == *:* ]] && args=(--profile "${var#*:}")
      res=$($PY $sc $seed --scenario-file examples/g1_validation_scenarios.yaml --out "$OUT" --tag "_$name${TAG:-}" $SET "${args[@]}" 2>&1 | tail -1)
      echo "$sc seed $seed $name: ${res:0:400}"
    done
  done
done
