"""Left-right (sagittal-plane) mirror symmetry of a robot model.

The reflection ``S = diag(1, -1, 1)`` about the world x-z plane maps a state of the robot on a flat
floor to another valid state: the base rotation ``R`` becomes ``S R S`` (the heading ``psi`` becomes
``-psi``). A polar vector (position, linear velocity, force) in the world, heading or base frame
becomes ``S v``; a pseudovector (angular velocity, rotation axis) becomes ``-S w = (-wx, wy, -wz)``.

A joint maps to its mirror twin (``FL_hip_joint`` <-> ``FR_hip_joint``, ``left_knee_joint`` <->
``right_knee_joint``, ``waist_yaw_joint`` to itself), with a sign: +1 when the mirrored joint axis
equals the twin's axis (pitch joints), -1 when it is opposite (roll and yaw joints). The signs are
read from the model's joint axes at the URDF zero pose, not assumed, and the nominal pose, contact
points and feet are checked to be symmetric: a model that is not raises ``ValueError``.

Convention of every map: ``mirrored[..., i] = sign[i] * original[..., perm[i]]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from robots.model import Robot

__all__ = ["POLAR_SIGN", "PSEUDO_SIGN", "SagittalMirror", "sagittal_mirror", "twin_name"]

POLAR_SIGN = np.array([1.0, -1.0, 1.0])
PSEUDO_SIGN = np.array([-1.0, 1.0, -1.0])
POLAR_SIGN.flags.writeable = False
PSEUDO_SIGN.flags.writeable = False

# Name tokens swapped by the mirror (the underscore-separated tokens of joint names).
_TWIN_TOKENS = {"left": "right", "FL": "FR", "RL": "RR", "fl": "fr", "rl": "rr"}
_TWIN_TOKENS.update({v: k for k, v in list(_TWIN_TOKENS.items())})


def twin_name(name: str) -> str:
    """The mirror twin of a joint name (itself when it holds no left/right token)."""
    return "_".join(_TWIN_TOKENS.get(tok, tok) for tok in name.split("_"))


@dataclass(frozen=True)
class SagittalMirror:
    """Index maps and signs of the left-right mirror of one robot.

    Attributes:
        joint_perm, joint_sign: (nj,) for joint-space vectors (positions, velocities, torques).
        foot_perm: (nf,) for per-foot vectors (``RobotConfig.feet`` order).
        contact_perm: (nc,) for per-contact-point vectors (``Robot.contact_names`` order).
    """

    joint_perm: np.ndarray
    joint_sign: np.ndarray
    foot_perm: np.ndarray
    contact_perm: np.ndarray

    def joints(self, x: np.ndarray) -> np.ndarray:
        """Mirror (..., nj) joint-space values."""
        return np.asarray(x)[..., self.joint_perm] * self.joint_sign

    def feet(self, x: np.ndarray) -> np.ndarray:
        """Mirror (..., nf) per-foot values."""
        return np.asarray(x)[..., self.foot_perm]

    def contacts(self, x: np.ndarray) -> np.ndarray:
        """Mirror (..., nc) per-contact-point values."""
        return np.asarray(x)[..., self.contact_perm]

    def configuration(self, q: np.ndarray) -> np.ndarray:
        """Mirror a (nq,) Pinocchio configuration about the world x-z plane.

        Base position ``(x, y, z) -> (x, -y, z)``; base rotation ``R -> S R S`` (quaternion
        ``(x, y, z, w) -> (-x, y, -z, w)``); joints by :meth:`joints`.
        """
        q = np.asarray(q, dtype=float)
        out = q.copy()
        out[:3] = POLAR_SIGN * q[:3]
        out[3:6] = PSEUDO_SIGN * q[3:6]
        out[7:] = self.joints(q[7:])
        return out

    def velocity(self, v: np.ndarray) -> np.ndarray:
        """Mirror a (nv,) Pinocchio velocity (free-flyer part in the base frame, which the mirror maps to the
        mirrored base frame): linear ``S v``, angular ``-S w``, joints by :meth:`joints`."""
        v = np.asarray(v, dtype=float)
        out = v.copy()
        out[:3] = POLAR_SIGN * v[:3]
        out[3:6] = PSEUDO_SIGN * v[3:6]
        out[6:] = self.joints(v[6:])
        return out


def _match(points: np.ndarray, what: str, names: tuple[str, ...], tol: float) -> np.ndarray:
    """perm with ``points[perm[i]]`` = the reflection of ``points[i]`` (and so a permutation)."""
    reflected = points * POLAR_SIGN
    d = np.linalg.norm(points[None, :, :] - reflected[:, None, :], axis=2)
    perm = np.argmin(d, axis=1)
    bad = [names[i] for i in range(len(points)) if d[i, perm[i]] > tol]
    if bad or len(set(perm.tolist())) != len(perm):
        raise ValueError(f"the {what} are not left-right symmetric (no mirror twin within {tol} m for {bad})")
    return perm


def sagittal_mirror(robot: Robot, tol_m: float = 5e-3, tol_rad: float = 1e-3) -> SagittalMirror:
    """The left-right mirror maps of ``robot``, checked against its model at the nominal pose.

    Args:
        robot: the robot. tol_m: position tolerance of the symmetry checks [m]. tol_rad: tolerance
            on the nominal joint angles and on the joint-axis alignment.

    Raises:
        ValueError: a joint has no twin, the axes or the nominal pose are not mirror-symmetric, or a
            foot or contact point has no mirror image.
    """
    model = robot.model
    if model.nq != model.nv + 1 or any(model.joints[j].nv != 1 for j in range(2, model.njoints)):
        raise ValueError(f"{robot.config.name}: the mirror needs a free-flyer base and 1-DoF joints")
    names = robot.joint_names
    index = {n: i for i, n in enumerate(names)}
    missing = [n for n in names if twin_name(n) not in index]
    if missing:
        raise ValueError(f"{robot.config.name}: no mirror twin for joints {missing}")
    perm = np.array([index[twin_name(n)] for n in names])

    # Joint axes in the world frame at the URDF zero pose, base at the origin with identity orientation.
    q = pin.neutral(model)
    data = model.createData()
    pin.computeJointJacobians(model, data, q)
    axes, origins = [], []
    for n in names:
        jid = model.getJointId(n)
        col = model.joints[jid].idx_v
        axes.append(pin.getJointJacobian(model, data, jid, pin.ReferenceFrame.WORLD)[3:, col])
        origins.append(data.oMi[jid].translation.copy())
    axes, origins = np.array(axes), np.array(origins)
    mirrored_axes = PSEUDO_SIGN * axes[perm]
    sign = np.sign(np.einsum("ij,ij->i", axes, mirrored_axes))
    # |a_i - sign_i * (-S a_twin)| is the misalignment angle for unit axes.
    misalignment = np.linalg.norm(axes - sign[:, None] * mirrored_axes, axis=1)
    bad_axes = [names[i] for i in range(len(names)) if misalignment[i] > tol_rad]
    bad_origin = [
        n for n, p, pm in zip(names, origins, origins[perm], strict=True) if np.linalg.norm(p - POLAR_SIGN * pm) > tol_m
    ]
    if bad_axes or bad_origin:
        raise ValueError(
            f"{robot.config.name}: joints not mirror-symmetric (axes: {bad_axes}, positions: {bad_origin})"
        )
    q_nom = robot.q_joints_nominal
    asym = [names[i] for i in range(len(names)) if abs(q_nom[i] - sign[i] * q_nom[perm[i]]) > tol_rad]
    if asym:
        raise ValueError(f"{robot.config.name}: the nominal pose is not mirror-symmetric at joints {asym}")

    q[7:] = q_nom
    pin.framesForwardKinematics(model, data, q)
    feet = np.array([data.oMf[f].translation for f in robot.foot_frame_ids])
    contacts = np.array([data.oMf[f].translation for f in robot.contact_frame_ids])
    return SagittalMirror(
        joint_perm=perm,
        joint_sign=sign,
        foot_perm=_match(feet, "feet", robot.config.feet, tol_m),
        contact_perm=_match(contacts, "contact points", robot.contact_names, tol_m),
    )
