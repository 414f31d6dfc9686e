"""Classical controller on plants with joint friction it is not told about: candidate mechanisms.

    python benchmarks/friction_robustness.py CANDIDATE [RUN ...]

CANDIDATE: ``none`` (no friction observer: ``hwbc run --no-friction-observer``), ``observer`` (the
ungated observer: ``gate_open`` 0), ``observer_gate`` (the default: the observer with its gate, as the
Go2 and G1 profiles ship it), ``observer_vmin`` (the same with ``min_speed`` 0.5 rad/s),
``observer_slow`` (and forgetting 0.9995), ungated, ``nominal`` (no observer, a profile-style nominal model D 1
N m s/rad, F 0.2 N m fed forward), ``kd`` (no observer, stance/swing kd 3 N m s/rad).
RUN: names below (default all). Prints one JSON line per run (seed 0, metrics skip the first 2 s).
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace

from hwbc.runner import CONTROLLERS, EpisodeSpec, run_episode
from robots.plant import Push
from robots.sim import Perturbations, constant_command
from wbc import ClassicalController
from wbc.classical import JointFrictionModel
from wbc.friction import FrictionObserverConfig
from wbc.search_space import classical_config

OFF = FrictionObserverConfig(enabled=False)
CANDIDATES = {
    "none": {"friction_observer": OFF},
    "observer": {"friction_observer": FrictionObserverConfig(enabled=True, gate_open=0.0, gate_close=0.0)},
    "observer_vmin": {
        "friction_observer": FrictionObserverConfig(enabled=True, min_speed=0.5, gate_open=0.0, gate_close=0.0)
    },
    "observer_slow": {
        "friction_observer": FrictionObserverConfig(
            enabled=True, forgetting=0.9995, min_speed=0.5, gate_open=0.0, gate_close=0.0
        )
    },
    "observer_gate": {"friction_observer": FrictionObserverConfig(enabled=True)},  # the default (profiles)
    "nominal": {"friction_observer": OFF, "friction_compensation": JointFrictionModel(damping=1.0, coulomb=0.2)},
    "kd": {"friction_observer": OFF, "kd_stance": 3.0, "kd_swing": 3.0},
}

PUSH = {"pushes": (Push(5.0, 0.2, (0.0, 40.0, 0.0)),)}
RUNS = {
    f"{robot}_v{vx}_D{d}_F{f}": (robot, "classical", vx, dur, {"joint_damping": d, "joint_friction": f})
    for robot, vx, dur, pairs in (
        ("go2", 0.5, 20.0, ((0.0, 0.0), (1.0, 0.2), (2.0, 0.3))),
        ("go2", 1.0, 10.0, ((0.0, 0.0), (1.0, 0.2), (2.0, 0.3))),
        ("g1", 0.3, 20.0, ((0.0, 0.0), (1.0, 0.3))),
    )
    for d, f in pairs
}
RUNS["go2_v0.5_push40"] = ("go2", "classical", 0.5, 20.0, PUSH)
RUNS["go2_v0.5_noise1"] = ("go2", "classical", 0.5, 10.0, {"obs_noise": 1.0})
RUNS["go2_v0.5_latency20"] = ("go2", "classical", 0.5, 10.0, {"latency_s": 0.02})
RUNS["g1_v0.3_push100"] = ("g1", "classical", 0.3, 20.0, {"pushes": (Push(5.0, 0.2, (0.0, 100.0, 0.0)),)})
RUNS["go2_hybrid_v0.5_D0_F0"] = ("go2", "hybrid", 0.5, 20.0, {})
RUNS["go2_hybrid_v1.0_D0_F0"] = ("go2", "hybrid", 1.0, 10.0, {})
RUNS["go2_hybrid_v0.5_D2_F0.3"] = ("go2", "hybrid", 0.5, 20.0, {"joint_damping": 2.0, "joint_friction": 0.3})
RUNS["go2_hybrid_v1.0_D2_F0.3"] = ("go2", "hybrid", 1.0, 10.0, {"joint_damping": 2.0, "joint_friction": 0.3})


def main() -> None:
    candidate, names = sys.argv[1], sys.argv[2:] or list(RUNS)
    overrides = CANDIDATES[candidate]

    def classical(robot, gait=None, **_):
        # The ``classical`` controller's config (shipped tuned parameters where they are the default).
        return ClassicalController(robot, config=replace(classical_config(robot, gait=gait), **overrides))

    # The hybrid policy builds its classical base through wbc.default_classical_config (imported at call
    # time): patch it for the candidate.
    import wbc
    import wbc.classical as wc

    base = wc.default_classical_config

    def patched(robot, gait=None, **kw):
        return base(robot, gait, **{**overrides, **kw})

    if overrides:
        CONTROLLERS["classical"] = classical
        wbc.default_classical_config = wc.default_classical_config = patched
    for name in names:
        robot, controller, vx, duration, pert = RUNS[name]
        spec = EpisodeSpec(
            robot=robot,
            controller=controller,
            duration_s=duration,
            command=constant_command(vx),
            perturbations=Perturbations(**pert),
        )
        r = run_episode(spec)
        m = r["metrics"]
        row = {
            "candidate": candidate,
            "run": name,
            "fell": r["fell"],
            "fall_t": r["fall_time_s"],
            **{k: m.get(k) for k in ("vx_rmse", "lin_vel_rmse", "yaw_rate_rmse", "torque_rms", "qp_failures")},
            "info": {k: v for k, v in r["controller_info"].items() if k.startswith("friction")},
        }
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
