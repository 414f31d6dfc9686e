"""Classical locomotion planning: gaits, footholds, swing trajectories and the convex SRB MPC.

One MPC step (every ``config.dt``; shapes, units and frames are in each module)::

    sched = GaitScheduler(get_gait("trot", n_feet))
    config = MPCConfig.for_robot(robot)
    mpc = ConvexMPC(SRBModel.from_robot(robot), config, len(robot.contact_names))

    x0 = srb_state(robot.model, data, q, v)                                    # (13,)
    x_ref = reference_trajectory(x0, v_cmd_body_xy, yaw_rate, height, config.horizon, config.dt)
    plan = sched.contact_plan(t, config.dt, config.horizon)[:, robot.contact_foot_index]  # (N, nc)
    p_foothold = raibert_footholds(p_hip_world, x0[3:6], x0[9:12], v_cmd_world, yaw_rate,
                                   sched.stance_duration, sched.time_to_touchdown(t), z_foothold)
    p_next = footholds_to_contacts(p_foothold, yaw, robot.contact_foot_index, contact_offsets_foot(robot))
    sol = mpc.solve(x0, x_ref, plan, lever_arm_positions(p_contact_now, p_next, plan))
    sol.f_world_now  # (nc, 3) world-frame contact forces for the WBC; sol.success says if they are new

Swing feet (every control tick): ``SwingTrajectory(p_liftoff, p_foothold, sched.swing_duration)`` at
lift-off, then ``retarget(t_swing, p_foothold)`` and ``evaluate(t_swing)`` with
``t_swing = sched.time_since_liftoff(t)``.
"""

# Importing qp first loads proxsuite's portable build before anything else can (qp/proxsuite_build.py).
import qp  # noqa: F401  (isort: keep first)
from mpc.convex_mpc import (
    BIPED_STATE_WEIGHTS,
    FRICTION_PYRAMIDS,
    MIT_STATE_WEIGHTS,
    MPCQP,
    STATE_DIM,
    ConvexMPC,
    MPCConfig,
    MPCSolution,
    SRBModel,
    StateIndex,
    base_twist_com_velocity,
    build_mpc_qp,
    continuous_dynamics,
    discretize,
    friction_pyramid_faces,
    reference_trajectory,
    srb_state,
    srb_state_from_com,
)
from mpc.footstep import (
    FootstepConfig,
    contact_offsets_foot,
    dcm_step_adjustment,
    dcm_step_offset,
    foot_offsets_base,
    foothold_height,
    footholds_to_contacts,
    hip_positions_world,
    lever_arm_positions,
    periodic_step,
    raibert_footholds,
)
from mpc.gait import GAITS, Gait, GaitScheduler, available_gaits, get_gait
from mpc.swing import SwingConfig, SwingState, SwingTrajectory, quintic_coefficients

__all__ = [
    "BIPED_STATE_WEIGHTS",
    "FRICTION_PYRAMIDS",
    "GAITS",
    "MIT_STATE_WEIGHTS",
    "MPCQP",
    "STATE_DIM",
    "ConvexMPC",
    "FootstepConfig",
    "Gait",
    "GaitScheduler",
    "MPCConfig",
    "MPCSolution",
    "SRBModel",
    "StateIndex",
    "SwingConfig",
    "SwingState",
    "SwingTrajectory",
    "available_gaits",
    "base_twist_com_velocity",
    "build_mpc_qp",
    "contact_offsets_foot",
    "continuous_dynamics",
    "dcm_step_adjustment",
    "dcm_step_offset",
    "discretize",
    "foot_offsets_base",
    "foothold_height",
    "footholds_to_contacts",
    "friction_pyramid_faces",
    "get_gait",
    "hip_positions_world",
    "lever_arm_positions",
    "periodic_step",
    "quintic_coefficients",
    "raibert_footholds",
    "reference_trajectory",
    "srb_state",
    "srb_state_from_com",
]
