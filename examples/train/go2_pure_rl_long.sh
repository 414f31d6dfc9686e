#!/usr/bin/env bash
# The Go2 pure-RL long run: examples/train/long_run.sh with its defaults (ROBOT=go2, MODE=pure_rl).
#   nohup nice -n 19 examples/train/go2_pure_rl_long.sh runs/go2_pure_rl_s8 >> runs/go2_pure_rl_s8.log 2>&1 &
exec "$(dirname "$0")/long_run.sh" "$@"
