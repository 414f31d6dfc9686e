"""G1 humanoid walks forward under the classical controller (convex MPC on sole corners + QP WBC).

python examples/g1_walk.py [--vx 0.3] [--duration 10] [--video g1_walk.mp4]
Same controller as the Go2's; the G1 data (capture-point footholds, upper-body posture weights, MPC
weights, a 0.7 s walk) is in wbc.classical.default_classical_config.
"""

import argparse

import numpy as np

from robots import load_robot
from robots.metrics import compute_metrics
from robots.sim import Perturbations, Simulator, constant_command
from wbc import ClassicalController


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--vx", type=float, default=0.3, help="forward velocity command [m/s]")
    parser.add_argument("--duration", type=float, default=10.0, help="simulated time [s]")
    parser.add_argument("--video", help="write an MP4 of the run")
    args = parser.parse_args()

    robot = load_robot("g1")
    controller = ClassicalController(robot, gait="walk")
    sim = Simulator(robot, controller, Perturbations(), command=constant_command(args.vx, 0.0, 0.0))
    recorder = None
    if args.video:
        from robots.render import VideoRecorder

        recorder = VideoRecorder(robot, sim.model, args.video)
    log = sim.run(args.duration, on_frame=recorder, frame_every=recorder.frame_every(robot.dt) if recorder else 0)
    if recorder:
        recorder.write()
    metrics = compute_metrics(log, qp_failures=controller.info()["qp_failures"])
    fall = f"fell at {sim.fall_time_s:.2f} s" if sim.fell else "stayed up"
    print(f"{fall}  distance: {np.linalg.norm(log.p_base_world[-1, :2]):.2f} m")
    for name in ("vx_rmse", "yaw_rate_rmse", "base_height_mean", "control_ms_median", "qp_failures"):
        print(f"{name:18s} {metrics[name]}")


if __name__ == "__main__":
    main()
