# The G1's fast walk and side-step of examples/g1_command_range_scenarios.yaml on the true state (the
# acceptance's and `hwbc run --state truth`'s state). Why a second copy: session 10's G1 search ran them on
# the estimated state only, and its nearest trials side-stepped there but fell at 2.1-2.7 s on the true state
# (docs/results/tune_g1_s10/README.md). A separate file so that the session-10 study stays what it was:
#
#   hwbc tune g1 --controller classical --scenario-file examples/g1_validation_scenarios.yaml \
#       --scenario-file examples/g1_command_range_scenarios.yaml \
#       --scenario-file examples/g1_command_range_truth.yaml --fix wbc_mu_ratio=1 --local 1.4 ...
#
# Command only, so both are held to the nominal bound. Schedule rows as in the other file (Go2-sized, x0.8).
- name: val_fast_walk_truth
  duration_s: 12.0
  schedule: [[0, 1.0, 0, 0]]
  state: truth
  description: 0.8 m/s forward from the start on the true state
- name: val_side_step_truth
  duration_s: 10.0
  schedule: [[0, 0, 0.375, 0]]
  state: truth
  description: 0.3 m/s to the left from the start on the true state
