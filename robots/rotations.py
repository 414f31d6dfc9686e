"""Rotation conventions, written once (Pinocchio does the quaternion algebra).

* MuJoCo stores a base quaternion as ``wxyz``, Pinocchio as ``xyzw`` (``q[3:7]`` of a free-flyer
  configuration): :func:`quat_wxyz_to_xyzw` / :func:`quat_xyzw_to_wxyz` convert.
* :func:`R_world_base_of` is the base rotation of a Pinocchio configuration (``pin.XYZQUATToSE3``).
* Yaw is the heading of the body x axis in the world: ``atan2(R[1, 0], R[0, 0])`` (the Z of ZYX Euler
  angles); :func:`rot_z` is the rotation about world z by a yaw.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

__all__ = ["R_world_base_of", "quat_wxyz_to_xyzw", "quat_xyzw_to_wxyz", "rot_z", "yaw_of", "yaw_of_quat_wxyz"]


def quat_wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """(4,) MuJoCo quaternion ``(w, x, y, z)`` -> Pinocchio/Eigen coefficients ``(x, y, z, w)``."""
    return np.array([q[1], q[2], q[3], q[0]])


def quat_xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    """(4,) Pinocchio/Eigen coefficients ``(x, y, z, w)`` -> MuJoCo quaternion ``(w, x, y, z)``."""
    return np.array([q[3], q[0], q[1], q[2]])


def R_world_base_of(q: np.ndarray) -> np.ndarray:
    """(3, 3) base-to-world rotation of a free-flyer Pinocchio configuration ``q`` (nq,) (or its first 7)."""
    # Pinocchio hands back a column-major view; a C-ordered copy keeps later products bit-identical to
    # those with ``pin.Quaternion(...).toRotationMatrix()`` (numpy's matmul rounds by memory layout).
    return np.ascontiguousarray(pin.XYZQUATToSE3(np.asarray(q[:7], dtype=float)).rotation)


def yaw_of(R: np.ndarray) -> float:
    """Yaw [rad] of a (3, 3) rotation: heading of its x axis in the world xy plane."""
    return float(np.arctan2(R[1, 0], R[0, 0]))


def yaw_of_quat_wxyz(quat_wxyz: np.ndarray) -> float:
    """Yaw [rad] of a (4,) MuJoCo quaternion ``(w, x, y, z)``: the same heading as :func:`yaw_of` of its
    rotation matrix, computed from the quaternion directly (the plant's per-step push frame and log)."""
    w, x, y, z = quat_wxyz
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def rot_z(yaw: float | np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation(s) about world z by ``yaw`` [rad] (a float or an array of yaws)."""
    if isinstance(yaw, float) or np.ndim(yaw) == 0:  # the MPC's hot path: ~5x faster than the stacked form
        c, s = math.cos(float(yaw)), math.sin(float(yaw))
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    c, s = np.cos(yaw), np.sin(yaw)
    z, o = np.zeros_like(c), np.ones_like(c)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)
