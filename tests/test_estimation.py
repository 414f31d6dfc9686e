"""Sensors (robots.sensors) and the state estimator (estimation): filter consistency on synthetic
trajectories, outlier gating, NaN readings, a standing and a trotting Go2 in MuJoCo on estimated state."""

import ast
import zlib
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.stats import chi2

from estimation import GRAVITY_WORLD, EstimatedStateSource, KalmanConfig, LinearKalmanFilter, StateEstimator
from hwbc.cli import main
from hwbc.runner import EpisodeSpec, run_episode
from robots.plant import Perturbations, Plant
from robots.plant_model import name_map_path
from robots.sensors import SensorModel, Sensors, sensor_model
from robots.sim import OBS_NOISE_STD, Simulator, constant_command
from wbc import StandController

ROOT = Path(__file__).resolve().parents[1]
DT = 0.002


def _R(quat_wxyz: np.ndarray) -> np.ndarray:
    """(3, 3) world_R_base of a wxyz quaternion."""
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat_wxyz, float))
    return R.reshape(3, 3)


# ---------------------------------------------------------------------------------------------- synthetic


def _trajectory(kind: str, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(n, 3) position, velocity, acceleration of a base at 0.5 m/s: straight, or a 1 m radius turn."""
    t = np.arange(n) * DT
    if kind == "straight":
        v = np.tile([0.5, 0.1, 0.0], (n, 1))
        return np.stack([0.5 * t, 0.1 * t, np.full(n, 0.3)], 1), v, np.zeros((n, 3))
    w, rad = 0.5, 1.0
    p = np.stack([rad * np.sin(w * t), rad * (1 - np.cos(w * t)), np.full(n, 0.3)], 1)
    v = np.stack([rad * w * np.cos(w * t), rad * w * np.sin(w * t), np.zeros(n)], 1)
    a = np.stack([-rad * w * w * np.sin(w * t), rad * w * w * np.cos(w * t), np.zeros(n)], 1)
    return p, v, a


# The synthetic noise is the filter's own model (white acceleration, kinematic position/velocity/height
# noise); the process noise of p and of stance points, absent from the truth, is kept tiny.
SYNTH_CFG = KalmanConfig(
    process_pos=1e-4, process_vel=0.05, process_point_stance=1e-4, init_vel_std=0.3, acc_bias=False
)
HIP = np.array([[0.2, 0.15, -0.3], [0.2, -0.15, -0.3], [-0.2, 0.15, -0.3], [-0.2, -0.15, -0.3]])


def _run_synthetic(
    kind: str,
    seed: int,
    cfg: KalmanConfig = SYNTH_CFG,
    n: int = 3000,
    outlier_at: int | None = None,
    acc_bias: np.ndarray | None = None,
):
    """Trot (diagonal pairs, 0.2 s phases) along a trajectory; returns the filter and per-step logs."""
    rng = np.random.default_rng(seed)
    p, v, a = _trajectory(kind, n)
    kf = LinearKalmanFilter(4, point_height_m=0.0, config=cfg)
    feet = p[0] + HIP
    feet[:, 2] = 0.0
    kf.reset(p[0], v[0] + np.array([0.3, -0.2, 0.0]), feet)  # a 0.36 m/s initial velocity error
    phase_steps = 100
    v_err, p_err, nis, dof, innov_vx = [], [], [], [], []
    for k in range(1, n):
        pair = (k // phase_steps) % 2
        stance = np.array([pair == 0, pair == 1, pair == 1, pair == 0])
        if k % phase_steps == 0:  # touchdown of the other pair: new footholds under the hips
            land = stance
            feet[land] = p[k] + HIP[land]
            feet[land, 2] = 0.0
        a_meas = a[k - 1] + rng.normal(0.0, cfg.process_vel / np.sqrt(DT), 3)
        if acc_bias is not None:
            a_meas = a_meas + acc_bias
        kf.predict(a_meas, DT, stance)
        p_rel = feet - p[k] + rng.normal(0.0, cfg.meas_pos, (4, 3))
        v_meas = v[k] + rng.normal(0.0, cfg.meas_vel, (4, 3))
        height = rng.normal(0.0, cfg.meas_height, 4)
        if k == outlier_at:
            p_rel[np.flatnonzero(stance)[0]] += [0.08, 0.0, 0.0]  # a slipping foot: 8 cm jump
            v_meas[np.flatnonzero(stance)[0]] += [1.0, 0.0, 0.0]
        kf.update(stance, p_rel, v_meas, height)
        v_err.append(kf.v_world - v[k])
        p_err.append(kf.p_world - p[k])
        nis.append(kf.last_nis)
        dof.append(kf.last_dof)
        if kf.last_dof:
            innov_vx.append(kf.last_innovation[3] / np.sqrt(kf.last_innovation_cov[3, 3]))
    return kf, np.array(v_err), np.array(nis), np.array(dof), np.array(innov_vx), p[-1], np.array(p_err)


@pytest.mark.parametrize("kind", ["straight", "turn"])
def test_filter_converges_and_innovation_is_white(kind):
    kf, v_err, nis, dof, innov, p_end, _ = _run_synthetic(kind, seed=zlib.crc32(kind.encode()))
    # Converges from a 0.36 m/s initial error within 0.5 s and stays there.
    late_rmse = np.sqrt(np.mean(np.sum(v_err[250:] ** 2, axis=1)))
    assert late_rmse < 0.03
    assert np.linalg.norm(v_err[0]) > 3 * late_rmse  # after the first update, still far
    # The error is what the filter's covariance says it is (steady state).
    assert late_rmse**2 == pytest.approx(np.trace(kf.P[3:6, 3:6]), rel=0.3)
    assert np.linalg.norm(kf.p_world - p_end) < 0.02
    # Consistency: the normalised innovation squared, summed over the run, is chi-square with sum(dof)
    # degrees of freedom (two-sided 99.9 % band).
    ok = dof > 0
    total, n_dof = nis[ok][250:].sum(), dof[ok][250:].sum()
    assert chi2.ppf(0.0005, n_dof) < total < chi2.ppf(0.9995, n_dof), total / n_dof
    # Whiteness: a normalised innovation component has no autocorrelation at lags 1..5.
    x = innov[250:] - innov[250:].mean()
    bound = 4.0 / np.sqrt(len(x))
    for lag in range(1, 6):
        rho = float(x[:-lag] @ x[lag:] / (x @ x))
        assert abs(rho) < bound, (lag, rho)


def test_slipping_foot_outlier_is_gated():
    k_out = 1550
    ungated_cfg = replace(SYNTH_CFG, gate_probability=1.0)
    ref = _run_synthetic("straight", seed=7, n=1700)
    gated = _run_synthetic("straight", seed=7, n=1700, outlier_at=k_out)
    ungated = _run_synthetic("straight", seed=7, cfg=ungated_cfg, n=1700, outlier_at=k_out)
    assert gated[0].gated_points == ref[0].gated_points + 1
    after = slice(k_out - 1, k_out + 49)  # log indices of the outlier step and the 0.1 s after it
    ref_u = _run_synthetic("straight", seed=7, cfg=ungated_cfg, n=1700)
    for log, bound in ((1, 1e-3), (6, 2e-4)):  # velocity [m/s], position [m]
        d_gated = np.abs(gated[log][after] - ref[log][after]).max()
        d_ungated = np.abs(ungated[log][after] - ref_u[log][after]).max()
        # Gated: only the information of the dropped foot is missing. Without the gate the jump pulls
        # the estimate several times further (the foot state absorbs most of it either way).
        assert d_gated < bound and d_ungated > 4 * d_gated, (log, d_gated, d_ungated)


def test_accelerometer_bias_is_estimated():
    bias = np.array([0.15, -0.1, 0.05])  # [m/s^2], world axes
    with_bias = replace(SYNTH_CFG, acc_bias=True, process_acc_bias=1e-3, init_acc_bias_std=0.2)
    kf, v_err, *_ = _run_synthetic("turn", seed=5, cfg=with_bias, acc_bias=bias)
    std = np.sqrt(np.diag(kf.P)[6:9])
    assert np.all(std < 0.03) and np.all(np.abs(kf.acc_bias_world - bias) < 3 * std), (kf.acc_bias_world, std)
    _, v_err_plain, *_ = _run_synthetic("turn", seed=5, acc_bias=bias)
    # Without the bias state the velocity is off by about bias x the filter's time constant.
    mean_biased = np.abs(v_err_plain[1000:].mean(0))
    mean_est = np.abs(v_err[1000:].mean(0))
    assert mean_biased[0] > 3 * mean_est[0] and mean_est.max() < 0.005, (mean_biased, mean_est)


def test_kalman_config_is_validated():
    with pytest.raises(ValueError, match="process_vel"):
        KalmanConfig(process_vel=-1.0)
    with pytest.raises(ValueError, match="gate_probability"):
        KalmanConfig(gate_probability=1.5)


# ---------------------------------------------------------------------------------------------- sensors


def test_sensor_models_of_the_profiles():
    ideal, real = sensor_model("go2", "ideal", DT), sensor_model("go2", "realistic")
    assert all(getattr(ideal, k) == 0.0 for k in ideal.noise_fields) and ideal.rate_hz == pytest.approx(500.0)
    assert real == SensorModel()
    g1 = sensor_model("g1")
    assert not g1.foot_force_sensor and g1.encoder_resolution_rad == 1e-4
    with pytest.raises(ValueError, match="preset"):
        sensor_model("go2", "perfect")
    with pytest.raises(ValueError, match="rate_hz"):
        SensorModel(rate_hz=0.0)


def test_ideal_sensors_read_the_true_state(go2):
    plant = Plant(go2)
    plant.set_command(StandController(go2).compute(plant.observe(np.zeros(3)), 0.0))
    for _ in range(20):
        plant.step()
    sensors = Sensors(go2, plant.model, sensor_model("go2", "ideal", DT), np.random.default_rng(0))
    r = sensors.sample(plant.data)
    truth = plant.observe(np.zeros(3))
    # MuJoCo's sensordata is of the state before the last mj_step: recompute it for the current one.
    mujoco.mj_forward(plant.model, plant.data)
    mujoco.mj_rnePostConstraint(plant.model, plant.data)
    r = sensors.sample(plant.data)
    np.testing.assert_allclose(r.gyro_body, truth.w_base_body, atol=1e-9)
    np.testing.assert_allclose(np.abs(r.quat_imu_wxyz @ truth.quat_base_wxyz), 1.0, atol=1e-9)
    np.testing.assert_allclose(r.q_joints, truth.q_joints)
    np.testing.assert_array_equal(r.foot_contact, truth.foot_contact)
    # Standing still: the accelerometer reads gravity's reaction, +9.81 m/s^2 along world z.
    np.testing.assert_allclose(truth.R_world_base @ r.acc_body, [0.0, 0.0, 9.81], atol=0.3)
    assert r.f_foot.sum() == pytest.approx(go2.mass * 9.81, rel=0.05)


def test_realistic_sensor_noise_and_quantisation(go2):
    model = sensor_model("go2", "realistic")
    plant = Plant(go2)
    sensors = Sensors(go2, plant.model, model, np.random.default_rng(3))
    gyro = np.array([sensors.sample(plant.data).gyro_body for _ in range(4000)])
    # White noise of density sigma at 500 Hz: std sigma sqrt(500) (the bias walk adds ~1e-5 rad/s).
    assert np.std(gyro - gyro.mean(0), axis=0) == pytest.approx(
        np.full(3, model.gyro_noise_density * np.sqrt(500)), rel=0.1
    )
    r = sensors.sample(plant.data)
    steps = r.q_joints / model.encoder_resolution_rad
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)


# ---------------------------------------------------------------------------------------------- estimator


def test_nan_reading_is_rejected_and_counted(go2):
    plant = Plant(go2)
    sensors = Sensors(go2, plant.model, sensor_model("go2", "realistic"), np.random.default_rng(0))
    est = StateEstimator(go2, sensors.sample_dt)
    est.reset(sensors.sample(plant.data), np.zeros(2))
    good = sensors.sample(plant.data)
    est.update(good)
    x_before, P_before = est.kf.x.copy(), est.kf.P.copy()
    bad = replace(good, gyro_body=np.array([np.nan, 0.0, 0.0]))
    est.update(bad)
    assert est.counters.rejected_readings == 1 and est.counters.readings == 2
    assert np.all(np.isfinite(est.kf.x)) and np.trace(est.kf.P) > np.trace(P_before)  # prediction only
    # Prediction only, with the last good acceleration; the contact points stay where they were.
    dt = sensors.sample_dt
    a = est._a_world - x_before[6:9]  # minus the estimated accelerometer bias
    np.testing.assert_allclose(est.kf.x[3:6], x_before[3:6] + a * dt, atol=1e-12)
    np.testing.assert_array_equal(est.kf.x[6:], x_before[6:])
    s = est.state(0.1, np.zeros(3))
    assert s.is_finite()
    np.testing.assert_array_equal(s.w_base_body, good.gyro_body)  # the last good reading


def test_initial_estimate_matches_the_standing_robot(robot):
    plant = Plant(robot)
    sensors = Sensors(robot, plant.model, sensor_model(robot.config.name, "ideal", DT), np.random.default_rng(0))
    est = StateEstimator(robot, sensors.sample_dt)
    est.reset(sensors.sample(plant.data), plant.data.qpos[:2])
    p, v = est.base_position_velocity()
    np.testing.assert_allclose(p, plant.data.qpos[:3], atol=2e-3)
    np.testing.assert_allclose(v, 0.0)


def test_standing_go2_has_no_velocity_drift(go2):
    source = EstimatedStateSource(go2, sensor_model("go2", "realistic"), np.random.default_rng(11))
    sim = Simulator(go2, StandController(go2), state_source=source)
    v_est = []
    step = source.step

    def record(plant):
        step(plant)
        v_est.append(source.estimator.base_position_velocity()[1])

    source.step = record
    sim.run(2.0)
    assert not sim.fell
    speed = np.linalg.norm(np.array(v_est), axis=1)
    assert speed[100:].max() < 0.02, speed.max()
    assert source.info()["rejected_readings"] == 0


@pytest.mark.slow
def test_go2_trots_on_estimated_state():
    spec = EpisodeSpec(
        robot="go2",
        controller="classical",
        duration_s=3.0,
        command=constant_command(0.5, 0.0, 0.0),
        state="estimated",
        sensors="realistic",
    )
    result = run_episode(spec)
    assert not result["fell"]
    m = result["metrics"]
    assert m["estimator_vel_rmse"] < 0.05, m["estimator_vel_rmse"]
    assert m["estimator_drift_per_m"] is not None and m["estimator_drift_per_m"] < 0.2
    assert m["vx_rmse"] < 0.1
    assert result["state"] == "estimated" and result["estimator"]["rejected_readings"] == 0


def test_cli_state_flags(capsys):
    assert main(["run", "go2", "--sensors", "ideal", "--duration", "0.1"]) == 2
    assert "--state estimated" in capsys.readouterr().err


def test_estimation_imports_only_robots():
    allowed = {"estimation", "robots", "numpy", "scipy", "pinocchio", "mujoco", "__future__"}
    allowed |= {"math", "dataclasses", "collections", "typing"}  # the standard library's, no other layer
    imported = set()
    for path in (ROOT / "estimation").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                imported |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module:
                imported.add(node.module.split(".")[0])
    assert imported <= allowed, imported - allowed


def test_gravity_constant():
    assert GRAVITY_WORLD[2] == pytest.approx(-9.81)


def test_estimated_runs_are_reproducible():
    spec = EpisodeSpec(
        robot="go2", controller="classical", duration_s=0.6, command=constant_command(0.5, 0.0, 0.0), state="estimated"
    )
    a, b = run_episode(spec), run_episode(spec)
    keys = ("lin_vel_rmse", "vx_rmse", "estimator_vel_rmse", "base_height_mean")
    assert [a["metrics"][k] for k in keys] == [b["metrics"][k] for k in keys]
    assert a["estimator"] == b["estimator"]
    other = run_episode(replace(spec, seed=1))  # the seed reaches the sensor noise
    assert other["metrics"]["estimator_vel_rmse"] != a["metrics"]["estimator_vel_rmse"]


def test_scenario_noise_goes_into_the_raw_sensors(go2):
    # obs_noise 1 (the sensor_noise scenario) on ideal sensors of a resting robot: white noise of the
    # harness's levels on the gyro, the encoders and the IMU's tilt; nothing else moves.
    plant = Plant(go2)
    level = 1.0
    sensors = Sensors(go2, plant.model, sensor_model("go2", "ideal", DT), np.random.default_rng(5), obs_noise=level)
    truth = plant.observe(np.zeros(3))
    rs = [sensors.sample(plant.data) for _ in range(3000)]
    gyro = np.array([r.gyro_body for r in rs])
    q = np.array([r.q_joints for r in rs]) - truth.q_joints
    qd = np.array([r.qd_joints for r in rs]) - truth.qd_joints
    g = np.array([-_R(r.quat_imu_wxyz)[2, :] for r in rs]) - truth.gravity_body
    assert np.std(gyro, axis=0) == pytest.approx(np.full(3, level * OBS_NOISE_STD["w_base_body"]), rel=0.1)
    assert np.std(q) == pytest.approx(level * OBS_NOISE_STD["q_joints"], rel=0.1)
    assert np.std(qd) == pytest.approx(level * OBS_NOISE_STD["qd_joints"], rel=0.1)
    # A tilt error of e rad moves the unit gravity vector's horizontal components by e.
    assert np.std(g[:, :2], axis=0) == pytest.approx(np.full(2, level * OBS_NOISE_STD["gravity_body"]), rel=0.1)
    assert np.allclose(np.mean(gyro, axis=0), 0.0, atol=0.02)


def test_simulator_adds_no_noise_on_an_estimated_state(go2):
    # The controller reads exactly the estimator's state: the scenario's noise is in the sensors.
    seen = []

    class Recorder(StandController):
        def compute(self, state, t):
            seen.append((state.w_base_body.copy(), source.estimator._last.gyro_body.copy()))
            return super().compute(state, t)

    source = EstimatedStateSource(go2, sensor_model("go2", "realistic", DT), np.random.default_rng(2))
    sim = Simulator(go2, Recorder(go2), Perturbations(obs_noise=1.0), state_source=source)
    sim.run(0.2)
    assert len(seen) > 10 and all(np.array_equal(w, gyro) for w, gyro in seen)
    # ... and the noise is there: the gyro of a standing robot reads ~0.2 rad/s of noise.
    assert 0.1 < np.std([gyro for _, gyro in seen]) < 0.3


def test_compare_records_the_state_and_estimated_differs_from_truth(tmp_path):
    from hwbc.compare import compare

    kw = dict(scenarios=["nominal"], seeds=1, workers=1, progress=False, plots=False, duration_s=1.5)
    est = compare("go2", ["classical"], out_dir=tmp_path / "est", **kw)
    truth = compare("go2", ["classical"], out_dir=tmp_path / "truth", state="truth", **kw)
    assert est["meta"]["state"] == "estimated" and est["meta"]["sensors"] == "realistic"  # the default
    assert truth["meta"]["state"] == "truth" and "sensors" not in truth["meta"]
    (e,), (t,) = est["episodes"], truth["episodes"]
    assert e["state"] == "estimated" and t["state"] == "truth"
    assert e["metrics"]["estimator_vel_rmse"] < 0.1 and "estimator_vel_rmse" not in t["metrics"]
    assert e["metrics"]["lin_vel_rmse"] != t["metrics"]["lin_vel_rmse"]
    assert "state: estimated (realistic sensors)" in (tmp_path / "est" / "results.md").read_text()
    with pytest.raises(ValueError, match="unknown state source"):
        compare("go2", ["classical"], out_dir=tmp_path / "bad", state="sensed", **kw)


def test_estimated_state_on_a_plant_mjcf(tmp_path):
    # The IMU is added to the other model at the same-named body; without that body, one clear error.
    from test_plant_mjcf import write_variant

    variant = write_variant(tmp_path)
    spec = EpisodeSpec(
        robot="go2",
        controller="classical",
        duration_s=2.0,
        command=constant_command(0.5, 0.0, 0.0),
        state="estimated",
        plant_mjcf=str(variant),
    )
    result = run_episode(spec)
    assert not result["fell"] and result["state"] == "estimated"
    assert result["metrics"]["estimator_vel_rmse"] < 0.1
    assert any("IMU site" in n for n in result["plant"]["notes"])
    no_imu = tmp_path / "no_imu.xml"
    no_imu.write_text(variant.read_text().replace('"v_imu"', '"v_box"'))
    name_map_path(no_imu).write_text('prefix: "v_"\n')
    with pytest.raises(ValueError, match="needs an IMU on the plant"):
        run_episode(replace(spec, plant_mjcf=str(no_imu), duration_s=0.1))
    assert not run_episode(replace(spec, plant_mjcf=str(no_imu), duration_s=0.1, state="truth"))["fell"]
