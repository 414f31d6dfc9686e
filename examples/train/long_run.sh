#!/usr/bin/env bash
# Long, resumable training (`hwbc train`) in chunks of ITERS PPO iterations: any robot and mode.
#
# Usage (from the repository root; docs/results/go2_pure_rl_training.md):
#   nohup nice -n 19 examples/train/long_run.sh runs/NAME >> runs/NAME.log 2>&1 &
#   ROBOT=g1 MODE=hybrid NUM_ENVS=16 ENV_CFG=examples/train/g1_hybrid_retrain.json TRAIN_CFG= \
#     RESUME=hwbc/policies/g1_hybrid/policy.onnx nohup nice -n 19 examples/train/long_run.sh runs/g1_retrain ...
# (examples/train/go2_pure_rl_long.sh is this script with the Go2 pure-RL defaults.)
#
# Each chunk is one `hwbc train ROBOT --mode MODE` into RUN_ROOT/cNNN, resuming from the newest
# checkpoint under RUN_ROOT (a finished chunk's, or one still in a chunk's staging folder
# RUN_ROOT/.cNNN.partial-*: `hwbc train` writes there and renames it to cNNN when the chunk ends), or, for
# the first chunk of a new run, from RESUME if set (a model_<it>.pt or an exported policy.onnx). Why
# chunks: a run that ends by an exception deletes its staging folder, checkpoints included; a chunk
# loses at most its own iterations, and a run stopped by a kill or the end of a session restarts from
# its newest checkpoint when this script is started again. rsl_rl numbers the checkpoints by the global
# iteration (model_<it>.pt continues across resumes). Chunk i seeds its environments with SEED0 + i (a
# resumed chunk must not replay the previous chunk's episodes).
set -u
ROOT=${1:-runs/go2_pure_rl_s8}
CHUNKS=${2:-1000}        # chunks to run at most
ITERS=${3:-100}          # PPO iterations per chunk (checkpoints every 50, ppo config's save_interval)
NUM_ENVS=${NUM_ENVS:-64}
WORKERS=${WORKERS:-2}
SEED0=${SEED0:-0}
ROBOT=${ROBOT:-go2}
MODE=${MODE:-pure_rl}
RESUME=${RESUME:-}       # the first chunk's starting point when RUN_ROOT has no checkpoint yet
ENV_CFG=${ENV_CFG:-examples/train/go2_pure_rl_stage1.json}
TRAIN_CFG=${TRAIN_CFG-examples/train/go2_pure_rl_ppo.json}   # set to "" for the robot's defaults (TrainCfg)
# The checkout's virtual environment if it has one, else the python on PATH (a worktree: PY=<main>/.venv/bin/python).
PY=${PY:-$([ -x .venv/bin/python ] && echo .venv/bin/python || echo python)}
train_cfg=()
[ -n "$TRAIN_CFG" ] && train_cfg=(--train-cfg "$TRAIN_CFG")
read -r -a extra <<< "${EXTRA_ARGS:-}"   # more `hwbc train` options, e.g. EXTRA_ARGS="--base classical"
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 MUJOCO_GL=${MUJOCO_GL:-egl} PYTHONUNBUFFERED=1
export PYTHONPATH=${PYTHONPATH:-$PWD}
mkdir -p "$ROOT"
failures=0

newest_checkpoint() {
  # The model_<it>.pt with the highest iteration under ROOT's chunks and staging folders.
  find "$ROOT" -maxdepth 2 -name 'model_*.pt' -path "$ROOT/*c[0-9]*" 2>/dev/null \
    | awk -F'model_' '{ it = $NF; sub(/\.pt$/, "", it); print it "\t" $0 }' | sort -n | tail -1 | cut -f2
}

for ((i = 0; i < CHUNKS; i++)); do
  out=$(printf '%s/c%03d' "$ROOT" "$i")
  [ -d "$out" ] && continue  # finished chunk
  ckpt=$(newest_checkpoint)
  resume=()
  [ -z "$ckpt" ] && ckpt=$RESUME
  [ -n "$ckpt" ] && resume=(--resume "$ckpt")
  echo "=== $(date -u +%FT%TZ) chunk $i -> $out, resume: ${ckpt:-none}"
  "$PY" -m hwbc.cli train "$ROBOT" --mode "$MODE" --iterations "$ITERS" --num-envs "$NUM_ENVS" --workers "$WORKERS" \
    --seed $((SEED0 + i)) --env-cfg "$ENV_CFG" "${train_cfg[@]}" --out "$out" "${resume[@]}" "${extra[@]}"
  rc=$?
  echo "=== $(date -u +%FT%TZ) chunk $i exit $rc"
  if [ $rc -ne 0 ] && [ ! -d "$out" ]; then
    failures=$((failures + 1))
    [ $failures -ge 5 ] && { echo "5 failures in a row; stopping"; exit 1; }
    echo "chunk $i failed; retrying it in 60 s"; sleep 60; i=$((i - 1))
  else
    failures=0
  fi
done
