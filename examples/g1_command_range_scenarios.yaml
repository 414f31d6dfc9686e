# The G1 commands the classical walk is claimed for but examples/g1_validation_scenarios.yaml does not
# reach (its commands stop at 0.4 m/s forward and 0.1 m/s sideways): the issue-15 fast walk (0.8 m/s) and
# side-step (0.3 m/s) and the acceptance's straight walk (benchmarks/acceptance.py, "walk forward", 20 s).
# A separate file so that the residual's checkpoint choice (which reads g1_validation_scenarios.yaml)
# keeps its meaning; the classical search runs both (issue 21, session 10):
#
#   hwbc tune g1 --controller classical --scenario-file examples/g1_validation_scenarios.yaml \
#       --scenario-file examples/g1_command_range_scenarios.yaml --trials 20 --seeds 1 --workers 2
#
# All three command only (no perturbation), so the search holds each within its nominal bound (10 % of
# the untuned config's linear and yaw-rate RMSE, a fall where the untuned walks is outside it): a sample
# that sways more, or falls at 0.8 m/s, ranks below every sample that does not.
# Schedule rows: [t_start_s, vx, vy, yaw_rate] for a Go2-sized robot, scaled by the G1's scenario_scaling
# (x0.8, hwbc/scenarios.py): 1.0 -> 0.8 m/s, 0.375 -> 0.3 m/s. Commanded from t = 0 as `hwbc run` does
# (the controller rate-limits it). The fast walk and the side-step read the estimated state (the tuner's,
# as `hwbc compare`; the 0.8 m/s walk fell there, not on the true state, with session 9's tuned config);
# the walk forward reads the true state (`state: truth`), as the acceptance run does: session 9's tuned
# config doubled its linear RMSE there (a lateral sway) but not on the estimated state (seed 0: 0.060
# against the untuned 0.068), so an estimated-state copy would not have seen it.
- name: val_fast_walk
  duration_s: 12.0
  schedule: [[0, 1.0, 0, 0]]
  description: 0.8 m/s forward from the start (issue 15's fast walk, 2 s longer)
- name: val_side_step
  duration_s: 10.0
  schedule: [[0, 0, 0.375, 0]]
  description: 0.3 m/s to the left from the start (issue 15's side-step)
- name: val_walk_forward
  duration_s: 20.0
  schedule: [[0, 0.375, 0, 0]]
  state: truth
  description: 0.3 m/s forward for 20 s on the true state (benchmarks/acceptance.py's walk forward)
