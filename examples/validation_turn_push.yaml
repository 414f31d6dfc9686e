# Held-out scenarios with pushes during a turn, for re-ranking tuned classical configs (hwbc tune
# --rerank K --rerank-extra-scenarios THIS_FILE). examples/validation_scenarios.yaml pushes the robot
# only while it walks straight or turns slowly (val_push: yaw rate 0.2; val_combined: its one push at 4 s,
# before the turn); the comparison's `combined` scenario pushes it during a turn (vx 0.3, yaw rate 0.5)
# on friction x0.6, where a tuned config fell. These are the same kinds of perturbation at other
# magnitudes, times, directions and commands (turning both ways), so that they are not the comparison's
# scenarios (tests/test_tune.py checks that no test scenario is copied):
#
#   hwbc tune go2 --controller classical --scenario-file examples/validation_scenarios.yaml \
#       --trials 60 --seeds 1 --rerank 4 --rerank-seeds 3 \
#       --rerank-extra-scenarios examples/validation_turn_push.yaml --out out/tune_go2
#
# Fields: hwbc.scenarios.Scenario (schedule rows: [t_start_s, vx, vy, yaw_rate] for a Go2-sized robot;
# pushes: delta_v = impulse / robot mass; direction in the heading frame, 0 = forward, 90 = left).
- name: val_turn_push
  duration_s: 13.0
  schedule: [[0, 0, 0, 0], [1, 0.35, 0, 0], [3, 0.25, 0, 0.6], [7.5, 0.3, 0, -0.45]]
  pushes:
    - {t_s: 4.5, delta_v_mps: 0.6, direction_deg: 45.0, duration_s: 0.1}
    - {t_s: 6.5, delta_v_mps: 0.7, direction_deg: 200.0, duration_s: 0.1}
    - {t_s: 9.5, delta_v_mps: 0.6, direction_deg: -100.0, duration_s: 0.1}
    - {t_s: 11.5, delta_v_mps: 0.7, direction_deg: 160.0, duration_s: 0.1}
  push_time_jitter_s: 0.4
  push_direction_jitter_deg: 20.0
  description: pushes of 0.6 to 0.7 m/s while turning left (yaw rate 0.6) and right (-0.45)
- name: val_combined_turn
  duration_s: 12.0
  schedule: [[0, 0, 0, 0], [1, 0.45, 0, 0], [4, 0.25, 0, -0.5], [8, 0.35, 0, 0.55]]
  pushes:
    - {t_s: 5.5, delta_v_mps: 0.45, direction_deg: 150.0, duration_s: 0.1}
    - {t_s: 10.0, delta_v_mps: 0.55, direction_deg: -120.0, duration_s: 0.1}
  payload_mass_fraction: 0.12
  payload_com_body: [0.0, 0.02, 0.04]
  friction_scale: 0.55
  latency_s: 0.012
  obs_noise: 0.6
  motor_strength: 0.92
  push_time_jitter_s: 0.4
  push_direction_jitter_deg: 20.0
  description: 12 % payload, friction x0.55, 12 ms latency, 0.6 noise, 92 % strength, two pushes while turning
