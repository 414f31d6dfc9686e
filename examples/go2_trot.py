"""Go2 trots forward, sideways and turns under the classical controller (convex MPC + QP WBC).

python examples/go2_trot.py [--video go2_trot.mp4]
"""

import argparse

import numpy as np

from robots import load_robot
from robots.metrics import compute_metrics
from robots.sim import Perturbations, Push, Simulator
from wbc import ClassicalController


def command_schedule(t: float) -> np.ndarray:
    """(vx [m/s], vy [m/s], yaw_rate [rad/s]) in the heading frame."""
    if t < 1.0:
        return np.zeros(3)
    if t < 6.0:
        return np.array([0.5, 0.0, 0.0])
    if t < 9.0:
        return np.array([0.0, 0.3, 0.0])
    if t < 12.0:
        return np.array([0.3, 0.0, 0.8])
    return np.zeros(3)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--video", help="write an MP4 of the run")
    args = parser.parse_args()

    robot = load_robot("go2")
    controller = ClassicalController(robot, gait="trot")
    push = Push(start_s=4.0, duration_s=0.2, force=(0.0, 40.0, 0.0))  # lateral, heading frame
    sim = Simulator(robot, controller, Perturbations(pushes=(push,)), command=command_schedule)
    recorder = None
    if args.video:
        from robots.render import VideoRecorder

        recorder = VideoRecorder(robot, sim.model, args.video)
    log = sim.run(14.0, on_frame=recorder, frame_every=recorder.frame_every(robot.dt) if recorder else 0)
    if recorder:
        recorder.write()
    metrics = compute_metrics(log, qp_failures=controller.info()["qp_failures"])
    print(f"fell: {sim.fell}  distance: {np.linalg.norm(log.p_base_world[-1, :2]):.2f} m")
    for name in ("lin_vel_rmse", "yaw_rate_rmse", "cost_of_transport", "control_ms_median", "qp_failures"):
        print(f"{name:18s} {metrics[name]}")


if __name__ == "__main__":
    main()
