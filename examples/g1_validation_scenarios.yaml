# Held-out scenarios for the G1 (choosing a checkpoint, tuning the classical controller with `hwbc tune`):
# the kinds of perturbation of the comparison's scenarios (hwbc/scenarios.py), at other magnitudes and
# with other commands, so that what is chosen here is not chosen on the scenarios it is reported on.
# Magnitudes within what the G1's classical walk and its residual's training cover (robots/profiles.py:
# |vy| <= 0.1 m/s, |yaw rate| <= 0.5 rad/s, pushes up to 0.5 m/s, friction >= 0.5): the comparison's
# 0.9-1.2 m/s pushes topple it, and a validation set where everything falls ranks nothing.
#
#   hwbc tune g1 --controller classical --scenario-file examples/g1_validation_scenarios.yaml --trials 20
#
# Fields: hwbc.scenarios.Scenario. Schedule rows: [t_start_s, vx, vy, yaw_rate] for a Go2-sized robot,
# scaled by the G1's scenario_scaling (x0.8); pushes: delta_v = impulse / robot mass.
- name: val_nominal
  duration_s: 14.0
  schedule: [[0, 0, 0, 0], [1, 0.3, 0, 0], [4, 0.5, 0, 0], [7, 0, -0.12, 0], [10, 0.2, 0, -0.4], [12, 0, 0, 0.5]]
  description: other forward, lateral and turning commands
- name: val_push
  duration_s: 12.0
  schedule: [[0, 0, 0, 0], [1, 0.3, 0, 0.2]]
  pushes:
    - {t_s: 3.0, delta_v_mps: 0.2, direction_deg: -90.0, duration_s: 0.1}
    - {t_s: 5.5, delta_v_mps: 0.3, direction_deg: 0.0, duration_s: 0.1}
    - {t_s: 8.0, delta_v_mps: 0.4, direction_deg: 90.0, duration_s: 0.1}
    - {t_s: 10.5, delta_v_mps: 0.4, direction_deg: 180.0, duration_s: 0.1}
  push_time_jitter_s: 0.3
  push_direction_jitter_deg: 15.0
  description: pushes of 0.2 to 0.4 m/s while walking and turning
- name: val_payload
  duration_s: 10.0
  schedule: [[0, 0, 0, 0], [1, 0.3, 0, 0.3]]
  payload_mass_fraction: 0.1
  payload_com_body: [-0.03, 0.0, 0.05]
  description: 10 % payload, slightly backward, walking and turning
- name: val_low_friction
  duration_s: 10.0
  schedule: [[0, 0, 0, 0], [1, 0.3, 0, 0.2]]
  friction_scale: 0.5
  description: friction x0.5 while walking and turning
- name: val_latency
  duration_s: 10.0
  schedule: [[0, 0, 0, 0], [1, 0.4, 0, 0]]
  latency_s: 0.012
  description: 12 ms actuator delay, walking at 0.32 m/s
- name: val_sensor_noise
  duration_s: 10.0
  schedule: [[0, 0, 0, 0], [1, 0.4, 0, -0.2]]
  obs_noise: 0.8
  description: 0.8 x unitree_rl_gym sensor noise, walking and turning
- name: val_combined
  duration_s: 10.0
  schedule: [[0, 0, 0, 0], [1, 0.4, 0, 0], [5, 0.2, 0.08, 0.3]]
  pushes:
    - {t_s: 4.0, delta_v_mps: 0.25, direction_deg: -90.0, duration_s: 0.1}
  payload_mass_fraction: 0.05
  friction_scale: 0.7
  latency_s: 0.008
  obs_noise: 0.5
  motor_strength: 0.95
  push_time_jitter_s: 0.3
  push_direction_jitter_deg: 15.0
  description: 5 % payload, friction x0.7, 8 ms latency, 0.5 noise, 95 % strength, one push
