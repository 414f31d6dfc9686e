"""Scenarios as data, and compare(): every scenario runs, result schema, determinism, parallel == serial."""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hwbc.compare import compare, strip_timing
from hwbc.runner import CONTROLLERS
from hwbc.scenarios import (
    PushSpec,
    Scenario,
    available_scenarios,
    get_scenario,
    load_scenarios,
    robot_scaling,
    scenarios_for,
)
from wbc import StandController

#: A 1 s scenario in which everything happens: a push at 0.3 s, sensor noise, latency, payload.
SHORT_PUSH = Scenario(
    "short_push",
    1.0,
    ((0.0, 0.0, 0.0, 0.0), (0.5, 0.2, 0.0, 0.0)),
    pushes=(PushSpec(0.3, 0.2, 90.0, 0.1),),
    payload_mass_fraction=0.05,
    latency_s=0.004,
    obs_noise=1.0,
    push_time_jitter_s=0.1,
    push_direction_jitter_deg=20.0,
)


def test_suite_has_the_issue_scenarios():
    assert available_scenarios() == [
        "nominal",
        "push",
        "payload",
        "low_friction",
        "latency",
        "sensor_noise",
        "combined",
        "joint_friction",
        "model_mismatch",
    ]
    with pytest.raises(ValueError, match="available scenarios: nominal, push"):
        get_scenario("lava")


def test_schedule_is_piecewise_constant_and_scaled_per_robot():
    nominal = get_scenario("nominal")
    f = nominal.command_schedule()
    np.testing.assert_array_equal(f(0.0), [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(f(1.0), [0.5, 0.0, 0.0])
    np.testing.assert_array_equal(f(4.99), [0.5, 0.0, 0.0])
    np.testing.assert_array_equal(f(6.0), [0.0, 0.25, 0.0])
    np.testing.assert_array_equal(f(100.0), [0.0, 0.0, 0.0])
    g1 = scenarios_for("g1", ["nominal"])["nominal"].command_schedule()
    k = robot_scaling("g1")
    np.testing.assert_allclose(g1(9.0), [0.3 * k.speed, 0.0, 0.5 * k.yaw_rate])
    with pytest.raises(ValueError, match="sorted and start at 0"):
        Scenario("bad", 1.0, ((0.5, 0.0, 0.0, 0.0),))


def test_pushes_scale_with_mass_and_jitter_with_the_seed():
    p16, p32 = SHORT_PUSH.perturbations(16.0, 0), SHORT_PUSH.perturbations(32.0, 0)
    # delta_v 0.2 m/s: the impulse is 0.2 m [N s/kg] times the mass.
    assert p16.pushes[0].impulse == pytest.approx(0.2 * 16.0)
    assert p32.pushes[0].impulse == pytest.approx(0.2 * 32.0)
    assert p16.payload_kg == pytest.approx(0.05 * 16.0)
    assert SHORT_PUSH.perturbations(16.0, 0) == p16  # same seed, same pushes (whatever the controller)
    other = SHORT_PUSH.perturbations(16.0, 1)
    assert other.pushes[0].start_s != p16.pushes[0].start_s
    assert abs(other.pushes[0].start_s - 0.3) <= 0.1
    angle = np.degrees(np.arctan2(other.pushes[0].force[1], other.pushes[0].force[0]))
    assert 70.0 <= angle <= 110.0


def test_scenarios_load_from_yaml(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text(
        "- name: slope_walk\n"
        "  duration_s: 4\n"
        "  schedule: [[0, 0, 0, 0], [1, 0.3, 0, 0]]\n"
        "  pushes: [{t_s: 2.0, delta_v_mps: 0.4, direction_deg: -90}]\n"
        "  friction_scale: 0.7\n"
        "  description: my scenario\n"
    )
    sc = load_scenarios(path)["slope_walk"]
    assert sc.pushes[0] == PushSpec(2.0, 0.4, -90.0)
    assert sc.command_schedule()(1.5)[0] == 0.3
    assert Scenario(**{k: v for k, v in sc.to_dict().items()}) == sc  # round trip
    path.write_text("- {name: x, duration_s: 1, gravity: 3}\n")
    with pytest.raises(ValueError, match="unknown Scenario keys"):
        load_scenarios(path)


def test_every_scenario_runs_and_results_have_the_schema(tmp_path, monkeypatch, go2):
    # A second controller (softer stand) so that "best per row" has something to compare.
    monkeypatch.setitem(CONTROLLERS, "stand_soft", lambda robot, **_: StandController(robot, kp=0.5 * robot.kp_default))
    out = tmp_path / "cmp"
    res = compare(
        "go2", ["stand", "stand_soft"], "all", seeds=1, out_dir=out, duration_s=1.0, workers=1, progress=False
    )
    on_disk = json.loads((out / "results.json").read_text())
    assert set(on_disk) == {"meta", "episodes", "aggregates", "traces"}
    assert len(on_disk["episodes"]) == len(available_scenarios()) * 2
    for ep in on_disk["episodes"]:
        assert {"robot", "controller", "scenario", "seed", "fell", "fall_time_s", "duration_s", "metrics"} <= set(ep)
        assert ep["robot"] == "go2" and ep["duration_s"] == 1.0 and not ep["fell"]
        assert {"survived", "max_impulse_survived_Ns", "q_des_rate_rms_50hz", "lin_vel_rmse"} <= set(ep["metrics"])
    agg = on_disk["aggregates"]
    assert list(agg) == available_scenarios()
    for by_ctrl in agg.values():
        assert set(by_ctrl) == {"stand", "stand_soft"}
        for entry in by_ctrl.values():
            assert entry["survival_rate"] == 1.0
            assert set(entry["torque_rms"]) == {"mean", "std", "n"}
    assert set(on_disk["traces"]["controllers"]) == {"stand", "stand_soft"}

    md = (out / "results.md").read_text()
    rows = [r for r in md.splitlines() if r.startswith("| nominal | ")]
    metrics = [r.split("|")[2].strip() for r in rows]
    assert len(metrics) == len(set(metrics)) and "survival_rate" in metrics and "torque_rms" in metrics
    torque_row = next(r for r in rows if "| torque_rms |" in r)
    assert torque_row.count("**") == 2  # exactly one best value (the softer stand uses less torque)
    for name in ("velocity_tracking.png", "survival.png", "metrics_nominal.png", "metrics_push.png"):
        assert (out / name).stat().st_size > 1000
    assert res["aggregates"] == on_disk["aggregates"]


def test_same_seeds_same_numbers_and_parallel_equals_serial(tmp_path, go2):
    kw = {"scenarios": [SHORT_PUSH], "seeds": 2, "duration_s": None, "progress": False, "plots": False}
    serial = compare("go2", ["stand"], out_dir=tmp_path / "s", workers=1, **kw)
    parallel = compare("go2", ["stand"], out_dir=tmp_path / "p", workers=2, **kw)
    assert strip_timing(serial) == strip_timing(parallel)
    a, b = serial["episodes"]
    assert a["perturbations"]["pushes"] != b["perturbations"]["pushes"]  # seeds differ
    assert a["metrics"]["lin_vel_rmse"] != b["metrics"]["lin_vel_rmse"]
    assert a["metrics"]["pushes_survived"] == 1
    assert a["metrics"]["max_impulse_survived_Ns"] == pytest.approx(0.2 * go2.mass)


def test_side_by_side_video(tmp_path, monkeypatch):
    pytest.importorskip("imageio_ffmpeg")
    import imageio.v2 as imageio

    monkeypatch.setitem(CONTROLLERS, "stand_soft", lambda robot, **_: StandController(robot, kp=0.5 * robot.kp_default))
    res = compare(
        "go2",
        ["stand", "stand_soft"],
        ["nominal"],
        seeds=1,
        out_dir=tmp_path,
        duration_s=0.4,
        video=True,
        video_duration_s=0.2,  # the video comes from extra 0.2 s runs, left out of the results
        workers=1,
        progress=False,
        plots=False,
    )
    path = tmp_path / "nominal_side_by_side.mp4"
    assert str(path) in res["files"]
    assert [ep["simulated_s"] for ep in res["episodes"]] == [pytest.approx(0.4)] * 2
    frame = imageio.get_reader(str(path)).get_data(0)
    assert frame.shape[1] == 2 * 640  # two panels side by side


def test_compare_rejects_unknown_names(tmp_path):
    with pytest.raises(ValueError, match="available controllers"):
        compare("go2", ["magic"], ["nominal"], seeds=1, out_dir=tmp_path)
    with pytest.raises(ValueError, match="available scenarios"):
        compare("go2", ["stand"], ["lava"], seeds=1, out_dir=tmp_path)


def test_cli_compare_runs_a_scenario_file(tmp_path, capsys):
    from hwbc.cli import main
    from hwbc.scenarios import SCENARIOS

    val = Path(__file__).parents[1] / "examples" / "validation_scenarios.yaml"
    loaded = load_scenarios(val)
    assert len(loaded) == 7 and not set(loaded) & set(available_scenarios()[:7])
    out = tmp_path / "val"
    args = ["compare", "go2", "--controllers", "stand", "--scenario-file", str(val), "--seeds", "1"]
    args += ["--duration", "0.1", "--workers", "1", "--no-progress", "--out", str(out)]
    try:
        assert main(args) == 0
        ran = {ep["scenario"] for ep in json.loads((out / "results.json").read_text())["episodes"]}
        assert ran == set(loaded)  # the file's scenarios, not the built-in ones
        bad = tmp_path / "bad.yaml"
        bad.write_text("- {name: x, duration_s: -1}\n")
        capsys.readouterr()
        assert main(["compare", "go2", "--scenario-file", str(bad), "--out", str(out)]) == 2
        assert "cannot read scenario file" in capsys.readouterr().err
    finally:
        for name in loaded:
            SCENARIOS.pop(name, None)
    capsys.readouterr()


def test_a_scenario_fixes_its_state(tmp_path):
    """``Scenario.state`` (a tuning file's acceptance run on the true state): the episode reads that state
    whatever the job's, bit for bit the episode of a truth job; unset, the job's state is used; the field
    is in the scenario's dict only when set (so other scenarios' forms and study fingerprints stay as they
    were) and round-trips through a YAML file; a bad value is refused."""
    from hwbc.compare import EpisodeJob, run_job
    from hwbc.scenarios import Scenario, load_scenarios

    plain = Scenario("st_walk", 0.4, ((0.0, 0.2, 0.0, 0.0),)).scaled("go2")
    fixed = replace(plain, state="truth")
    assert "state" not in plain.to_dict() and fixed.to_dict()["state"] == "truth"
    f = tmp_path / "st.yaml"
    f.write_text("- name: st_walk\n  duration_s: 0.4\n  schedule: [[0, 0.2, 0, 0]]\n  state: truth\n")
    assert load_scenarios(f)["st_walk"].scaled("go2") == fixed
    with pytest.raises(ValueError, match="state must be"):
        Scenario("st_bad", 0.4, state="ideal")
    est = run_job(EpisodeJob(0, "go2", "classical", fixed, 0, state="estimated"))
    truth = run_job(EpisodeJob(0, "go2", "classical", plain, 0, state="truth"))
    default = run_job(EpisodeJob(0, "go2", "classical", plain, 0, state="estimated"))
    assert est["state"] == "truth" and "sensors" not in est and default["state"] == "estimated"
    assert est["metrics"]["lin_vel_rmse"] == truth["metrics"]["lin_vel_rmse"]
    assert est["metrics"]["yaw_rate_rmse"] == truth["metrics"]["yaw_rate_rmse"]
