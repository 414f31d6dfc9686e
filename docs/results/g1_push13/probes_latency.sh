#!/bin/bash
# Diagnostic probes of the latency fall (compare `latency` scenario, seed 2 and 0, estimated state): the
# actuator delay's margin and which loop (joint PD, base position task, velocity filter) sets it.
# Not a tuning: one seed pair, to find the mechanism. Output: one JSON line per probe.
cd "$(dirname "$0")/../../.."
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 PYTHONPATH=$PWD
PY="nice -n 5 /work/main/.venv/bin/python docs/results/g1_push13/diagnose.py"
OUT=${OUT:-/tmp/g1push13/probes}
mkdir -p "$OUT"
probe() {  # name seed args...
  local name=$1 seed=$2; shift 2
  echo "$name seed $seed: $($PY latency "$seed" --out "$OUT" --tag "_$name" "$@" 2>&1 | tail -1 | cut -c1-60)"
}
for seed in 2 0; do
  probe lat10 $seed --set latency_s=0.01
  probe lat15 $seed --set latency_s=0.015
  probe kd_x2 $seed --profile kd_stance=4.0 --profile kd_swing=2.0
  probe kp_half $seed --profile kp_stance=15.0 --profile kp_swing=15.0
  probe wbase10 $seed --profile wbc.w_base=10.0
done
