"""Classical locomotion planning: gaits, footholds, swing trajectories and the convex SRB MPC.

Typical use per MPC step (see each module for shapes, units and frames)::

    sched = GaitScheduler(get_gait("trot", 4))
    mpc = ConvexMPC(SRBModel.from_robot(robot), MPCConfig.for_robot(robot), len(robot.contact_names))
    x0 = srb_state(robot.model, data, q, v)
    x_ref = reference_trajectory(x0, v_cmd_body_xy, yaw_rate, height, cfg.horizon, cfg.dt)
    plan = sched.contact_plan(t, cfg.dt, cfg.horizon)[:, robot.contact_foot_index]
    sol = mpc.solve(x0, x_ref, plan, p_contact_world)   # sol.f_world_now -> WBC
"""

from mpc.convex_mpc import (
    MPCQP,
    STATE_DIM,
    ConvexMPC,
    MPCConfig,
    MPCSolution,
    QPResult,
    SRBModel,
    StateIndex,
    build_mpc_qp,
    continuous_dynamics,
    discretize,
    kkt_residuals,
    reference_trajectory,
    solve_qp,
    srb_state,
)
from mpc.footstep import (
    FootstepConfig,
    contact_offsets_foot,
    foot_offsets_base,
    foothold_height,
    footholds_to_contacts,
    hip_positions_world,
    raibert_footholds,
)
from mpc.gait import GAITS, Gait, GaitScheduler, available_gaits, get_gait
from mpc.swing import SwingConfig, SwingState, SwingTrajectory, quintic_coefficients

__all__ = [
    "GAITS",
    "MPCQP",
    "STATE_DIM",
    "ConvexMPC",
    "FootstepConfig",
    "Gait",
    "GaitScheduler",
    "MPCConfig",
    "MPCSolution",
    "QPResult",
    "SRBModel",
    "StateIndex",
    "SwingConfig",
    "SwingState",
    "SwingTrajectory",
    "available_gaits",
    "build_mpc_qp",
    "contact_offsets_foot",
    "continuous_dynamics",
    "discretize",
    "foot_offsets_base",
    "foothold_height",
    "footholds_to_contacts",
    "get_gait",
    "hip_positions_world",
    "kkt_residuals",
    "quintic_coefficients",
    "raibert_footholds",
    "reference_trajectory",
    "solve_qp",
    "srb_state",
]
