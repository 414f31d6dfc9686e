"""How well ``hwbc identify`` recovers known joint friction: per robot, the range over joints of the
fitted damping and dry friction, the worst armature error, and the fit of the nominal robot.

    python benchmarks/identify_accuracy.py   (docs/results/plant_realism.md, "Identification")
"""

from __future__ import annotations

from hwbc.identify import identify_joint_friction
from robots import load_robot
from robots.plant import Perturbations

#: (robot, plant damping [N m s/rad]); friction loss 0.3 N m and armature x1.5 on every joint.
CASES = (("go2", 2.0), ("g1", 1.0))


def main() -> None:
    for name, damping in CASES:
        fit = identify_joint_friction(
            name, Perturbations(joint_damping=damping, joint_friction=0.3, armature_scale=1.5)
        )
        joints = fit["joints"]
        armature0 = load_robot(name).model.armature[6:]
        arm_err = max(abs(j["armature"] / (1.5 * a) - 1.0) for j, a in zip(joints, armature0, strict=True))
        d = [j["damping"] for j in joints]
        f = [j["coulomb"] for j in joints]
        low = min(joints, key=lambda j: j["coulomb"])["name"]
        nominal = identify_joint_friction(name)
        zero = max(abs(j["damping"]) + abs(j["coulomb"]) for j in nominal["joints"])
        print(
            f"{name}: true D {damping} F 0.3 -> D {min(d):.4f}-{max(d):.4f}, F {min(f):.4f}-{max(f):.4f} "
            f"(lowest {low}), armature max rel. error {arm_err:.4f}; nominal robot max |D|+|F| {zero:.1e}"
        )


if __name__ == "__main__":
    main()
