# Unitree unitree_rl_gym pretrained G1 walking policy (pure RL), run on our 29-DoF G1.
#
# Source: github.com/unitreerobotics/unitree_rl_gym @ 276801e4 (BSD-3-Clause, copyright Unitree Robotics),
# files deploy/pre_train/g1/motion.pt and deploy/deploy_mujoco/configs/g1.yaml. The values below are that
# deploy config's; the observation layout is its deploy_mujoco.py's.
#
# The policy file is not shipped: pass its path (compare(..., external_policy_path=...), CLI --policy /
# --external-policy). This default resolves next to this YAML (hwbc/policies/g1_motion.pt), else in
# $HWBC_UNITREE_RL_GYM, else in shared/anchors/unitree_rl_gym beside the checkout.
name: unitree_g1_walk
policy_path: g1_motion.pt
recurrent: true            # LSTM, hidden state cleared at reset (reset_memory)
control_dt: 0.02           # 50 Hz: simulation_dt 0.002 x control_decimation 10
gait_period_s: 0.8         # phase = (t mod 0.8) / 0.8

action:
  # Policy output order (= Unitree's 12-DoF model order); matched to our joints by name.
  joints: [left_hip_pitch_joint, left_hip_roll_joint, left_hip_yaw_joint,
           left_knee_joint, left_ankle_pitch_joint, left_ankle_roll_joint,
           right_hip_pitch_joint, right_hip_roll_joint, right_hip_yaw_joint,
           right_knee_joint, right_ankle_pitch_joint, right_ankle_roll_joint]
  scale: 0.25              # q_target = default_angles + 0.25 * action
  default_angles: [-0.1, 0.0, 0.0, 0.3, -0.2, 0.0,
                   -0.1, 0.0, 0.0, 0.3, -0.2, 0.0]
  kp: [100, 100, 100, 150, 40, 40, 100, 100, 100, 150, 40, 40]
  kd: [2, 2, 2, 4, 2, 2, 2, 2, 2, 4, 2, 2]

held:
  # The policy was trained with the waist and arms welded at zero (Unitree's 12-DoF model lumps the upper
  # body into the pelvis). Hold them at zero. Arms: Unitree's real-robot 29-DoF gains. Waist: 1000 / 10,
  # not Unitree's 300 / 3: with 300 the torso yaws and rolls under the gait and the robot walks a curve
  # (-0.13 rad/s yaw drift at vx = 0.5, vx overshoots to 0.66 m/s); at 1000 / 10 it tracks vx = 0.51 m/s
  # with -0.003 rad/s drift (10 s runs on our G1).
  pose: zero
  kp:
    - {pattern: "waist_.*", value: 1000}
    - {pattern: ".*_shoulder_(pitch|roll)_joint", value: 100}
    - {pattern: ".*_(shoulder_yaw|elbow)_joint", value: 50}
    - {pattern: ".*_wrist_.*", value: 20}
  kd:
    - {pattern: "waist_.*", value: 10}
    - {pattern: ".*_(shoulder_.*|elbow)_joint", value: 2}
    - {pattern: ".*_wrist_.*", value: 1}

observation:               # 47 values, in this order
  - {term: base_ang_vel, scale: 0.25}
  - {term: projected_gravity}
  - {term: command, scale: [2.0, 2.0, 0.25]}
  - {term: joint_pos_rel, scale: 1.0}
  - {term: joint_vel, scale: 0.05}
  - {term: last_action}
  - {term: gait_phase_sin_cos}
