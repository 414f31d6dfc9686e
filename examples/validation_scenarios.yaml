# Held-out scenarios for choosing a policy checkpoint: the same kinds of perturbation as the
# comparison's scenarios (hwbc/scenarios.py) at other magnitudes, with other commands, so that a
# checkpoint is not picked on the scenarios it is then reported on.
#
#   hwbc compare go2 --controllers classical,hybrid --policy runs/RUN/model_N.pt \
#       --scenario-file examples/validation_scenarios.yaml --seeds 1 --out out/validation
#
# Fields: hwbc.scenarios.Scenario (schedule rows: [t_start_s, vx, vy, yaw_rate] for a Go2-sized robot;
# pushes: delta_v = impulse / robot mass).
- name: val_nominal
  duration_s: 15.0
  schedule: [[0, 0, 0, 0], [1, 0.3, 0, 0], [4, 0.6, 0, 0], [7, 0, -0.2, 0], [10, 0.2, 0, -0.4], [13, 0, 0, 0.6]]
  description: other forward, lateral and turning commands
- name: val_push
  duration_s: 14.0
  schedule: [[0, 0, 0, 0], [1, 0.3, 0, 0.2]]
  pushes:
    - {t_s: 3.0, delta_v_mps: 0.4, direction_deg: -90.0, duration_s: 0.1}
    - {t_s: 5.5, delta_v_mps: 0.7, direction_deg: 0.0, duration_s: 0.1}
    - {t_s: 8.0, delta_v_mps: 1.0, direction_deg: 90.0, duration_s: 0.1}
    - {t_s: 10.5, delta_v_mps: 1.0, direction_deg: 180.0, duration_s: 0.1}
  push_time_jitter_s: 0.3
  push_direction_jitter_deg: 15.0
  description: pushes of 0.4 to 1.0 m/s while walking and turning
- name: val_payload
  duration_s: 10.0
  schedule: [[0, 0, 0, 0], [1, 0.3, 0, 0.3]]
  payload_mass_fraction: 0.15
  payload_com_body: [-0.03, 0.0, 0.05]
  description: 15 % payload, slightly backward, walking and turning
- name: val_low_friction
  duration_s: 10.0
  schedule: [[0, 0, 0, 0], [1, 0.3, 0, 0.2]]
  friction_scale: 0.37
  description: friction x0.37 while walking and turning
- name: val_latency
  duration_s: 10.0
  schedule: [[0, 0, 0, 0], [1, 0.5, 0, 0]]
  latency_s: 0.015
  description: 15 ms actuator delay, walking at 0.5 m/s
- name: val_sensor_noise
  duration_s: 10.0
  schedule: [[0, 0, 0, 0], [1, 0.5, 0, -0.2]]
  obs_noise: 0.8
  description: 0.8 x unitree_rl_gym sensor noise, walking and turning
- name: val_combined
  duration_s: 10.0
  schedule: [[0, 0, 0, 0], [1, 0.4, 0, 0], [5, 0.2, 0.1, 0.3]]
  pushes:
    - {t_s: 4.0, delta_v_mps: 0.4, direction_deg: -90.0, duration_s: 0.1}
  payload_mass_fraction: 0.05
  friction_scale: 0.7
  latency_s: 0.015
  obs_noise: 0.7
  motor_strength: 0.95
  push_time_jitter_s: 0.3
  push_direction_jitter_deg: 15.0
  description: 5 % payload, friction x0.7, 15 ms latency, 0.7 noise, 95 % strength, one push
