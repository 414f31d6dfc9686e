"""Robot descriptions as data: one :class:`RobotConfig` dataclass, one instance per robot.

Everything the model gives (masses, inertias, limits, frame placements) is read from the URDF by
:mod:`robots.model`; a config only holds what the URDF cannot give: which URDF, the contact
geometry chosen for control, the nominal standing pose, default PD gains and fall thresholds. What the
layers above tune per robot (controller, RL and scenario defaults) is in :mod:`robots.profiles`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

__all__ = ["ROBOTS", "ContactPoint", "RobotConfig", "available_robots", "erd_share_dir", "get_config"]


def erd_share_dir() -> Path:
    """Folder that holds example-robot-data's ``robots/`` tree (a data-only cmeel package)."""
    import sysconfig

    candidates = [Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share" / "example-robot-data"]
    for c in candidates:
        if (c / "robots").is_dir():
            return c
    raise FileNotFoundError(
        "example-robot-data is not installed (looked in "
        + ", ".join(str(c) for c in candidates)
        + "); run `make install`"
    )


@dataclass(frozen=True)
class ContactPoint:
    """A point of a foot that may touch the ground.

    Attributes:
        name: frame name added to the Pinocchio model and site name in the MuJoCo scene.
        parent_link: URDF link the point is rigidly attached to.
        p_point_link: (3,) position of the point in the parent link frame [m].
        foot: name of the foot the point belongs to (points of one foot share a contact flag).
    """

    name: str
    parent_link: str
    p_point_link: tuple[float, float, float]
    foot: str


@dataclass(frozen=True)
class RobotConfig:
    """Robot-specific data, validated at construction.

    Attributes:
        name: registry name (``"go2"``, ``"g1"``).
        urdf_relpath: URDF path relative to example-robot-data's share folder.
        base_link: URDF root link (gets the free joint).
        feet: foot names in controller order.
        foot_links: URDF link of each foot, same order as ``feet``.
        contact_points: points used as point contacts by the controllers (Go2: one per foot at the
            foot-sphere centre; G1: four sole corners per foot).
        foot_geom: ``"sphere"`` (radius ``foot_radius`` around each contact point) or
            ``"corner_spheres"`` (spheres of ``foot_radius`` whose bottom is the contact point).
        foot_radius: radius of the collision spheres of the feet [m].
        hip_links: one link per foot whose origin is used as the hip for footstep planning.
        nominal_joint_pos: joint name -> angle [rad] for the standing pose (missing joints: 0).
        kp, kd: regex on joint name -> default PD gain [N m/rad], [N m s/rad]; first match wins.
        armature: regex on joint name -> rotor armature [kg m^2], put in both MuJoCo and Pinocchio.
        joint_damping: viscous joint damping in MuJoCo [N m s/rad] (not modelled by the controllers).
        friction: floor sliding friction coefficient (scaled by the friction perturbation).
        fall_height: base height below which the robot counts as fallen [m].
        fall_tilt: base tilt (angle between body z and world z) above which it counts as fallen [rad].
        imu_link: link carrying the IMU sensors.
        link_mass_scale: regex on URDF link name -> factor on that link's mass and inertia (same CoM),
            applied to the URDF before both models are built (robot variants: a heavier base); first
            match wins, links that match nothing keep their inertials.
    """

    name: str
    urdf_relpath: str
    base_link: str
    feet: tuple[str, ...]
    foot_links: tuple[str, ...]
    contact_points: tuple[ContactPoint, ...]
    foot_geom: str
    foot_radius: float
    hip_links: tuple[str, ...]
    nominal_joint_pos: dict[str, float]
    kp: tuple[tuple[str, float], ...]
    kd: tuple[tuple[str, float], ...]
    armature: tuple[tuple[str, float], ...] = ()
    joint_damping: float = 0.0
    friction: float = 1.0
    fall_height: float = 0.15
    fall_tilt: float = 1.0
    imu_link: str = ""
    description: str = ""
    link_mass_scale: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        if len(self.feet) != len(self.foot_links) or len(self.feet) != len(self.hip_links):
            raise ValueError(f"{self.name}: feet, foot_links and hip_links must have the same length")
        unknown = {c.foot for c in self.contact_points} - set(self.feet)
        if unknown:
            raise ValueError(f"{self.name}: contact points reference unknown feet {sorted(unknown)}")
        if self.foot_geom not in ("sphere", "corner_spheres"):
            raise ValueError(f"{self.name}: foot_geom must be 'sphere' or 'corner_spheres', got {self.foot_geom!r}")
        if self.foot_radius <= 0.0 or self.friction <= 0.0:
            raise ValueError(f"{self.name}: foot_radius and friction must be positive")
        if any(not s > 0.0 for _, s in self.link_mass_scale):
            raise ValueError(f"{self.name}: link_mass_scale factors must be positive, got {self.link_mass_scale}")

    @property
    def urdf_path(self) -> Path:
        return erd_share_dir() / self.urdf_relpath

    def gain_for(self, table: tuple[tuple[str, float], ...], joint: str, default: float | None = None) -> float:
        """Value of the first regex in ``table`` that matches ``joint``."""
        for pattern, value in table:
            if re.fullmatch(pattern, joint):
                return float(value)
        if default is None:
            raise KeyError(f"{self.name}: no entry matches joint {joint!r}")
        return default

    def contact_points_of(self, foot: str) -> tuple[ContactPoint, ...]:
        return tuple(c for c in self.contact_points if c.foot == foot)


_GO2_LEGS = ("FL", "FR", "RL", "RR")

GO2 = RobotConfig(
    name="go2",
    description="Unitree Go2 quadruped (example-robot-data go2.urdf), 12 DoF",
    urdf_relpath="robots/go2_description/urdf/go2.urdf",
    base_link="base",
    feet=_GO2_LEGS,
    foot_links=tuple(f"{leg}_foot" for leg in _GO2_LEGS),
    # The URDF foot frame is the centre of the foot ball; the sphere touches the ground 0.022 m below.
    contact_points=tuple(ContactPoint(f"{leg}_contact", f"{leg}_foot", (0.0, 0.0, 0.0), leg) for leg in _GO2_LEGS),
    foot_geom="sphere",
    foot_radius=0.022,
    hip_links=tuple(f"{leg}_thigh" for leg in _GO2_LEGS),
    # The SRDF "standing" group state.
    nominal_joint_pos={
        **{f"{leg}_hip_joint": (0.068 if leg[1] == "L" else -0.068) for leg in _GO2_LEGS},
        **{f"{leg}_thigh_joint": 0.785 for leg in _GO2_LEGS},
        **{f"{leg}_calf_joint": -1.44 for leg in _GO2_LEGS},
    },
    kp=((r".*", 40.0),),
    kd=((r".*", 1.0),),
    # Reflected rotor inertia of the Go2 actuators (as in Unitree's MJCF); the URDF models the rotors
    # only as fixed masses.
    armature=((r".*", 0.01),),
    joint_damping=0.0,
    friction=0.8,
    fall_height=0.15,
    fall_tilt=1.0,
    imu_link="imu",
)


def _g1_sole_corners() -> tuple[ContactPoint, ...]:
    # The URDF's four 5 mm collision spheres per ankle_roll link sit at z = -0.03: their bottoms, at
    # z = -0.035, are the sole corners.
    corners = {"fl": (0.12, 0.03), "fr": (0.12, -0.03), "rl": (-0.05, 0.025), "rr": (-0.05, -0.025)}
    pts = []
    for side in ("left", "right"):
        for tag, (x, y) in corners.items():
            pts.append(ContactPoint(f"{side}_sole_{tag}", f"{side}_ankle_roll_link", (x, y, -0.035), side))
    return tuple(pts)


G1 = RobotConfig(
    name="g1",
    description="Unitree G1 humanoid (example-robot-data g1_29dof_rev_1_0.urdf), 29 DoF",
    urdf_relpath="robots/g1_description/urdf/g1_29dof_rev_1_0.urdf",
    base_link="pelvis",
    feet=("left", "right"),
    foot_links=("left_ankle_roll_link", "right_ankle_roll_link"),
    contact_points=_g1_sole_corners(),
    foot_geom="corner_spheres",
    foot_radius=0.005,
    hip_links=("left_hip_pitch_link", "right_hip_pitch_link"),
    # Knees slightly bent (unitree_rl_gym's default pose); arms relaxed along the body.
    nominal_joint_pos={
        "left_hip_pitch_joint": -0.1,
        "right_hip_pitch_joint": -0.1,
        "left_knee_joint": 0.3,
        "right_knee_joint": 0.3,
        "left_ankle_pitch_joint": -0.2,
        "right_ankle_pitch_joint": -0.2,
        "left_shoulder_roll_joint": 0.2,
        "right_shoulder_roll_joint": -0.2,
        "left_elbow_joint": 0.9,
        "right_elbow_joint": 0.9,
    },
    kp=(
        (r".*_(hip|knee)_.*", 150.0),
        (r".*_ankle_.*", 40.0),
        (r"waist_.*", 150.0),
        (r".*_wrist_(pitch|yaw)_joint", 10.0),
        (r".*", 40.0),
    ),
    kd=(
        (r".*_(hip|knee)_.*", 4.0),
        (r".*_ankle_.*", 2.0),
        (r"waist_.*", 4.0),
        (r".*_wrist_(pitch|yaw)_joint", 0.5),
        (r".*", 1.0),
    ),
    armature=(
        (r".*_(hip|knee)_.*", 0.025),
        (r"waist_yaw_joint", 0.025),
        (r".*_wrist_(pitch|yaw)_joint", 0.005),
        (r".*", 0.01),
    ),
    joint_damping=0.0,
    friction=0.8,
    fall_height=0.45,
    fall_tilt=0.8,
    imu_link="pelvis",
)

#: name -> config; :func:`robots.profiles.register_profile` adds robots (with their profile) at runtime.
ROBOTS: dict[str, RobotConfig] = {c.name: c for c in (GO2, G1)}


def available_robots() -> list[str]:
    return sorted(ROBOTS)


def get_config(name: str) -> RobotConfig:
    """Config of a registered robot; an unknown name raises a ValueError listing the robots."""
    key = str(name).lower()
    if key not in ROBOTS:
        raise ValueError(f"unknown robot {name!r}; available robots: {', '.join(available_robots())}")
    return ROBOTS[key]
