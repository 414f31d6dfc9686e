"""Our humanoid CoM/ZMP trajectory beside placo's walk pattern generator, on one footstep plan.

Both planners get the same footsteps (sole centres, world frame) and the same timing: a start double
support, then per step a single support (the other foot swings to its next footstep) and a double
support, the last step's double support being the end one (placo's ``make_supports`` layout).

* Ours (:func:`our_com_trajectory`): the convex single-rigid-body MPC of :mod:`mpc.convex_mpc`, with each
  foot as its four sole corners, re-solved every ``resolve_dt_s`` in closed loop with the *nonlinear*
  rigid body as the plant (full rotation, ``w x I w``, forces held between solves, 1 ms Euler steps).
  Its contact schedule and corner positions come from the plan; its reference is the plan's mean CoM
  path (straight line from the start to the end midpoint of the feet at the plan's mean velocity,
  constant height). The ZMP is the centre of pressure of the applied corner forces.
* placo's (:func:`placo_com_trajectory`): ``placo.WalkPatternGenerator`` on the same supports: a linear
  inverted pendulum (LIPM) at constant height whose jerk is chosen by a QP that keeps the ZMP inside
  each support polygon (with ``zmp_margin``) and near the foot centres (``zmp_reference_weight``).

Measured (``python -m benchmarks.crosscheck.walk``: G1, 0.3 m/s, 8 steps, feet 0.237 m apart, MPC re-solved
every 10 ms with :func:`crosscheck_mpc_config`; window from the end of the first step to the end
double support, 0.63-3.01 s):

* horizontal CoM difference RMS 2.6 cm (x 1.9 cm, y 1.7 cm), max 6.1 cm; forward progress at the end
  of the walk: ours 3.4 cm behind placo;
* lateral sway (half the CoM change between consecutive single supports): ours 1.25 cm, placo
  2.13 cm, both towards the stance foot at every step; body roll/pitch of ours at most 2.2 deg;
* ZMP margin inside the planned support polygon: ours -6e-11 m, i.e. 0 (its CoP is a convex
  combination of the stance corners, at the sole edge), placo 1.3 cm (its ``zmp_margin`` of 1 cm,
  inside a sole rectangle narrower than our corners).

Why they differ:

1. *Horizon.* With the G1's biped horizon of ``MPCConfig.for_robot`` (10 x 0.04 s = 0.4 s, shorter than
   a stride of 0.7 s) our MPC does not walk a *fixed* footstep plan: the lateral CoM drifts, the
   centre of pressure saturates at the sole edge, and the body falls (roll -> 180 deg within 2.5 s,
   CoM RMS difference 15 cm). In the full controller the capture-point footholds regulate the
   lateral divergent component of motion instead; here footsteps are given, so only the MPC's
   horizon can. :func:`crosscheck_mpc_config` therefore uses 20 x 0.04 s = 0.8 s (more than a stride).
   The RMS difference falls with the horizon: 5.6 cm (12 MPC steps), 3.5 (18), 2.6 (20), 1.95 (25);
   placo plans the whole walk at once.
2. *Cost.* placo's QP pulls the ZMP to the foot centres (``zmp_reference_weight``), so its LIPM
   swings the CoM well over each foot and its ZMP reaches the sole centre (y = +-0.12 m). Our MPC
   tracks the straight mean CoM path at the mean velocity; the CoP is only constrained to the
   sole, and it sits at the sole's *inner* edge (y = +-0.09 m) through every single support: the
   CoM sways just enough to stay balanced, 59 % of placo's amplitude.
3. *No lateral position feedback beyond the horizon.* Ours drifts slowly sideways (mean lateral
   offset -1.0 cm over the window, placo +0.2 cm), so the difference grows with the walk's length
   (RMS 1.5 / 2.6 / 5.7 cm for 6 / 8 / 10 steps) and speed (1.5 / 2.6 / 4.4 cm at 0.2 / 0.3 / 0.4 m/s).
   A y weight of 50 instead of 20 removes the drift (y RMS 0.8 cm over 10 steps) but lets the
   forward CoM lag placo by 7 cm; the weights are left at the robot's.
4. *Models.* The rigid body also rolls and pitches (up to 2.2 deg), so a part of the lateral moment
   is taken by body rotation; the LIPM has none. Heights are equal (placo's ``walk_com_height`` is our
   reference height); ours varies by up to 2.2 cm over the window (RMS 0.5 cm).
5. *Discretisation.* placo constrains its ZMP at its 35 ms timesteps only, and its ZMP is continuous:
   for one timestep after each lift-off it still travels from the double-support polygon to the
   new stance sole (up to 10 cm outside that sole). :func:`zmp_margins` keeps the lifted foot in the
   polygon for that timestep when checking placo. Re-solving our MPC every 35 ms instead of 10 ms
   doubles the RMS difference (4.4 cm).
"""

from __future__ import annotations

import argparse
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import pinocchio as pin
from scipy.spatial import ConvexHull

from mpc.convex_mpc import STATE_DIM, ConvexMPC, MPCConfig, SRBModel, StateIndex
from mpc.footstep import contact_offsets_foot, foot_offsets_base, foothold_height, footholds_to_contacts

if TYPE_CHECKING:
    from robots import Robot

__all__ = [
    "FOOT_SIDES",
    "FootstepPlan",
    "WalkComparison",
    "WalkTrajectory",
    "compare_trajectories",
    "crosscheck_mpc_config",
    "our_com_trajectory",
    "placo_com_trajectory",
    "straight_footstep_plan",
    "support_margin",
    "zmp_margins",
]

#: Foot names in the robot's foot order (G1: left = 0, right = 1).
FOOT_SIDES = ("left", "right")
_SOLE_IN_ANKLE = (0.035, 0.0, -0.035)  # sole centre in the ankle-roll link [m] (mean of the 4 corners)
_TIME_EPS = 1e-9
_PLACO_TIMESTEP_S = 0.035  # placo's LIPM timestep: 8 per single support, 2 per double support (G1 walk)


# --------------------------------------------------------------------------- plan


@dataclass(frozen=True, eq=False)
class FootstepPlan:
    """Footsteps and timing of a walk, placo's ``make_supports`` layout.

    Footsteps 0 and 1 are the initial stance (footstep 0's foot steps first); footstep ``k >= 2`` is
    where the foot of footstep ``k - 2`` lands. Timeline: start double support
    ``[0, start_end_double_support_s)`` on footsteps (0, 1); then for each step ``k = 2 .. n - 1`` a single
    support of ``single_support_s`` on footstep ``k - 1`` and a double support on (``k - 1``, ``k``) of
    ``double_support_s`` (``start_end_double_support_s`` for the last step).

    Attributes:
        sides: (n,) ``"left"`` / ``"right"`` per footstep, alternating.
        p_sole_xy_world: (n, 2) sole-centre positions [m], world frame (the ground is z = 0).
        yaw: (n,) sole yaw [rad], world frame.
        single_support_s, double_support_s, start_end_double_support_s: phase durations [s].
    """

    sides: tuple[str, ...]
    p_sole_xy_world: np.ndarray
    yaw: np.ndarray
    single_support_s: float
    double_support_s: float
    start_end_double_support_s: float
    t_land: np.ndarray = field(init=False, repr=False)  # (n,) touchdown time of each footstep [s]
    t_lift: np.ndarray = field(init=False, repr=False)  # (n,) lift-off time (inf: never) [s]

    def __post_init__(self) -> None:
        p = np.asarray(self.p_sole_xy_world, dtype=float)
        yaw = np.asarray(self.yaw, dtype=float)
        n = len(self.sides)
        if n < 3 or p.shape != (n, 2) or yaw.shape != (n,):
            raise ValueError(f"need n >= 3 footsteps with p_sole_xy_world (n, 2) and yaw (n,); got {n}, {p.shape}")
        if any(s not in FOOT_SIDES for s in self.sides):
            raise ValueError(f"sides must be in {FOOT_SIDES}, got {self.sides}")
        if any(self.sides[k] == self.sides[k + 1] for k in range(n - 1)):
            raise ValueError(f"sides must alternate, got {self.sides}")
        if not (self.single_support_s > 0.0 and self.double_support_s > 0.0 and self.start_end_double_support_s > 0):
            raise ValueError("phase durations must be positive")
        t_step = self.single_support_s + self.double_support_s
        t_land = np.zeros(n)
        t_land[2:] = self.start_end_double_support_s + t_step * np.arange(n - 2) + self.single_support_s
        t_lift = np.full(n, np.inf)
        t_lift[: n - 2] = t_land[2:] - self.single_support_s
        p.setflags(write=False)
        yaw.setflags(write=False)
        t_land.setflags(write=False)
        t_lift.setflags(write=False)
        object.__setattr__(self, "p_sole_xy_world", p)
        object.__setattr__(self, "yaw", yaw)
        object.__setattr__(self, "t_land", t_land)
        object.__setattr__(self, "t_lift", t_lift)

    @property
    def n_footsteps(self) -> int:
        return len(self.sides)

    @property
    def duration_s(self) -> float:
        """End of the final double support [s]."""
        return float(self.t_land[-1] + self.start_end_double_support_s)

    @property
    def walk_interval_s(self) -> tuple[float, float]:
        """(start, end) [s] of the walking part: from the first lift-off to the start of the end double support."""
        return self.start_end_double_support_s, float(self.t_land[-1])

    @property
    def mean_velocity_xy(self) -> np.ndarray:
        """(2,) displacement of the feet midpoint from start to end over the walking time [m/s], world."""
        t0, t1 = self.walk_interval_s
        return (self._midpoint(-2, -1) - self._midpoint(0, 1)) / (t1 - t0)

    def _midpoint(self, i: int, j: int) -> np.ndarray:
        return 0.5 * (self.p_sole_xy_world[i] + self.p_sole_xy_world[j])

    def reference_com_xy(self, t: float | np.ndarray) -> np.ndarray:
        """(..., 2) mean CoM path [m]: start midpoint, then the mean velocity over the walk, then the end midpoint."""
        t0, t1 = self.walk_interval_s
        s = np.clip(np.asarray(t, dtype=float) - t0, 0.0, t1 - t0)
        return self._midpoint(0, 1) + s[..., None] * self.mean_velocity_xy

    def foot_footsteps(self, t: float | np.ndarray) -> np.ndarray:
        """(..., 2) footstep index each foot (left, right) stands on at t, or is swinging to."""
        t = np.asarray(t, dtype=float)
        out = np.empty(t.shape + (2,), dtype=int)
        for f, side in enumerate(FOOT_SIDES):
            idx = np.array([k for k, s in enumerate(self.sides) if s == side])
            # The foot is on / heading to the first of its footsteps it has not lifted off from yet.
            n_lifted = np.sum(self.t_lift[idx][None, :] <= t.reshape(-1, 1) + _TIME_EPS, axis=1)
            out[..., f] = idx[np.minimum(n_lifted, idx.size - 1)].reshape(t.shape)
        return out

    def in_stance(self, t: float | np.ndarray) -> np.ndarray:
        """(..., 2) bool, True where the foot (left, right) is on the ground at t."""
        t = np.asarray(t, dtype=float)
        k = self.foot_footsteps(t)
        return self.t_land[k] <= t[..., None] + _TIME_EPS


def straight_footstep_plan(
    vx: float,
    n_steps: int,
    step_width: float,
    single_support_s: float = 0.28,
    double_support_s: float = 0.07,
    start_end_double_support_s: float | None = None,
    first_side: str = "left",
) -> FootstepPlan:
    """Footsteps of a straight walk along world x at ``vx`` [m/s], starting from feet side by side at x = 0.

    Each step (one foot moving, ``single_support_s + double_support_s``, G1 walk gait: 0.28 + 0.07 s)
    puts the moving foot ``vx * T_step`` ahead of the other one, so the feet advance ``2 vx T_step`` per
    stride; the last step closes the feet side by side. ``n_steps >= 1`` steps, ``n_steps + 2``
    footsteps; the feet are ``step_width`` [m] apart (centres), the first stance centred on y = 0.
    The start/end double support lasts a single support unless given.
    """
    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps}")
    if first_side not in FOOT_SIDES:
        raise ValueError(f"first_side must be in {FOOT_SIDES}, got {first_side!r}")
    step = vx * (single_support_s + double_support_s)
    other = FOOT_SIDES[1 - FOOT_SIDES.index(first_side)]
    sides = tuple(first_side if k % 2 == 0 else other for k in range(n_steps + 2))
    x = np.zeros(n_steps + 2)
    x[2:] = step * np.minimum(np.arange(1, n_steps + 1), n_steps - 1)
    y = np.array([0.5 * step_width if s == "left" else -0.5 * step_width for s in sides])
    return FootstepPlan(
        sides=sides,
        p_sole_xy_world=np.column_stack([x, y]),
        yaw=np.zeros(n_steps + 2),
        single_support_s=single_support_s,
        double_support_s=double_support_s,
        start_end_double_support_s=single_support_s
        if start_end_double_support_s is None
        else start_end_double_support_s,
    )


# --------------------------------------------------------------------------- geometry


def _corner_positions(robot: Robot, plan: FootstepPlan, footsteps: np.ndarray) -> np.ndarray:
    """(..., nc, 3) sole-corner positions [m] of each foot placed on ``footsteps`` (..., 2), world frame."""
    footsteps = np.asarray(footsteps)
    p_foot = np.zeros(footsteps.shape + (3,))
    p_foot[..., :2] = plan.p_sole_xy_world[footsteps]
    p_foot[..., 2] = foothold_height(robot)
    idx = np.asarray(robot.contact_foot_index)
    offsets = contact_offsets_foot(robot)  # (nc, 3)
    # footholds_to_contacts takes one yaw per leading index; the feet may differ in yaw, so map each foot.
    out = np.empty(footsteps.shape[:-1] + (idx.size, 3))
    for f in range(footsteps.shape[-1]):
        cols = idx == f
        p = footholds_to_contacts(
            p_foot[..., f : f + 1, :], plan.yaw[footsteps[..., f]], np.zeros(cols.sum(), int), offsets[cols]
        )
        out[..., cols, :] = p
    return out


def support_margin(p_xy: np.ndarray, corners_xy: np.ndarray) -> float:
    """Signed distance [m] of a point (2,) inside the convex hull of ``corners_xy`` (m, 2): > 0 inside.

    ``min_i n_i . (p - a_i)`` over the hull's edges (outward normals ``n_i``): the distance to the
    boundary inside, a negative number (at least the largest edge violation) outside.
    """
    hull = ConvexHull(np.asarray(corners_xy, dtype=float))
    # hull.equations rows are (n_x, n_y, offset) with n . x + offset <= 0 inside, |n| = 1.
    return float(-np.max(hull.equations[:, :2] @ np.asarray(p_xy, dtype=float) + hull.equations[:, 2]))


# --------------------------------------------------------------------------- trajectories


class WalkTrajectory(NamedTuple):
    """A sampled CoM/ZMP trajectory, world frame.

    ``t`` (T,) [s]; ``p_com_world`` (T, 3) [m]; ``v_com_world`` (T, 3) [m/s]; ``p_zmp_world`` (T, 2) [m]
    (centre of pressure on the ground z = 0); ``rpy`` (T, 3) body roll/pitch/yaw [rad] (zeros for the
    LIPM); ``n_failed_solves``: MPC solves that returned a fallback (0 for placo).
    """

    t: np.ndarray
    p_com_world: np.ndarray
    v_com_world: np.ndarray
    p_zmp_world: np.ndarray
    rpy: np.ndarray
    n_failed_solves: int = 0


def crosscheck_mpc_config(robot: Robot, **overrides: object) -> MPCConfig:
    """``MPCConfig.for_robot`` (biped: dt 0.04 s, :data:`BIPED_STATE_WEIGHTS`) with a 20-step (0.8 s) horizon and
    ``f_max`` = m g per contact point; keyword ``overrides`` win.

    The horizon covers more than a stride, which a fixed footstep plan needs (the default 10 steps fall,
    see the module docstring); ``f_max`` lets two sole corners carry a single support with the CoP at
    the sole's edge (as the G1 classical controller's config does).
    """
    defaults: dict = {"f_max": robot.mass * 9.81, "horizon": 20}
    return MPCConfig.for_robot(robot, **{**defaults, **overrides})


def _nominal_com_height(robot: Robot) -> float:
    data = robot.model.createData()
    pin.centerOfMass(robot.model, data, robot.q_nominal)
    return float(data.com[0][2] - robot.contact_positions(robot.q_nominal)[:, 2].mean())


def our_com_trajectory(
    plan: FootstepPlan,
    robot: Robot,
    config: MPCConfig | None = None,
    com_height: float | None = None,
    resolve_dt_s: float = 0.01,
    plant_dt_s: float = 0.001,
) -> WalkTrajectory:
    """Our convex MPC walking ``plan`` in closed loop on the single rigid body (no MuJoCo, no WBC).

    Every ``resolve_dt_s`` the MPC is solved from the plant state with: the plan's contact flags at
    ``t + k dt`` (per sole corner), the corners of the footstep each foot is on (or will land on) at
    ``t + k dt``, and the reference :meth:`FootstepPlan.reference_com_xy` / its velocity at ``com_height``,
    upright, at the mean footstep yaw. Its first forces are held on the nonlinear rigid body (rotation
    matrix, ``w x I w``) for ``resolve_dt_s`` in steps of ``plant_dt_s``.

    Args:
        plan: footsteps and timing; phase boundaries must be multiples of ``resolve_dt_s``.
        robot: gives the rigid body (:meth:`SRBModel.from_robot`) and the sole corners.
        config: MPC parameters (default :func:`crosscheck_mpc_config`).
        com_height: CoM height above the ground [m] (default: the nominal pose's).
        resolve_dt_s, plant_dt_s: MPC and plant periods [s].

    Returns:
        The trajectory sampled at each solve, from t = 0 to ``plan.duration_s``.
    """
    config = crosscheck_mpc_config(robot) if config is None else config
    height = _nominal_com_height(robot) if com_height is None else float(com_height)
    boundaries = np.concatenate([plan.t_land, plan.t_lift[np.isfinite(plan.t_lift)], [plan.duration_s]])
    ratios = boundaries / resolve_dt_s
    if np.any(np.abs(ratios - np.round(ratios)) > 1e-6):
        raise ValueError(f"the plan's phase boundaries must be multiples of resolve_dt_s = {resolve_dt_s}")
    n_sub = round(resolve_dt_s / plant_dt_s)
    if n_sub < 1 or abs(n_sub * plant_dt_s - resolve_dt_s) > 1e-9:
        raise ValueError("resolve_dt_s must be a multiple of plant_dt_s")

    srb = SRBModel.from_robot(robot)
    idx = np.asarray(robot.contact_foot_index)
    mpc = ConvexMPC(srb, config, idx.size)
    N, dt = config.horizon, config.dt
    v_mean = plan.mean_velocity_xy
    t0_walk, t1_walk = plan.walk_interval_s
    yaw_ref = float(np.mean(plan.yaw))

    p = np.array([*plan.reference_com_xy(0.0), height])
    v = np.zeros(3)
    R = pin.rpy.rpyToMatrix(0.0, 0.0, yaw_ref)
    w = np.zeros(3)
    n_solves = round(plan.duration_s / resolve_dt_s) + 1
    ts = resolve_dt_s * np.arange(n_solves)
    P, V, Z, RPY = (np.zeros((n_solves, 3)), np.zeros((n_solves, 3)), np.zeros((n_solves, 2)), np.zeros((n_solves, 3)))
    failures = 0
    for i, t in enumerate(ts):
        x = np.concatenate([pin.rpy.matrixToRpy(R), p, w, v, [srb.gravity]])
        t_h = t + dt * np.arange(N)  # start of each horizon step
        stance = plan.in_stance(t_h)[:, idx]  # (N, nc)
        p_contact = _corner_positions(robot, plan, plan.foot_footsteps(t_h))  # (N, nc, 3)
        t_ref = t + dt * np.arange(1, N + 1)
        x_ref = np.zeros((N, STATE_DIM))
        x_ref[:, StateIndex.YAW] = yaw_ref
        x_ref[:, 3:5] = plan.reference_com_xy(t_ref)
        x_ref[:, 5] = height
        walking = (t_ref > t0_walk + _TIME_EPS) & (t_ref <= t1_walk + _TIME_EPS)
        x_ref[:, 9:11] = walking[:, None] * v_mean
        x_ref[:, StateIndex.GRAVITY] = srb.gravity
        sol = mpc.solve(x, x_ref, stance, p_contact)
        failures += int(not sol.success)
        f = sol.f_world_now  # (nc, 3)
        fz = f[:, 2].sum()
        P[i], V[i], RPY[i] = p, v, x[StateIndex.RPY]
        Z[i] = (f[:, 2] @ p_contact[0, :, :2]) / fz if fz > 1e-6 else np.nan
        if i == n_solves - 1:
            break
        r = p_contact[0] - p  # stance corners are fixed during the period
        torque = np.cross(r, f).sum(axis=0)
        f_sum = f.sum(axis=0)
        for _ in range(n_sub):
            I_world = R @ srb.I_body @ R.T
            w = w + plant_dt_s * np.linalg.solve(I_world, torque - np.cross(w, I_world @ w))
            v = v + plant_dt_s * (f_sum / srb.mass - np.array([0.0, 0.0, srb.gravity]))
            p = p + plant_dt_s * v
            R = pin.exp3(w * plant_dt_s) @ R
            torque = np.cross(p_contact[0] - p, f).sum(axis=0)
    return WalkTrajectory(ts, P, V, Z, RPY, failures)


def _placo_humanoid(robot: Robot, urdf_dir: Path):
    """placo HumanoidRobot on our URDF, with ``left_foot`` / ``right_foot`` frames at the sole centres and a
    ``trunk`` frame at the base (the frame names placo's humanoid code looks up)."""
    import placo

    from robots.config import erd_share_dir

    text = robot.config.urdf_path.read_text().replace("package://example-robot-data/", f"{erd_share_dir()}/")
    x, y, z = _SOLE_IN_ANKLE
    extra = "".join(
        f'<link name="{s}_foot"/><joint name="{s}_foot_fixed" type="fixed"><parent link="{link}"/>'
        f'<child link="{s}_foot"/><origin xyz="{x} {y} {z}" rpy="0 0 0"/></joint>'
        for s, link in zip(FOOT_SIDES, robot.config.foot_links, strict=True)
    )
    extra += (
        f'<link name="trunk"/><joint name="trunk_fixed" type="fixed"><parent link="{robot.config.base_link}"/>'
        '<child link="trunk"/><origin xyz="0 0 0" rpy="0 0 0"/></joint>'
    )
    path = Path(urdf_dir) / f"{robot.config.name}_humanoid.urdf"
    path.write_text(text.replace("</robot>", extra + "</robot>"))
    return placo.HumanoidRobot(str(path), placo.Flags.ignore_collisions)


def _sole_size(robot: Robot) -> tuple[float, float]:
    """(length, width) [m] of the largest centred rectangle inside one foot's sole corners."""
    offsets = contact_offsets_foot(robot)[np.asarray(robot.contact_foot_index) == 0]
    return float(2.0 * np.abs(offsets[:, 0]).min()), float(2.0 * np.abs(offsets[:, 1]).min())


def placo_com_trajectory(
    plan: FootstepPlan,
    robot: Robot,
    com_height: float | None = None,
    sample_dt_s: float = 0.01,
    timestep_s: float = _PLACO_TIMESTEP_S,
    zmp_margin: float = 0.01,
    zmp_reference_weight: float | None = None,
) -> WalkTrajectory:
    """placo's ``WalkPatternGenerator`` (LIPM at ``com_height``) on the same footsteps and timing.

    The feet are rectangles of :func:`_sole_size` (G1: 0.17 x 0.05 m, inside our sole corners), so
    placo's support polygons lie inside ours. placo's QP has one jerk per ``timestep_s`` (default 0.035 s:
    8 per single support and 2 per double support of the G1 walk) and constrains the ZMP at those
    instants only, ``zmp_margin`` [m] inside each polygon; ``zmp_reference_weight`` (None: placo's
    default 0.1) weighs the ZMP's distance to the foot centres. Sampled every ``sample_dt_s`` from 0 to
    ``plan.duration_s``; ``rpy`` is zero (the LIPM has no orientation).
    """
    import placo

    height = _nominal_com_height(robot) if com_height is None else float(com_height)
    phases = np.array([plan.single_support_s, plan.double_support_s, plan.start_end_double_support_s]) / timestep_s
    if np.any(np.abs(phases - np.round(phases)) > 1e-6) or np.any(np.round(phases) < 1):
        raise ValueError(f"the plan's phase durations must be positive multiples of timestep_s = {timestep_s}")
    params = placo.HumanoidParameters()
    params.single_support_duration = plan.single_support_s
    params.single_support_timesteps = round(phases[0])
    params.double_support_ratio = plan.double_support_s / plan.single_support_s
    params.startend_double_support_ratio = plan.start_end_double_support_s / plan.single_support_s
    params.planned_timesteps = int(math.ceil(plan.duration_s / params.dt())) + 10
    params.walk_com_height = height
    params.zmp_margin = zmp_margin
    if zmp_reference_weight is not None:
        params.zmp_reference_weight = zmp_reference_weight
    length, width = _sole_size(robot)
    params.foot_length, params.foot_width = length, width
    params.feet_spacing = float(np.abs(plan.p_sole_xy_world[0, 1] - plan.p_sole_xy_world[1, 1]))

    footsteps = placo.Footsteps()
    side = {"left": placo.HumanoidRobot_Side.left, "right": placo.HumanoidRobot_Side.right}
    for k in range(plan.n_footsteps):
        fs = placo.Footstep(width, length)
        fs.side = side[plan.sides[k]]
        T = np.eye(4)
        T[:3, :3] = pin.rpy.rpyToMatrix(0.0, 0.0, float(plan.yaw[k]))
        T[:2, 3] = plan.p_sole_xy_world[k]
        T[2, 3] = foothold_height(robot)
        fs.frame = T
        footsteps.append(fs)
    supports = placo.FootstepsPlanner.make_supports(footsteps, 0.0, True, True, True)

    with tempfile.TemporaryDirectory(prefix="hwbc_placo_walk_") as tmp:
        humanoid = _placo_humanoid(robot, Path(tmp))
    wpg = placo.WalkPatternGenerator(humanoid, params)
    p0 = np.array([*plan.reference_com_xy(0.0), height])
    traj = wpg.plan(supports, p0, 0.0)
    if abs(traj.t_end - plan.duration_s) > 1e-6:
        raise RuntimeError(f"placo's timeline ({traj.t_end} s) differs from the plan's ({plan.duration_s} s)")
    omega = math.sqrt(9.81 / height)
    ts = sample_dt_s * np.arange(round(plan.duration_s / sample_dt_s) + 1)
    ts[-1] = min(ts[-1], traj.t_end)
    P = np.array([traj.get_p_world_CoM(t) for t in ts])
    V = np.array([traj.get_v_world_CoM(t) for t in ts])
    Z = np.array([traj.get_p_world_ZMP(t, omega) for t in ts])
    return WalkTrajectory(ts, P, V, Z, np.zeros((ts.size, 3)))


# --------------------------------------------------------------------------- comparison


class WalkComparison(NamedTuple):
    """Figures of :func:`compare_trajectories` over the compared window [m unless stated].

    rms_xy / max_xy: RMS / max of the horizontal CoM distance; rms_x, rms_y: per axis.
    progress_error: difference of the forward CoM positions at the end of the window (ours - ref).
    sway_ours / sway_ref: lateral sway amplitude, half the mean |change| of the lateral CoM between
    the middles of consecutive single supports. sway_towards_stance_ours / _ref: fraction of those
    changes that go towards the new stance foot (1: always). lateral_offset_ours / _ref: mean lateral
    CoM minus the plan's mean path (a drift). zmp_margin_ours / zmp_margin_ref: smallest signed
    distance of the ZMP inside the support polygon of the planned contacts (> 0 inside, see
    :func:`zmp_margins`). max_roll_pitch: largest body roll/pitch of ours [rad]. t_from, t_to: window [s].
    """

    rms_xy: float
    max_xy: float
    rms_x: float
    rms_y: float
    progress_error: float
    sway_ours: float
    sway_ref: float
    sway_towards_stance_ours: float
    sway_towards_stance_ref: float
    lateral_offset_ours: float
    lateral_offset_ref: float
    zmp_margin_ours: float
    zmp_margin_ref: float
    max_roll_pitch: float
    t_from: float
    t_to: float


def zmp_margins(robot: Robot, plan: FootstepPlan, traj: WalkTrajectory, transition_s: float = 0.0) -> np.ndarray:
    """(T,) signed distance [m] of each ZMP sample inside the support polygon of the planned contacts.

    The polygon is the hull of the sole corners in stance at ``t`` (at a phase boundary, those of the
    phase that starts there). Within ``transition_s`` after a lift-off the corners of the foot that
    lifted off are kept: placo constrains its ZMP at its timesteps only, and its ZMP (continuous, as
    ``c - c_ddot / omega^2`` of a jerk-controlled LIPM) reaches the single-support sole one timestep
    after the lift-off (see :func:`placo_com_trajectory`).
    """
    footsteps = plan.foot_footsteps(traj.t)  # (T, 2)
    stance = plan.in_stance(traj.t)  # (T, 2)
    if transition_s > 0.0:
        t_before = np.maximum(traj.t - transition_s, 0.0)
        lifted = plan.in_stance(t_before) & ~stance  # feet that lifted off within transition_s
        footsteps = np.where(lifted, plan.foot_footsteps(t_before), footsteps)
        stance = stance | lifted
    corners = _corner_positions(robot, plan, footsteps)  # (T, nc, 3)
    in_contact = stance[:, np.asarray(robot.contact_foot_index)]  # (T, nc)
    return np.array(
        [support_margin(z, c[m, :2]) for z, c, m in zip(traj.p_zmp_world, corners, in_contact, strict=True)]
    )


def _mid_single_support_times(plan: FootstepPlan) -> np.ndarray:
    """(n - 2,) middle of each step's single support [s]."""
    return plan.t_land[2:] - 0.5 * plan.single_support_s


def compare_trajectories(
    robot: Robot,
    plan: FootstepPlan,
    ours: WalkTrajectory,
    ref: WalkTrajectory,
    t_from: float | None = None,
    ref_transition_s: float = 0.0,
) -> WalkComparison:
    """Compare two trajectories sampled at the same times.

    The window runs from ``t_from`` (default: the end of the first step's double support) to the start
    of the end double support. ``ref_transition_s``: :func:`zmp_margins`'s ``transition_s`` for ``ref``.
    """
    if ours.t.shape != ref.t.shape or np.max(np.abs(ours.t - ref.t)) > 1e-9:
        raise ValueError("the trajectories must be sampled at the same times")
    t0, t1 = plan.walk_interval_s
    t_from = t0 + plan.single_support_s + plan.double_support_s if t_from is None else t_from
    sel = (ours.t >= t_from - _TIME_EPS) & (ours.t <= t1 + _TIME_EPS)
    d = ours.p_com_world[sel, :2] - ref.p_com_world[sel, :2]
    dist = np.linalg.norm(d, axis=1)
    y_path = plan.reference_com_xy(ours.t[sel])[:, 1]

    t_mid = _mid_single_support_times(plan)
    t_mid = t_mid[t_mid >= t_from - plan.single_support_s]
    stance_foot = [FOOT_SIDES.index(_stance_side(plan, t)) for t in t_mid]
    stance_y = np.array(
        [plan.p_sole_xy_world[plan.foot_footsteps(t)[f], 1] for t, f in zip(t_mid, stance_foot, strict=True)]
    )

    def sway(traj: WalkTrajectory) -> tuple[float, float]:
        y = np.array([np.interp(t, traj.t, traj.p_com_world[:, 1]) for t in t_mid])
        dy, dfoot = np.diff(y), np.diff(stance_y)
        return float(0.5 * np.mean(np.abs(dy))), float(np.mean(np.sign(dy) == np.sign(dfoot)))

    sway_ours, towards_ours = sway(ours)
    sway_ref, towards_ref = sway(ref)
    return WalkComparison(
        rms_xy=float(np.sqrt(np.mean(dist**2))),
        max_xy=float(dist.max()),
        rms_x=float(np.sqrt(np.mean(d[:, 0] ** 2))),
        rms_y=float(np.sqrt(np.mean(d[:, 1] ** 2))),
        progress_error=float(d[-1, 0]),
        sway_ours=sway_ours,
        sway_ref=sway_ref,
        sway_towards_stance_ours=towards_ours,
        sway_towards_stance_ref=towards_ref,
        lateral_offset_ours=float(np.mean(ours.p_com_world[sel, 1] - y_path)),
        lateral_offset_ref=float(np.mean(ref.p_com_world[sel, 1] - y_path)),
        zmp_margin_ours=float(zmp_margins(robot, plan, ours)[sel].min()),
        zmp_margin_ref=float(zmp_margins(robot, plan, ref, ref_transition_s)[sel].min()),
        max_roll_pitch=float(np.abs(ours.rpy[sel, :2]).max()),
        t_from=float(t_from),
        t_to=float(t1),
    )


def _stance_side(plan: FootstepPlan, t: float) -> str:
    """Side of the single stance foot at t (a time inside a single support)."""
    stance = plan.in_stance(t)
    if stance.sum() != 1:
        raise ValueError(f"t = {t} s is not in a single support")
    return FOOT_SIDES[int(np.argmax(stance))]


def _plot(path: Path, plan: FootstepPlan, robot: Robot, ours: WalkTrajectory, ref: WalkTrajectory) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 4))
    corners = _corner_positions(robot, plan, np.column_stack([np.arange(plan.n_footsteps)] * 2))
    idx = np.asarray(robot.contact_foot_index)
    for k in range(plan.n_footsteps):
        c = corners[k, idx == FOOT_SIDES.index(plan.sides[k]), :2]
        hull = c[ConvexHull(c).vertices]
        ax.fill(hull[:, 0], hull[:, 1], color="0.85", edgecolor="0.5")
    ax.plot(ours.p_com_world[:, 0], ours.p_com_world[:, 1], "C0-", label="CoM, our MPC (SRB)")
    ax.plot(ours.p_zmp_world[:, 0], ours.p_zmp_world[:, 1], "C0:", label="ZMP (CoP), our MPC")
    ax.plot(ref.p_com_world[:, 0], ref.p_com_world[:, 1], "C1-", label="CoM, placo WPG (LIPM)")
    ax.plot(ref.p_zmp_world[:, 0], ref.p_zmp_world[:, 1], "C1:", label="ZMP, placo WPG")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    from robots import load_robot

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vx", type=float, default=0.3, help="forward velocity of the plan [m/s]")
    parser.add_argument("--steps", type=int, default=8, help="number of steps")
    parser.add_argument("--plot", type=Path, default=None, help="write a PNG of both CoM/ZMP paths here")
    args = parser.parse_args(argv)
    robot = load_robot("g1")
    width = float(np.ptp(foot_offsets_base(robot)[:, 1]))
    plan = straight_footstep_plan(args.vx, args.steps, width)
    ours = our_com_trajectory(plan, robot)
    ref = placo_com_trajectory(plan, robot, timestep_s=_PLACO_TIMESTEP_S)
    cmp = compare_trajectories(robot, plan, ours, ref, ref_transition_s=_PLACO_TIMESTEP_S)
    print(f"G1, {args.vx} m/s, {args.steps} steps, width {width:.3f} m; window {cmp.t_from:.2f}-{cmp.t_to:.2f} s")
    print(f"  MPC failed solves: {ours.n_failed_solves}")
    print(
        f"  CoM xy difference: RMS {cmp.rms_xy * 100:.2f} cm (x {cmp.rms_x * 100:.2f}, y {cmp.rms_y * 100:.2f}), "
        f"max {cmp.max_xy * 100:.2f} cm"
    )
    print(f"  forward progress difference: {cmp.progress_error * 100:.2f} cm")
    print(
        f"  lateral sway amplitude: ours {cmp.sway_ours * 100:.2f} cm, placo {cmp.sway_ref * 100:.2f} cm; "
        f"towards the stance foot: ours {cmp.sway_towards_stance_ours:.0%}, placo {cmp.sway_towards_stance_ref:.0%}"
    )
    print(
        f"  mean lateral offset from the mean path: ours {cmp.lateral_offset_ours * 100:.2f} cm, "
        f"placo {cmp.lateral_offset_ref * 100:.2f} cm"
    )
    print(
        f"  ZMP margin in the support polygon: ours {cmp.zmp_margin_ours * 100:.2f} cm, "
        f"placo {cmp.zmp_margin_ref * 100:.2f} cm"
    )
    print(f"  max body roll/pitch (ours): {math.degrees(cmp.max_roll_pitch):.2f} deg")
    if args.plot is not None:
        _plot(args.plot, plan, robot, ours, ref)
        print(f"  plot: {args.plot}")


if __name__ == "__main__":
    main()
