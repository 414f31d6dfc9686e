# The Go2 commands the classical controller is claimed for but examples/validation_scenarios.yaml does
# not reach (its commands stop at 0.6 m/s forward, 0.2 m/s sideways, 0.6 rad/s): the trot to 2.5 m/s
# (issue 16, README "Gaits"), fast turns and fast side-steps. A separate file so that the residual's
# checkpoint choice (which reads validation_scenarios.yaml) keeps its meaning; the classical search runs
# both (issue 21, session 10; the session-9 search without it tuned a config that falls at 2.5 m/s):
#
#   hwbc tune go2 --controller classical --scenario-file examples/validation_scenarios.yaml \
#       --scenario-file examples/go2_command_range_scenarios.yaml --trials 60 --seeds 1 \
#       --rerank 3 --rerank-seeds 3 --rerank-extra-scenarios examples/validation_turn_push.yaml
#
# Command only (no perturbation): the search holds each within its nominal bound (10 % of the untuned
# config's linear and yaw-rate RMSE; a fall where the untuned runs is outside it), so a sample that
# tracks worse at speed ranks below every sample that does not.
# Schedule rows: [t_start_s, vx, vy, yaw_rate]; commanded from t = 0 where `hwbc run` would (the
# controller rate-limits the command).
- name: val_top_speed
  duration_s: 10.0
  schedule: [[0, 2.5, 0, 0]]
  description: the trot's top speed, 2.5 m/s, commanded from the start
- name: val_fast_mixed
  duration_s: 14.0
  schedule: [[0, 0, 0, 0], [1, 1.5, 0, 0], [4, 1.2, 0, 0.8], [7, 0, 0.5, 0], [9.5, 2.0, 0, -0.5], [12, 0, 0, 1.0]]
  description: fast forward, a fast turn while trotting, a fast side-step, 2 m/s turning, a fast turn in place
