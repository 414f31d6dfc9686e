"""Raibert-heuristic footholds on flat ground, in the world frame.

A foot's *reference point* is the mean of its contact points (Go2: the foot-ball centre; G1: the
middle of the four sole corners). Footholds are planned for that point, one per foot, and mapped to
the contact points with :func:`footholds_to_contacts` (for the MPC's lever arms).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from robots.rotations import rot_z

if TYPE_CHECKING:
    from robots import Robot

__all__ = [
    "FootstepConfig",
    "contact_offsets_foot",
    "dcm_step_adjustment",
    "dcm_step_offset",
    "foot_offsets_base",
    "foothold_height",
    "footholds_to_contacts",
    "hip_positions_world",
    "lever_arm_positions",
    "periodic_step",
    "raibert_footholds",
]


@dataclass(frozen=True)
class FootstepConfig:
    """Raibert foothold parameters.

    Attributes:
        k_velocity: gain on the velocity error ``v - v_cmd`` [s] (MIT: 0.03).
        max_offset: largest horizontal distance of a foothold from its projected hip [m].
        gravity: [m/s^2], for the capture-point term.
    """

    k_velocity: float = 0.03
    max_offset: float = 0.25
    gravity: float = 9.81

    def __post_init__(self) -> None:
        if self.k_velocity < 0.0:
            raise ValueError(f"k_velocity must be >= 0, got {self.k_velocity}")
        if not self.max_offset > 0.0:
            raise ValueError(f"max_offset must be positive, got {self.max_offset}")
        if not self.gravity > 0.0:
            raise ValueError(f"gravity must be positive, got {self.gravity}")


def raibert_footholds(
    p_hip_world: np.ndarray,
    p_com_world: np.ndarray,
    v_com_world: np.ndarray,
    v_cmd_world: np.ndarray,
    yaw_rate_cmd: float,
    t_stance: float,
    t_to_touchdown: float | np.ndarray,
    z_foothold: float | np.ndarray,
    config: FootstepConfig = FootstepConfig(),
) -> np.ndarray:
    """Footholds of all feet (vectorised), world frame.

    The hip is first carried to its touchdown position by the command (yaw rotation about the CoM
    by ``yaw_rate_cmd * t_to_touchdown``, then translation by ``v_cmd * t_to_touchdown``); then

        p = p_hip_td + v T_stance / 2 + k (v - v_cmd) + (h / 2g) (v x w_cmd)

    with ``w_cmd = (0, 0, yaw_rate_cmd)`` and ``h`` the CoM height above the foothold. The capture-
    point term uses ``h / (2 g)`` [s^2] as in MIT's Cheetah code, which makes it a length; the
    horizontal offset from ``p_hip_td`` is clamped to ``config.max_offset``.

    Args:
        p_hip_world: (n_feet, 3) hip (or nominal stance point) positions now [m].
        p_com_world: (3,) CoM position [m].
        v_com_world: (3,) CoM velocity [m/s]; z ignored.
        v_cmd_world: (3,) commanded CoM velocity [m/s]; z ignored.
        yaw_rate_cmd: commanded yaw rate [rad/s].
        t_stance: stance duration of the gait [s].
        t_to_touchdown: time until each foot's touchdown [s], scalar or (n_feet,) (e.g.
            ``GaitScheduler.time_to_touchdown``; inf is read as 0).
        z_foothold: height given to the footholds [m] (ground height plus foot radius for ball
            feet), scalar or (n_feet,).
        config: gains and clamp.

    Returns:
        (n_feet, 3) footholds [m], world frame.
    """
    p_hip_world = np.asarray(p_hip_world, dtype=float)
    n_feet = p_hip_world.shape[0]
    t_td = t_to_touchdown
    if not (isinstance(t_td, np.ndarray) and t_td.shape == (n_feet,) and t_td.dtype == float):
        t_td = np.broadcast_to(np.asarray(t_td, dtype=float), (n_feet,))
    # A foot that never touches down (a standing gait: time_to_touchdown is inf) keeps the hip now.
    t_td = np.where(np.isfinite(t_td), t_td, 0.0)
    if isinstance(z_foothold, float):
        z = [z_foothold] * n_feet
    else:
        z = np.broadcast_to(np.asarray(z_foothold, dtype=float), (n_feet,)).tolist()
    # Rotation of each hip about world z by yaw_rate_cmd * t_td (cos/sin stay numpy's).
    cos, sin = np.cos(yaw_rate_cmd * t_td).tolist(), np.sin(yaw_rate_cmd * t_td).tolist()
    # The rest is a few scalar operations per foot, written out in Python floats (IEEE double, the
    # same operations in the same order as the array form, so the same bits; this runs every WBC tick
    # and the array form cost ~25 small numpy calls).
    px, py, pz = (float(x) for x in p_com_world[:3])
    vx, vy = float(v_com_world[0]), float(v_com_world[1])
    cx, cy = float(v_cmd_world[0]), float(v_cmd_world[1])
    w = float(yaw_rate_cmd)
    half_stance, k, g, max_offset = 0.5 * t_stance, config.k_velocity, config.gravity, config.max_offset
    ox0 = half_stance * vx + k * (vx - cx)
    oy0 = half_stance * vy + k * (vy - cy)
    wx, wy = vy * w, -vx * w  # v x (0, 0, yaw_rate_cmd)
    t_list = t_td.tolist()
    out = []
    for (hx, hy, _), c, s, t, zf in zip(p_hip_world.tolist(), cos, sin, t_list, z, strict=True):
        r0, r1 = hx - px, hy - py
        x_td = px + (c * r0 - s * r1) + t * cx
        y_td = py + (s * r0 + c * r1) + t * cy
        height = pz - zf
        if height < 0.0:  # NaN passes through, as with np.maximum
            height = 0.0
        h = 0.5 * height / g
        ox, oy = ox0 + h * wx, oy0 + h * wy
        norm = math.sqrt(ox * ox + oy * oy)
        scale = max_offset / (1e-12 if norm < 1e-12 else norm)
        if scale > 1.0:  # min(1, scale) with NaN passed through, as np.minimum
            scale = 1.0
        out.append((x_td + scale * ox, y_td + scale * oy, zf))
    return np.array(out)


def dcm_step_offset(
    v_cmd_heading: np.ndarray,
    side: float,
    half_width: float,
    step_time: float,
    omega: float,
    min_trailing_width: float | None = None,
) -> np.ndarray:
    """(2,) DCM offset ``b = xi_touchdown - u`` [m] of a biped foothold ``u``, that of the periodic LIPM gait.

    The two steps after a foot lands at ``u`` (the other foot's step from ``u``, then this foot's again)
    are ``r_next`` and ``r_after``; on the LIPM ``xi(T) = u + b e^(wT)`` and deadbeat placement give
    ``b = (r_next e^(wT) + r_after) / (e^(2wT) - 1)`` per axis (Englsberger et al. 2015). Forward:
    ``r = v_x T`` both, so ``b_x = v_x T / (e^(wT) - 1)``. Sideways the step widths differ per side: the
    trailing foot closes the stance to ``W_t = max(2 d - |v_y| T, min_trailing_width)``, the foot leading
    in the direction of ``v_y`` opens it to ``W_t + 2 |v_y| T`` (a stride of ``2 v_y T``). With the
    symmetric widths ``2 d -+ |v_y| T`` (``min_trailing_width`` None or 0) the trailing foot lands
    ``|v_y| T`` nearer the stance foot, and a small DCM error crosses the legs; at ``v_y = 0`` both are
    ``2 d`` (when ``min_trailing_width <= 2 d``).

    Args:
        v_cmd_heading: (2,) commanded velocity in the heading frame [m/s].
        side: +1 when the foot being placed is on the left of the stance foot (heading frame), -1 right.
        half_width: half the nominal step width ``d`` [m].
        step_time: step duration ``T`` [s] > 0.
        omega: LIPM natural frequency ``w = sqrt(g / h)`` [1/s] > 0.
        min_trailing_width: lower bound of the trailing step width ``W_t`` [m] (None: 0).
    """
    vx, vy = float(v_cmd_heading[0]), float(v_cmd_heading[1])
    eT = float(np.exp(omega * step_time))
    w_trail = max(2.0 * half_width - abs(vy) * step_time, min_trailing_width or 0.0)
    w_lead = w_trail + 2.0 * abs(vy) * step_time
    w_this, w_other = (w_lead, w_trail) if side * vy > 0.0 else (w_trail, w_lead)
    # r_next = -side w_other, r_after = side w_this.
    b_y = side * (w_this - w_other * eT) / (eT * eT - 1.0)
    return np.array([vx * step_time / (eT - 1.0), b_y])


def periodic_step(
    v_cmd_heading: np.ndarray,
    side: float,
    half_width: float,
    step_time: float,
    min_trailing_width: float | None = None,
) -> np.ndarray:
    """(2,) step ``r = u - u_stance`` [m, heading frame] of the foot being placed in the periodic gait of
    :func:`dcm_step_offset` (the same step length ``v_x T`` and per-side widths): ``(v_x T, side W_this)``.

    Args: as :func:`dcm_step_offset`'s (``side``: +1 when the foot lands on the left of the stance foot).
    """
    vx, vy = float(v_cmd_heading[0]), float(v_cmd_heading[1])
    w_trail = max(2.0 * half_width - abs(vy) * step_time, min_trailing_width or 0.0)
    w_this = w_trail + 2.0 * abs(vy) * step_time if side * vy > 0.0 else w_trail
    return np.array([vx * step_time, side * w_this])


def dcm_step_adjustment(
    xi_rel: np.ndarray,
    b: np.ndarray,
    r_nominal: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    omega: float,
    t_nominal: float,
    t_min: float,
    gain: float = 1.0,
) -> tuple[np.ndarray, float]:
    """Step location and time from the DCM error (Englsberger et al. 2015; timing as Khadiv et al. 2016).

    On the LIPM pivoting on the stance foot the DCM relative to it grows as ``xi_rel e^(w t)``; landing the
    foot at ``xi_rel e^(w t) - b`` (``b``: the periodic gait's DCM offset, :func:`dcm_step_offset`) is
    deadbeat: the gait is periodic again from that touchdown on. The step taken is the nominal one plus
    ``gain`` times the DCM error ``e(t) = xi_rel e^(w t) - b - r_nominal``: ``r = r_nominal + gain e(t)``
    (``gain`` 1: deadbeat; below 1 the error left after the step, ``(1 - gain) e``, grows by ``e^(w T)``
    over the next step, so the error contracts by ``(1 - gain) e^(w T)`` per step). The touchdown time is
    the latest ``t`` in ``[t_min, t_nominal]`` whose step lies within ``[lower, upper]`` (the nominal one
    when it fits; a push makes the DCM diverge, and landing earlier lets the next step start before it
    has run past the step bounds); when none fits, the time of the smallest bound violation (summed
    over both axes), the later one on a tie. The step is then clipped to the bounds.

    Args:
        xi_rel: (2,) DCM relative to the stance foot now [m], heading frame.
        b: (2,) DCM offset of the periodic gait at touchdown [m]. r_nominal: (2,) nominal step [m].
        lower, upper: (2,) bounds of the step relative to the stance foot [m], ``lower <= upper``.
        omega: LIPM natural frequency [1/s] > 0.
        t_nominal: the scheduled time to touchdown [s] >= 0. t_min: the earliest [s], ``<= t_nominal``.
        gain: fraction of the DCM error the step corrects, in (0, 1].

    Returns:
        ``(r, t)``: the (2,) step [m] within the bounds and the time to touchdown [s].
    """
    xi_rel, b, r_nom = (np.asarray(a, dtype=float) for a in (xi_rel, b, r_nominal))
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    t_min = min(t_min, t_nominal)
    tau_lo, tau_hi = float(np.exp(omega * t_min)), float(np.exp(omega * t_nominal))
    # r(tau) = r_nom + gain (xi_rel tau - b - r_nom) = c0 + c1 tau, affine per axis in tau = e^(w t).
    c1 = gain * xi_rel
    c0 = r_nom - gain * (b + r_nom)

    def violation(tau: float) -> float:
        r = c0 + c1 * tau
        return float(np.sum(np.maximum(lower - r, 0.0) + np.maximum(r - upper, 0.0)))

    # The violation is convex and piecewise linear in tau: its minimum over [tau_lo, tau_hi] lies at an end
    # or where an axis meets a bound; among the minima the latest touchdown (largest tau).
    candidates = [tau_hi, tau_lo]
    for k in range(2):
        if c1[k] != 0.0:
            for bound in (lower[k], upper[k]):
                tau = (bound - c0[k]) / c1[k]
                if tau_lo < tau < tau_hi:
                    candidates.append(float(tau))
    best = min(candidates, key=lambda tau: (round(violation(tau), 9), -tau))  # 1 nm: round-off at a bound
    r = np.clip(c0 + c1 * best, lower, upper)
    return r, float(np.log(best) / omega)


def hip_positions_world(p_base_world: np.ndarray, yaw: float, p_hip_base: np.ndarray) -> np.ndarray:
    """(n_feet, 3) world positions of hip points fixed in the yaw-aligned base frame.

    Args:
        p_base_world: (3,) base position [m].
        yaw: base yaw [rad]; roll and pitch are ignored so the points stay above the feet on a tilt.
        p_hip_base: (n_feet, 3) points in the base frame, e.g. :func:`foot_offsets_base` [m].
    """
    R = rot_z(yaw)
    return np.asarray(p_base_world) + np.asarray(p_hip_base) @ R.T


def foot_offsets_base(robot: Robot) -> np.ndarray:
    """(n_feet, 3) nominal stance point of each foot in the base frame [m].

    Mean of each foot's contact points at ``robot.q_nominal`` (whose base orientation is the
    identity): the natural "hip" for :func:`raibert_footholds`, wider than the hip joints of the Go2.
    """
    p_contact_world = robot.contact_positions(robot.q_nominal)
    n_feet = len(robot.config.feet)
    idx = np.asarray(robot.contact_foot_index)
    p_foot = np.array([p_contact_world[idx == i].mean(axis=0) for i in range(n_feet)])
    return p_foot - robot.q_nominal[:3]


def contact_offsets_foot(robot: Robot) -> np.ndarray:
    """(nc, 3) each contact point relative to its foot's reference point, at the nominal pose [m].

    In the yaw-aligned frame of the base (zeros for one-point feet such as the Go2's).
    """
    p_contact_world = robot.contact_positions(robot.q_nominal)
    idx = np.asarray(robot.contact_foot_index)
    p_foot = foot_offsets_base(robot) + robot.q_nominal[:3]
    return p_contact_world - p_foot[idx]


def footholds_to_contacts(
    p_foothold_world: np.ndarray, yaw: float | np.ndarray, contact_foot_index: np.ndarray, p_contact_foot: np.ndarray
) -> np.ndarray:
    """Contact-point positions [m] of feet placed at the footholds, with the foot yawed by ``yaw``.

    Args:
        p_foothold_world: (n_feet, 3) or (..., n_feet, 3) foot reference points [m].
        yaw: foot yaw [rad], scalar or broadcastable to the leading dimensions.
        contact_foot_index: (nc,) foot of each contact point.
        p_contact_foot: (nc, 3) from :func:`contact_offsets_foot`.

    Returns:
        (nc, 3) or (..., nc, 3) world positions.
    """
    p_foothold_world = np.asarray(p_foothold_world, dtype=float)
    R = rot_z(np.asarray(yaw, dtype=float))  # (..., 3, 3)
    offsets = np.einsum("...ij,cj->...ci", R, p_contact_foot)
    return p_foothold_world[..., contact_foot_index, :] + offsets


def foothold_height(robot: Robot, ground_height: float = 0.0) -> float:
    """Height [m] of a foot's reference point when it stands on ground at ``ground_height``."""
    return ground_height + (robot.config.foot_radius if robot.config.foot_geom == "sphere" else 0.0)


def lever_arm_positions(
    p_contact_now_world: np.ndarray, p_contact_next_world: np.ndarray, contact_plan: np.ndarray
) -> np.ndarray:
    """(N, nc, 3) contact positions over the MPC horizon, for ``ConvexMPC.solve``'s lever arms.

    A contact stays where it is now until its first touchdown within the horizon (a swing-to-stance
    switch in ``contact_plan``), and is at its planned position from that step on.

    Args:
        p_contact_now_world: (nc, 3) current contact positions [m].
        p_contact_next_world: (nc, 3) contact positions at the next touchdown [m], e.g.
            ``footholds_to_contacts(raibert_footholds(...), ...)``.
        contact_plan: (N, nc) bool stance flags.
    """
    plan = np.asarray(contact_plan, dtype=bool)
    touchdown = np.zeros_like(plan)
    touchdown[1:] = plan[1:] & ~plan[:-1]
    after = np.cumsum(touchdown, axis=0) > 0  # (N, nc): at or after the first touchdown
    return np.where(after[..., None], p_contact_next_world[None], p_contact_now_world[None])
