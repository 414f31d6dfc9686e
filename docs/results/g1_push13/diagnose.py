"""Diagnose the G1 classical walk's falls in the compare `push` and `latency` scenarios (issue 15).

Runs one compare episode (estimated state, realistic sensors, as `hwbc compare`) with the classical
controller's internals recorded every control period (4 ms): the DCM error of config.push_recovery's gate,
whether the recovery is on, the gait clock rate, the footholds (world) and the step relative to the stance
foot, the WBC's success/relaxed flags, the true contact forces per foot (MuJoCo, normal and tangential),
the base state (truth) and the estimator's velocity. Saves an .npz per episode and prints a summary of the
last 1.5 s before the fall.

    OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 PYTHONPATH=$PWD nice -n 5 /work/main/.venv/bin/python \
        docs/results/g1_push13/diagnose.py push 0 [--out DIR] [--opt key=value ...]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import mujoco
import numpy as np

import hwbc.runner as runner
from hwbc.compare import EpisodeJob, run_job
from hwbc.scenarios import scenarios_for

REC: dict[str, list] = {}
HOLD: dict[str, object] = {}


class RecordingSimulator(runner.Simulator):
    """The runner's simulator, kept where the controller wrapper can read its MuJoCo data."""

    def __init__(self, *a, **k) -> None:
        super().__init__(*a, **k)
        HOLD["sim"] = self


def _foot_forces(sim) -> np.ndarray:
    """(2, 2) per foot [normal, tangential] contact force [N] with the floor (truth, MuJoCo)."""
    m, d = sim.model, sim.data
    out = np.zeros((2, 2))
    pt = sim._point_of_geom
    f6 = np.zeros(6)
    npts = len(sim.robot.contact_foot_index)
    foot_of_point = np.asarray(sim.robot.contact_foot_index)
    for i in range(d.ncon):
        g1, g2 = d.contact.geom[i]
        if sim._floor not in (g1, g2):
            continue
        p = pt[g1] if pt[g1] >= 0 else pt[g2]
        if p < 0 or p >= npts:
            continue
        mujoco.mj_contactForce(m, d, i, f6)
        foot = int(foot_of_point[p])
        out[foot, 0] += abs(f6[0])
        out[foot, 1] += math.hypot(f6[1], f6[2])
    return out


def wrap(ctrl) -> None:
    """Record the classical controller's internals every control period."""
    state_box: dict[str, object] = {}
    orig_gate = ctrl._update_recovery_gate
    orig_foot = ctrl._stage_footholds
    orig_wbc = ctrl._stage_wbc
    orig_compute = ctrl.compute

    def gate(p_com, v_com, v_cmd_world):
        h = max(float(p_com[2]) - ctrl._z_foothold, 0.1)
        w = math.sqrt(ctrl.srb.gravity / h)
        state_box["dcm_err"] = (v_com[:2] - v_cmd_world[:2]) / w
        state_box["v_com"] = np.array(v_com[:3])
        state_box["p_com"] = np.array(p_com[:3])
        return orig_gate(p_com, v_com, v_cmd_world)

    def footholds(state, x0, cmd, v_cmd_world, tg, contact, p_contact_now):
        fh = orig_foot(state, x0, cmd, v_cmd_world, tg, contact, p_contact_now)
        state_box["footholds"] = np.array(fh)
        state_box["contact"] = np.array(contact)
        state_box["yaw"] = float(state.yaw)
        state_box["t_td"] = np.array(ctrl.scheduler.time_to_touchdown(tg))
        return fh

    def stage_wbc(q, v, cmd, v_cmd_world, contact, p_sw, v_sw, a_sw):
        sol = orig_wbc(q, v, cmd, v_cmd_world, contact, p_sw, v_sw, a_sw)
        state_box["wbc_ok"] = bool(sol.success)
        state_box["wbc_relaxed"] = bool(sol.relaxed)
        state_box["p_sw"] = np.array(p_sw)
        return sol

    def compute(state, t):
        state_box.clear()
        out = orig_compute(state, t)
        sim = HOLD.get("sim")
        d = sim.data if sim is not None else None
        r = REC
        r.setdefault("t", []).append(t)
        r.setdefault("dcm_err", []).append(state_box.get("dcm_err", np.full(2, np.nan)))
        r.setdefault("v_com_est", []).append(state_box.get("v_com", np.full(3, np.nan)))
        r.setdefault("p_com_est", []).append(state_box.get("p_com", np.full(3, np.nan)))
        r.setdefault("recovering", []).append(bool(ctrl._recovering))
        r.setdefault("clock_rate", []).append(float(ctrl._clock_rate))
        r.setdefault("footholds", []).append(state_box.get("footholds", np.full((2, 3), np.nan)))
        r.setdefault("contact_plan", []).append(state_box.get("contact", np.zeros(2, bool)))
        r.setdefault("t_td", []).append(state_box.get("t_td", np.full(2, np.nan)))
        r.setdefault("p_sw", []).append(state_box.get("p_sw", np.full((2, 3), np.nan)))
        r.setdefault("wbc_ok", []).append(state_box.get("wbc_ok", False))
        r.setdefault("wbc_relaxed", []).append(state_box.get("wbc_relaxed", False))
        r.setdefault("mu_scale", []).append(float(ctrl._mu_scale))
        r.setdefault("f_mpc", []).append(
            np.array(ctrl._f_mpc).reshape(-1, 3).sum(axis=0) if ctrl._f_mpc is not None else np.full(3, np.nan)
        )
        r.setdefault("v_base_est", []).append(np.array(state.v_base_world))
        r.setdefault("tau", []).append(np.array(out.tau_ff))
        r.setdefault("q_des", []).append(np.array(out.q_des))
        if d is not None:
            r.setdefault("p_base", []).append(np.array(d.qpos[:3]))
            r.setdefault("v_base", []).append(np.array(d.qvel[:3]))
            r.setdefault("quat", []).append(np.array(d.qpos[3:7]))
            r.setdefault("foot_f", []).append(_foot_forces(sim))
            r.setdefault("q", []).append(np.array(d.qpos[7:]))
            r.setdefault("qd", []).append(np.array(d.qvel[6:]))
            r.setdefault("tau_applied", []).append(np.array(d.qfrc_actuator[6:]))
        return out

    ctrl._update_recovery_gate = gate
    ctrl._stage_footholds = footholds
    ctrl._stage_wbc = stage_wbc
    ctrl.compute = compute


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("scenario")
    ap.add_argument("seed", type=int)
    ap.add_argument("--out", default="/tmp/g1push13")
    ap.add_argument("--scenario-file", default=None, help="a scenario YAML (validation scenarios)")
    ap.add_argument("--set", action="append", default=[], help="scenario field key=json (e.g. latency_s=0.0)")
    ap.add_argument("--profile", action="append", default=[], help="G1 profile classical value key.path=json (probe)")
    ap.add_argument("--tag", default="", help="suffix of the saved .npz name")
    ap.add_argument("--opt", action="append", default=[], help="controller option key=json")
    a = ap.parse_args()
    if a.scenario_file:
        from hwbc.scenarios import load_scenarios

        sc = load_scenarios(a.scenario_file)[a.scenario].scaled("g1")
    else:
        sc = scenarios_for("g1", [a.scenario])[a.scenario]
    if a.set:
        import dataclasses

        sc = dataclasses.replace(sc, **{k: json.loads(v) for k, v in (o.split("=", 1) for o in a.set)})
    opts = {k: json.loads(v) for k, v in (o.split("=", 1) for o in a.opt)}
    for o in a.profile:  # a probe of one profile value (dotted path into the G1 profile's classical dict)
        from robots.profiles import get_profile

        key, value = o.split("=", 1)
        node = get_profile("g1").classical
        *path, last = key.split(".")
        for k in path:
            node = node[k]
        node[last] = json.loads(value)
    orig_make = runner.make_controller

    def make(name, robot, **kw):
        c = orig_make(name, robot, **kw)
        wrap(c)
        return c

    runner.make_controller = make
    runner.Simulator = RecordingSimulator
    res = run_job(EpisodeJob(0, "g1", "classical", sc, a.seed, controller_options=opts))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    arrs = {k: np.asarray(v) for k, v in REC.items()}
    np.savez(out / f"{a.scenario}{a.tag}_s{a.seed}.npz", **arrs)
    pushes = res["perturbations"]["pushes"]
    print(
        json.dumps(
            {
                "fell": res["fell"],
                "fall_time_s": res["fall_time_s"],
                "metrics": {k: res["metrics"].get(k) for k in ("lin_vel_rmse", "vx_rmse", "yaw_rate_rmse")},
                "info": res["controller_info"],
                "pushes": [(round(p["start_s"], 3), [round(x) for x in p["force"][:2]]) for p in pushes],
            }
        )
    )


if __name__ == "__main__":
    main()
