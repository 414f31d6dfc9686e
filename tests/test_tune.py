"""``hwbc tune`` and the classical search space (issue 21): samples make valid configs, the WBC's friction
cone is never wider than the MPC's, a tiny search completes and resumes, bad input fails in one line."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from hwbc.cli import main
from hwbc.compare import EpisodeJob, run_job
from hwbc.runner import make_controller
from hwbc.scenarios import load_scenarios
from hwbc.tune import _episode_key, _slim, eligible, is_nominal, score_against_reference, tune
from mpc.convex_mpc import _friction_block
from rl_residual.core import residual_base_config
from robots import load_robot
from robots.io import OutputError
from robots.profiles import available_profiles
from wbc import ClassicalConfig, ClassicalController, default_classical_config
from wbc.constraints import FrictionPyramid
from wbc.search_space import (
    GROUND_PARAMS,
    LEGACY_SPACE,
    SEARCH_SPACE,
    TUNED_DIR,
    Param,
    apply_params,
    check_params,
    classical_config,
    load_tuned,
    param_names,
    project_params,
    restrict_space,
    scheduled_config,
    untuned_values,
)

VAL = "examples/validation_scenarios.yaml"
TINY = """\
- name: tiny_nominal
  duration_s: 0.6
  schedule: [[0, 0.2, 0, 0]]
- name: tiny_low_friction
  duration_s: 0.6
  schedule: [[0, 0.2, 0, 0.2]]
  friction_scale: 0.5
"""


@pytest.fixture(scope="module")
def go2():
    return load_robot("go2")


def _sample(rng: np.random.Generator) -> dict[str, float]:
    out = {}
    for p in SEARCH_SPACE:
        u = rng.uniform()
        x = np.exp(np.log(p.low) + u * np.log(p.high / p.low)) if p.log else p.low + u * (p.high - p.low)
        out[p.name] = float(x)
    return out


def _cone_inside(mu_inner: float, mu_outer: float) -> bool:
    """The inner pyramid's edge rays (|f_x| = |f_y| = mu_inner f_z) satisfy the outer pyramid's rows, as the
    WBC (wbc.constraints.FrictionPyramid) and the MPC (mpc.convex_mpc._friction_block) build them."""
    wbc_faces = FrictionPyramid(mu_inner)._face[:4]  # (4, 3) rows of C f <= 0
    mpc_faces = _friction_block(1, mu_outer)  # (4, 3) rows of G f <= 0
    rays = np.array([[sx * mu_inner, sy * mu_inner, 1.0] for sx in (-1, 1) for sy in (-1, 1)])
    assert np.all(wbc_faces @ rays.T <= 1e-12)  # the rays are on the WBC's cone
    return bool(np.all(mpc_faces @ rays.T <= 1e-12))


def test_search_space_round_trip(go2):
    """A sample -> a valid ClassicalConfig whose fields carry the sample; the untuned point -> the untuned
    config exactly; names and ranges are checked."""
    base = default_classical_config(go2)
    assert apply_params(go2, base, untuned_values(base)) == base
    rng = np.random.default_rng(0)
    for _ in range(20):
        s = _sample(rng)
        assert check_params(s) == s
        cfg = apply_params(go2, base, s)
        assert isinstance(cfg, ClassicalConfig)
        # The MPC keeps the profile's friction coefficient (the assumed ground is not searched).
        assert cfg.mpc.mu == base.mpc.mu
        assert cfg.wbc.mu == pytest.approx(base.mpc.mu * s["wbc_mu_ratio"])
        assert cfg.wbc.kp_base == pytest.approx(base.wbc.kp_base * s["wbc_kp_base"])
        # kd scales with sqrt(kp): the damping ratio kd / (2 sqrt(kp)) is the untuned one.
        assert cfg.wbc.kd_base / np.sqrt(cfg.wbc.kp_base) == pytest.approx(base.wbc.kd_base / np.sqrt(base.wbc.kp_base))
        assert cfg.swing.lift_height == pytest.approx(base.swing.lift_height * s["swing_height"])
        assert cfg.footstep.k_velocity == pytest.approx(base.footstep.k_velocity * s["raibert_gain"])
        assert cfg.mpc.state_weights[0] == pytest.approx(base.mpc.state_weights[0] * s["mpc_w_orientation"])
        assert _cone_inside(cfg.wbc.mu, cfg.mpc.mu)
    ClassicalController(go2, config=cfg)  # the last sample builds a controller
    with pytest.raises(ValueError, match="unknown parameter 'bogus'; valid: wbc_mu_ratio"):
        check_params({"bogus": 1.0})
    with pytest.raises(ValueError, match=r"outside its range \[0.7, 1\]"):
        check_params({"wbc_mu_ratio": 1.2})
    for bad in ((1.0, 1.0, False), (2.0, 1.0, False), (0.0, 1.0, True), (float("nan"), 1.0, False)):
        with pytest.raises(ValueError, match="search parameter 'x'"):
            Param("x", bad[0], bad[1], log=bad[2])


def test_gait_period_sample(go2):
    base = default_classical_config(go2)
    cfg = apply_params(go2, base, {"gait_period": 1.2})
    c = ClassicalController(go2, config=cfg)
    assert c.gait.period_s == pytest.approx(1.2 * ClassicalController(go2, config=base).gait.period_s)


@pytest.mark.parametrize("name", available_profiles())
def test_wbc_cone_never_wider_than_mpc(name):
    """Every robot's classical controller, untuned and (where shipped) tuned: one friction coefficient
    from the profile, and the WBC's pyramid inside the MPC's (issue 21: Go2 WBC 0.5 against MPC 0.4)."""
    robot = load_robot(name)
    variants = ["untuned"] + (["tuned"] if load_tuned(name) is not None else [])
    for variant in variants:
        c = ClassicalController(robot, config=classical_config(robot, variant))
        pyramid = next(k for k in c.wbc.constraints if isinstance(k, FrictionPyramid))
        assert pyramid.mu <= c.mpc.config.mu + 1e-12, (variant, pyramid.mu, c.mpc.config.mu)
        assert _cone_inside(pyramid.mu, c.mpc.config.mu)
    assert not _cone_inside(0.5, 0.4)  # the check sees the mismatch the issue found


def test_contact_mu_is_one_place(go2):
    from robots.profiles import get_profile

    cfg = default_classical_config(go2)
    assert cfg.mpc.mu == cfg.wbc.mu == get_profile("go2").classical["contact_mu"]


def test_contact_mu_is_not_tunable(tmp_path, go2):
    """The friction coefficient is the ground the controller assumes (the profile's ``contact_mu``), not a
    gain: out of the space, refused in a sample or a tuned file (one-line error naming the profile), and a
    trial of a study that searched it runs projected, i.e. exactly as the same trial without it."""
    from robots.profiles import get_profile

    assert "contact_mu" in GROUND_PARAMS and "contact_mu" not in param_names()
    with pytest.raises(ValueError, match=r"'contact_mu' is not tunable: .*profile's contact_mu"):
        check_params({"contact_mu": 0.4})
    f = tmp_path / "t.json"
    f.write_text(json.dumps({"params": {"contact_mu": 0.5, "wbc_mu_ratio": 0.9}}))
    with pytest.raises(ValueError, match="not tunable"):
        load_tuned("go2", f)
    legacy_trial = {"contact_mu": 0.514, "wbc_mu_ratio": 0.89, "mpc_alpha": 2.0}
    projected = project_params(legacy_trial)
    assert projected == {"wbc_mu_ratio": 0.89, "mpc_alpha": 2.0}
    base = default_classical_config(go2)
    cfg = apply_params(go2, base, projected)
    mu = get_profile("go2").classical["contact_mu"]
    assert cfg.mpc.mu == mu and cfg.wbc.mu == pytest.approx(0.89 * mu)
    assert _cone_inside(cfg.wbc.mu, cfg.mpc.mu)
    # The legacy space is the current one plus the retired ground parameter, nothing else.
    assert [p.name for p in LEGACY_SPACE] == ["contact_mu", *param_names()]


def test_legacy_study_fingerprint_continues(tmp_path):
    """A study folder fingerprinted with the legacy space (contact_mu searched) is recognised as this study
    (it continues), another fingerprint is refused."""
    from hwbc.tune import _prepare_dir

    (tmp_path / "study.json").write_text(json.dumps({"fingerprint": "legacy000000"}))
    assert _prepare_dir(tmp_path, ("current00000", "legacy000000"), resume=True, overwrite=False)
    with pytest.raises(OutputError, match="holds a different study"):
        _prepare_dir(tmp_path, ("current00000", "other0000000"), resume=True, overwrite=False)


def test_classical_untuned_controller(go2):
    """``classical_untuned`` runs the profile's config; ``classical_tuned`` the shipped tuned one."""
    u = make_controller("classical_untuned", go2)
    assert u.name == "classical_untuned" and u.config == default_classical_config(go2)
    tuned = load_tuned("go2")
    assert tuned is not None
    t = make_controller("classical_tuned", go2)
    expected = scheduled_config(go2, u.config, tuned["params"], tuned.get("speed_schedule_mps"))
    assert t.name == "classical_tuned" and t.config == expected
    assert replace(t.config, speed_schedule=()) == apply_params(go2, u.config, tuned["params"])
    assert t.config != u.config


def test_shipped_tuned_config_and_the_hybrid_base():
    """The Go2's shipped tuned config (projected trial 39, scheduled back to the untuned settings from 0.6
    to 1.2 m/s) differs from the profile's; ``classical`` is the tuned one exactly when its file says
    ``"default": true`` (since session 10; session 9 measured the unscheduled switch and kept it off: it
    lost the 2.5 m/s flying trot, README "Tuning"); the shipped residual keeps the base its metadata
    records (the untuned full-rate config) whatever the default, so the hybrid row does not move with it.
    The G1's shipped file is its default too since session 11 (trial 17 of the restricted search)."""
    assert load_tuned("go2")["default"] is True
    go2 = load_robot("go2")
    shipped = load_tuned("go2")
    classical, untuned, tuned = (
        make_controller(n, go2).config for n in ("classical", "classical_untuned", "classical_tuned")
    )
    assert tuned == classical_config(go2, "tuned") != untuned == classical_config(go2, "untuned")
    assert untuned == default_classical_config(go2)
    assert classical == (tuned if shipped["default"] else untuned) == classical_config(go2)
    assert make_controller("hybrid", go2).classical.config == untuned
    # The G1's shipped tuned file (session 11, trial 17 of the restricted search, re-ranked on 3 seeds) is
    # its default; the G1 residual keeps its untuned base, as it was trained on it (session 12: without the
    # profile's start-up weight shift and diamond pyramids, rl_residual.core.residual_base_config).
    g1 = load_robot("g1")
    assert load_tuned("g1")["default"] is True
    assert make_controller("classical", g1).config == classical_config(g1, "tuned") != default_classical_config(g1)
    untuned_g1 = make_controller("classical_untuned", g1).config
    assert make_controller("hybrid", g1).classical.config == residual_base_config(untuned_g1) != untuned_g1


@pytest.mark.parametrize("name", available_profiles())
def test_classical_is_the_shipped_default(name):
    """Every robot: ``classical`` = the shipped tuned config where its file says ``"default": true``, else the
    profile's (= ``classical_untuned``; without a file ``classical_tuned`` is refused in one line)."""
    robot = load_robot(name)
    shipped = load_tuned(name)
    classical = make_controller("classical", robot).config
    if shipped is not None and shipped["default"]:
        assert classical == classical_config(robot, "tuned") != default_classical_config(robot)
    else:
        assert classical == make_controller("classical_untuned", robot).config == default_classical_config(robot)
    if shipped is None:
        with pytest.raises(ValueError, match=f"no tuned classical parameters shipped for {name}"):
            make_controller("classical_tuned", robot)


def test_load_tuned_file(tmp_path, go2):
    f = tmp_path / "t.json"
    f.write_text(json.dumps({"params": {"wbc_mu_ratio": 0.8}, "default": True}))
    assert load_tuned("go2", f)["params"] == {"wbc_mu_ratio": 0.8}
    f.write_text(json.dumps({"params": {"wbc_mu_ratio": 3.0}}))
    with pytest.raises(ValueError, match="outside its range"):
        load_tuned("go2", f)
    f.write_text("{")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_tuned("go2", f)
    for shipped in TUNED_DIR.glob("*.json"):  # shipped files are valid
        assert load_tuned(shipped.stem) is not None


def test_score_rule():
    def agg(surv, lin, yaw):
        return {"survival_rate": surv, "lin_vel_rmse": {"mean": lin}, "yaw_rate_rmse": {"mean": yaw}}

    ref = {"nom": agg(1.0, 0.05, 0.01), "a": agg(0.0, 0.2, 0.1), "b": agg(1.0, 0.1, 0.05)}
    assert score_against_reference(ref, ref, ["nom"])["value"] == 0.0
    # a: survival win; b: both RMSEs lower -> win; nominal 5 % worse: within the bound.
    better = {"nom": agg(1.0, 0.0525, 0.01), "a": agg(1.0, 0.3, 0.2), "b": agg(1.0, 0.09, 0.04)}
    s = score_against_reference(better, ref, ["nom"])
    assert s["wins"] == ["a", "b"] and s["losses"] == [] and s["nominal_ok"]
    assert 1.5 < s["value"] < 2.5
    # the same with nominal 20 % worse scores below every sample within the bound.
    worse_nominal = {**better, "nom": agg(1.0, 0.06, 0.01)}
    assert score_against_reference(worse_nominal, ref, ["nom"])["value"] < -len(ref)
    fell_nominal = {**better, "nom": agg(0.0, 0.01, 0.01)}  # a nominal fall is outside the bound
    assert not score_against_reference(fell_nominal, ref, ["nom"])["nominal_ok"]
    lost = {**ref, "b": agg(0.0, 0.01, 0.01)}  # fell in b: a survival loss, however low its RMSEs
    assert score_against_reference(lost, ref, ["nom"])["losses"] == ["b"]
    assert score_against_reference(lost, ref, ["nom"])["value"] < 0.0
    # Eligible for the re-ranking's choice: the acceptance's rule on validation episodes.
    assert eligible(score_against_reference(ref, ref, ["nom"]))
    assert eligible(score_against_reference({**ref, "b": agg(1.0, 0.09, 0.04)}, ref, ["nom"]))
    assert not eligible(s)  # two wins, but a's RMSEs (walking where the reference fell) raise the sum
    assert not eligible(score_against_reference(lost, ref, ["nom"]))  # a survival loss
    assert not eligible(score_against_reference(worse_nominal, ref, ["nom"]))


def test_tune_runs_and_resumes(tmp_path, go2):
    """A 2-trial search on two 0.6 s scenarios completes (trial 0 = the untuned config, scored 0 without a
    run), writes its outputs, and a rerun with one more trial adds exactly one."""
    sc_file = tmp_path / "tiny.yaml"
    sc_file.write_text(TINY)
    out = tmp_path / "study"
    doc = tune("go2", sc_file, trials=2, seeds=1, out_dir=out, workers=1, progress=False)
    assert doc["study"]["complete"] == 2 and doc["study"]["nominal_scenarios"] == ["tiny_nominal"]
    for f in ("study.db", "study.json", "reference.json", "best_config.json", "history.png"):
        assert (out / f).is_file(), f
    assert check_params(json.loads((out / "best_config.json").read_text())["params"])
    doc = tune("go2", sc_file, trials=3, seeds=1, out_dir=out, workers=1, progress=False, resume=True)
    assert doc["study"]["complete"] == 3 and doc["study"]["trials"] == 3
    # The best config is a valid classical config of the robot.
    apply_params(go2, default_classical_config(go2), doc["params"])
    # Another study in the same folder is refused (one line, exit 2); --resume needs a study.
    code = main(["tune", "go2", "--scenario-file", str(sc_file), "--seeds", "2", "--out", str(out), "--no-progress"])
    assert code == 2
    code = main(["tune", "go2", "--scenario-file", str(sc_file), "--resume", "--out", str(tmp_path / "new")])
    assert code == 2
    _check_rerank(out, sc_file, doc)


def _check_rerank(out, sc_file, doc: dict) -> None:
    """Re-ranking the 3-trial study's top 2 on 2 seeds: the chosen config is the ranking's best by the same
    score, the untuned reference scores 0, seed 0 reproduces the study's episodes (bit-identical runs), an
    interrupted re-ranking reruns only the missing episodes and ranks the same, and a rerun runs nothing."""
    ranked = tune("go2", sc_file, trials=3, seeds=1, out_dir=out, workers=1, progress=False, rerank=2, rerank_seeds=2)
    rr = ranked["rerank"]
    assert rr["k"] == 2 and rr["seeds"] == [0, 1] and rr["study_best_trial"] == doc["study"]["best_trial"]
    ranking = json.loads((out / "rerank" / "ranking.json").read_text())
    rows = ranking["rows"]
    assert [r["trial"] for r in rows] == [r["trial"] for r in rr["rows"]]
    assert sorted(r["trial"] for r in rows) == [0, 1, 2]  # the top 2 and the untuned trial 0
    keys = [(not eligible(r["score"]), -r["score"]["value"]) for r in rows]
    assert keys == sorted(keys)  # eligible first, best first
    assert eligible(rows[0]["score"]) and eligible(ranking["reference"])
    assert ranked["params"] == rows[0]["params"] and rr["best_trial"] == rows[0]["trial"]
    assert ranked["score"] == rows[0]["score"] and ranked["study_score"] == doc["score"]
    assert ranking["reference"]["value"] == 0.0 and ranked["score"]["value"] >= 0.0  # never below the untuned
    assert (out / "rerank.md").read_text().count("\n| ") == 1 + 3  # separator, untuned row, 2 trials
    cache_file = out / "rerank" / "episodes.json"
    cache = json.loads(cache_file.read_text())
    assert len(cache) == 3 * 2 * 2  # (untuned + 2 trials) x 2 scenarios x 2 seeds
    # Seed 0 of every ranked trial is the study's episode again: survival and both RMSEs equal.
    import optuna

    study = optuna.load_study(study_name=ranked["study"]["name"], storage=f"sqlite:///{(out / 'study.db').resolve()}")
    for r in (r for r in rows if r["trial"] != 0):  # trial 0 was never run: it is the reference
        trial_score = study.trials[r["trial"]].user_attrs["score"]
        for sc, (surv, lin, yaw) in trial_score["scenarios"].items():
            ep = cache[_episode_key(r["params"], sc, 0)]
            assert (0.0 if ep["fell"] else 1.0) == surv
            assert ep["metrics"].get("lin_vel_rmse") == lin and ep["metrics"].get("yaw_rate_rmse") == yaw
    # Interrupted after the first trial's episodes: the missing ones run again, the ranking is the same.
    second = next(r["params"] for r in rows if r["trial"] != 0)
    kept = {
        k: v
        for k, v in cache.items()
        if k not in {_episode_key(second, sc, s) for sc in ("tiny_nominal", "tiny_low_friction") for s in (0, 1)}
    }
    assert len(kept) == len(cache) - 4
    cache_file.write_text(json.dumps(kept))
    again = tune("go2", sc_file, trials=3, seeds=1, out_dir=out, workers=1, progress=False, rerank=2, rerank_seeds=2)
    assert again["rerank"] == rr and again["params"] == ranked["params"]
    assert json.loads(cache_file.read_text()) == cache
    # Through the CLI, all cached: nothing runs (the cache file is not rewritten), the table is printed.
    mtime = cache_file.stat().st_mtime_ns
    argv = ["tune", "go2", "--scenario-file", str(sc_file), "--trials", "3", "--out", str(out), "--workers", "1"]
    assert main([*argv, "--rerank", "2", "--rerank-seeds", "2", "--no-progress"]) == 0
    assert cache_file.stat().st_mtime_ns == mtime
    _check_rerank_extra(out, sc_file, cache)


TINY_TURN_PUSH = """\
- name: tiny_turn_push
  duration_s: 0.6
  schedule: [[0, 0.2, 0, 0.5]]
  pushes: [{{t_s: 0.2, delta_v_mps: {dv}, direction_deg: 90.0, duration_s: 0.1}}]
"""


def _check_rerank_extra(out, sc_file, cache: dict) -> None:
    """``rerank_extra`` adds a file's scenarios to the re-ranking only: the study is the same (no trial
    runs), the 3 configs run the extra scenario on both seeds (6 episodes), the rows score all three
    scenarios and the command names the file; a changed definition of a scenario reruns its episodes
    (the cache is keyed by name); a name of the study's is refused."""
    extra = sc_file.parent / "turn_push.yaml"
    extra.write_text(TINY_TURN_PUSH.format(dv=0.3))
    kw = {"trials": 3, "seeds": 1, "out_dir": out, "workers": 1, "progress": False, "rerank": 2, "rerank_seeds": 2}
    doc = tune("go2", sc_file, **kw, rerank_extra=extra)
    assert doc["study"]["complete"] == 3
    assert doc["rerank"]["scenarios"] == ["tiny_nominal", "tiny_low_friction", "tiny_turn_push"]
    assert doc["rerank"]["extra_scenario_file"] == str(extra)
    assert doc["study"]["command"].endswith(f"--rerank-extra-scenarios {extra}")
    ranking = json.loads((out / "rerank" / "ranking.json").read_text())
    assert all(set(r["score"]["scenarios"]) == set(doc["rerank"]["scenarios"]) for r in ranking["rows"])
    grown = json.loads((out / "rerank" / "episodes.json").read_text())
    assert len(grown) == len(cache) + 3 * 2 and all(grown[k] == v for k, v in cache.items())
    # A stronger push under the same name: its 6 episodes run again (the base moves more), the rest stay.
    extra.write_text(TINY_TURN_PUSH.format(dv=1.0))
    tune("go2", sc_file, **kw, rerank_extra=extra)
    again = json.loads((out / "rerank" / "episodes.json").read_text())
    changed = [k for k in grown if again[k] != grown[k]]
    assert len(again) == len(grown) and changed and all(grown[k]["scenario"] == "tiny_turn_push" for k in changed)
    with pytest.raises(ValueError, match="in the study's file too"):
        tune("go2", sc_file, **kw, rerank_extra=sc_file)


def test_tune_on_several_scenario_files(tmp_path):
    """Two ``--scenario-file``s are one study of both files' scenarios (in order; the reference runs all of
    them, the command names both files), the same study as one file holding both (the fingerprint is what
    runs, not where it is written), and one file in a list is the study of that file alone."""
    first, second = tmp_path / "a.yaml", tmp_path / "b.yaml"
    nominal, low_friction = TINY.split("- name: tiny_low_friction")
    first.write_text(nominal)
    second.write_text("- name: tiny_low_friction" + low_friction)
    out = tmp_path / "two"
    argv = ["tune", "go2", "--scenario-file", str(first), "--scenario-file", str(second), "--trials", "1"]
    assert main([*argv, "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    desc = json.loads((out / "study.json").read_text())
    assert list(desc["scenarios"]) == ["tiny_nominal", "tiny_low_friction"]
    assert desc["scenario_file"] == [str(first), str(second)]
    ref = json.loads((out / "reference.json").read_text())
    assert set(ref["aggregates"]) == {"tiny_nominal", "tiny_low_friction"} and ref["nominal"] == ["tiny_nominal"]
    doc = json.loads((out / "best_config.json").read_text())
    assert f"--scenario-file {first} --scenario-file {second} --trials 1" in doc["study"]["command"]
    # The same scenarios from one file: the same study (it continues; nothing runs, the reference stays).
    both = tmp_path / "both.yaml"
    both.write_text(TINY)
    (out / "reference.json").write_text(json.dumps({**ref, "marker": 1}))
    tune("go2", both, trials=1, seeds=1, out_dir=out, workers=1, progress=False, resume=True)
    assert json.loads((out / "reference.json").read_text())["marker"] == 1
    # One file in a list: that file's study, described as before (a path, not a list).
    one = tmp_path / "one"
    tune("go2", [both], trials=1, seeds=1, out_dir=one, workers=1, progress=False)
    assert json.loads((one / "study.json").read_text())["scenario_file"] == str(both)
    assert json.loads((one / "study.json").read_text())["fingerprint"] == desc["fingerprint"]


def test_restrict_space(go2):
    """A restricted space drops the fixed parameters and narrows each range around the centre by the
    factor, never past the declared range; bad restrictions are refused."""
    center = untuned_values(default_classical_config(go2))
    full = {p.name: p for p in SEARCH_SPACE}
    space = restrict_space(center, {"wbc_mu_ratio": 1.0, "gait_period": 0.9}, 1.5)
    names = [p.name for p in space]
    assert names == [n for n in full if n not in ("wbc_mu_ratio", "gait_period")]
    for p in space:
        c, q = center[p.name], full[p.name]
        assert p.low == pytest.approx(max(q.low, c / 1.5)) and p.high == pytest.approx(min(q.high, c * 1.5))
        assert q.low <= p.low < c < p.high <= q.high and p.log == q.log and p.kind == q.kind
    assert restrict_space(center) == SEARCH_SPACE
    narrow = {p.name: p for p in restrict_space(center, local=1.5)}
    assert narrow["wbc_mu_ratio"].high == 1.0 and narrow["wbc_mu_ratio"].low == pytest.approx(0.7)  # 1/1.5 < 0.7
    for bad, match in (
        ({"fixed": {"nope": 1.0}}, "unknown parameter"),
        ({"fixed": {"kp_stance": 9.0}}, "outside its range"),
        ({"local": 1.0}, "> 1"),
        ({"local": float("nan")}, "> 1"),
        ({"fixed": dict.fromkeys(full, 1.0) | {"wbc_mu_ratio": 1.0}}, "nothing to search"),
    ):
        with pytest.raises(ValueError, match=match):
            restrict_space(center, **bad)


def test_restricted_tune(tmp_path, go2):
    """A search with a fixed parameter and a local factor: a study of its own (another fingerprint than the
    unrestricted one), trial 0 the untuned point, every sample inside the narrowed ranges with the fixed
    value in its parameters, and the command written with both options."""
    sc_file = tmp_path / "tiny.yaml"
    sc_file.write_text(TINY.replace("0.6", "0.3"))
    out = tmp_path / "restricted"
    argv = ["tune", "go2", "--scenario-file", str(sc_file), "--trials", "3", "--workers", "1", "--no-progress"]
    assert main([*argv, "--fix", "kd_swing=1.25", "--local", "1.2", "--out", str(out)]) == 0
    desc = json.loads((out / "study.json").read_text())
    assert desc["fixed"] == {"kd_swing": 1.25} and desc["local"] == 1.2
    assert "kd_swing" not in [p["name"] for p in desc["search_space"]]
    import optuna

    study = optuna.load_study(study_name=None, storage=f"sqlite:///{(out / 'study.db').resolve()}")
    center = untuned_values(default_classical_config(go2))
    assert study.trials[0].params == {k: v for k, v in center.items() if k != "kd_swing"}
    assert study.trials[0].user_attrs["fixed"] == {"kd_swing": 1.0}  # the untuned config, not the fixed value
    for t in study.trials[1:]:
        assert t.user_attrs["fixed"] == {"kd_swing": 1.25}
        for name, x in t.params.items():
            assert center[name] / 1.2 - 1e-9 <= x <= center[name] * 1.2 + 1e-9, name
    doc = json.loads((out / "best_config.json").read_text())
    assert doc["params"]["kd_swing"] == (1.0 if doc["study"]["best_trial"] == 0 else 1.25)
    assert doc["study"]["command"].endswith("--fix kd_swing=1.25 --local 1.2")
    # The unrestricted search of the same scenarios is another study: refused in this folder.
    assert main([*argv, "--out", str(out)]) == 2


def test_is_nominal():
    from hwbc.scenarios import Scenario

    assert is_nominal(Scenario("n", 1.0, ((0.0, 0.3, 0.0, 0.0),), description="d"))
    assert is_nominal(Scenario("t", 1.0, ((0.0, 0.3, 0.0, 0.0),), state="truth"))  # the state perturbs nothing
    assert not is_nominal(Scenario("f", 1.0, friction_scale=0.5))
    assert not is_nominal(replace(Scenario("l", 1.0), latency_s=0.01))


@pytest.mark.parametrize(
    ("argv", "contains"),
    [
        (["tune", "go3", "--scenario-file", VAL], "unknown robot 'go3'"),
        (["tune", "go2", "--scenario-file", "nope.yaml"], "scenario file not found"),
        (["tune", "go2", "--scenario-file", VAL, "--controller", "hybrid"], "classical"),
        (["tune", "go2", "--scenario-file", VAL, "--trials", "0"], "--trials"),
        (["tune", "go2", "--scenario-file", VAL, "--rerank", "-1"], "--rerank"),
        (["tune", "go2", "--scenario-file", VAL, "--rerank", "2", "--rerank-seeds", "1"], "--rerank-seeds"),
        (
            ["tune", "go2", "--scenario-file", VAL, "--seeds", "3", "--rerank", "2"],
            "--rerank-seeds must exceed --seeds",
        ),
        (["tune", "go2", "--scenario-file", VAL, "--rerank-extra-scenarios", VAL], "needs --rerank"),
        (["tune", "go2", "--scenario-file", VAL, "--rerank", "2", "--rerank-extra-scenarios", VAL], "study's file"),
        (["tune", "go2", "--scenario-file", VAL, "--rerank", "2", "--rerank-extra-scenarios", "x.yaml"], "not found"),
        (["tune", "go2"], "--scenario-file"),
        (["tune", "go2", "--scenario-file", VAL, "--fix", "nope=1"], "unknown parameter 'nope'"),
        (["tune", "go2", "--scenario-file", VAL, "--fix", "wbc_mu_ratio"], "NAME=VALUE"),
        (["tune", "go2", "--scenario-file", VAL, "--fix", "wbc_mu_ratio=2"], "outside its range"),
        (["tune", "go2", "--scenario-file", VAL, "--fix", "contact_mu=0.3"], "not tunable"),
        (["tune", "go2", "--scenario-file", VAL, "--local", "1"], "must be > 1"),
        (["tune", "go2", "--scenario-file", VAL, "--scenario-file", VAL], "in two of the files"),
        (["tune", "go2", "--scenario-file", VAL, "--scenario-file", "nope.yaml"], "scenario file not found"),
        (["tune", "go2", "--scenario-file", VAL, "--rerank-include", "wbc/tuned/go2.json"], "needs --rerank"),
        (["tune", "go2", "--scenario-file", VAL, "--rerank", "2", "--rerank-include", "x.json"], "file not found"),
        (
            ["tune", "go2", "--scenario-file", VAL, "--rerank", "2", "--rerank-include", "wbc/tuned/g1.json"],
            "tuned parameters for 'g1', not 'go2'",
        ),
        (
            ["tune", "go2", "--scenario-file", VAL, "--rerank", "2"] + ["--rerank-include", "wbc/tuned/go2.json"] * 2,
            "given twice",
        ),
    ],
)
def test_tune_cli_bad_input(argv, contains, capsys, tmp_path):
    code = main([*argv, "--out", str(tmp_path / "o")])
    _, err = capsys.readouterr()
    assert code == 2
    lines = [ln for ln in err.strip().splitlines() if ln]
    assert contains in lines[-1]
    assert not (tmp_path / "o").exists()


def test_default_true_makes_classical_the_tuned_config(tmp_path, monkeypatch, go2):
    """A tuned file with ``"default": true`` makes ``classical`` (and ``classical_config(robot)``) the tuned
    config, ``classical_untuned`` still the profile's; ``"default": false`` leaves ``classical`` untuned;
    the hybrid keeps its training base (untuned) either way.
    The shipped file is copied into a temporary tuned folder, so this holds whatever it says."""
    import wbc.search_space as ss

    shipped = json.loads((TUNED_DIR / "go2.json").read_text())
    monkeypatch.setattr(ss, "TUNED_DIR", tmp_path)
    untuned = default_classical_config(go2)
    tuned = scheduled_config(go2, untuned, shipped["params"], shipped.get("speed_schedule_mps"))
    assert tuned != untuned
    for default in (True, False):
        (tmp_path / "go2.json").write_text(json.dumps({**shipped, "default": default}))
        expected = tuned if default else untuned
        assert classical_config(go2) == expected
        assert make_controller("classical", go2).config == expected
        assert make_controller("classical_tuned", go2).config == tuned
        assert make_controller("classical_untuned", go2).config == untuned
        # The shipped residual runs on the base it was trained on (its metadata: the full-rate untuned
        # config), whatever the tuned file says: the hybrid row's base does not move with the default.
        assert make_controller("hybrid", go2).classical.config == untuned


def test_shipped_tuned_file_matches_search_space():
    """Every shipped tuned file names every searched parameter, inside its range (a space change that
    leaves a file stale fails here), and records the study and, when re-ranked, the seeds it ranked on."""
    for f in TUNED_DIR.glob("*.json"):
        data = load_tuned(f.stem)
        assert set(data["params"]) == {p.name for p in SEARCH_SPACE}, f
        raw = json.loads(f.read_text())
        assert raw["robot"] == f.stem and "command" in raw["study"]
        if "rerank" in raw:
            assert raw["rerank"]["best_trial"] == raw["rerank"]["rows"][0]["trial"]
            assert len(raw["rerank"]["seeds"]) > len(raw["study"]["seeds"])


# Trial 39 of the session-8 Go2 study (wbc/tuned/go2.json's parameters, rounded): written out, so that this
# test does not move when the shipped file does.
TRIAL39 = {
    "wbc_mu_ratio": 0.8900,
    "mpc_w_orientation": 0.3537,
    "mpc_w_position": 2.7877,
    "mpc_w_angular_velocity": 0.3797,
    "mpc_w_linear_velocity": 0.6662,
    "mpc_alpha": 2.6909,
    "wbc_kp_base": 0.6503,
    "wbc_kp_base_rot": 0.7833,
    "wbc_kp_swing": 0.8254,
    "wbc_w_swing": 0.2771,
    "wbc_w_force": 2.7476,
    "wbc_w_posture": 0.5367,
    "kp_stance": 0.5961,
    "kd_stance": 0.9055,
    "kp_swing": 0.6736,
    "kd_swing": 0.8436,
    "swing_height": 1.2229,
    "raibert_gain": 0.3774,
    "gait_period": 1.0153,
}
SCHEDULE = [0.6, 1.2]  # [m/s] tuned up to 0.6, untuned from 1.2 (the shipped Go2 file's)
# One scenario below the schedule's first level (0.4 m/s: the tuned parameters run unblended) and one
# above it (0.8 m/s: a blend towards the untuned settings), both perturbed (no nominal bound).
TINY_INCLUDE = """\
- name: tiny_latency
  duration_s: 0.6
  schedule: [[0, 0.4, 0, 0]]
  latency_s: 0.015
- name: tiny_fast_low_friction
  duration_s: 0.6
  schedule: [[0, 0.8, 0, 0.2]]
  friction_scale: 0.37
"""


def test_rerank_include(tmp_path, monkeypatch):
    """``rerank_include``: a scheduled and an unscheduled tuned file (the same parameters) are two more
    rows of the re-ranking, scored by the same rule on the same scenarios and seeds. The study is the same
    (fingerprint, trials) and only the new rows run (the cached episodes stay); the scheduled row's
    episodes are, bit for bit, what ``hwbc compare``'s runner gives for ``classical_tuned`` with that file
    shipped; the two rows share no episode and differ exactly where the command exceeds the schedule's
    first level; the scheduled row wins both scenarios and is chosen, and ``best_config.json`` carries its
    schedule (a file ``load_tuned`` reads back to the same controller config); without the option the
    choice is a study row again, with no schedule."""
    import wbc.search_space as ss

    sc_file = tmp_path / "tiny.yaml"
    sc_file.write_text(TINY_INCLUDE)
    scheduled, plain = tmp_path / "scheduled.json", tmp_path / "plain.json"
    scheduled.write_text(json.dumps({"robot": "go2", "params": TRIAL39, "speed_schedule_mps": SCHEDULE}))
    plain.write_text(json.dumps({"robot": "go2", "params": TRIAL39}))
    out = tmp_path / "study"
    kw = {"trials": 2, "seeds": 1, "out_dir": out, "workers": 1, "progress": False, "rerank": 1, "rerank_seeds": 2}
    before = tune("go2", sc_file, **kw)
    assert "speed_schedule_mps" not in before and "include" not in before["rerank"]
    fingerprint = json.loads((out / "study.json").read_text())["fingerprint"]
    cache_file = out / "rerank" / "episodes.json"
    cache = json.loads(cache_file.read_text())
    assert len(cache) == 2 * 2 * 2  # (untuned + trial 1) x 2 scenarios x 2 seeds
    ranking_before = json.loads((out / "rerank" / "ranking.json").read_text())

    argv = ["tune", "go2", "--scenario-file", str(sc_file), "--trials", "2", "--out", str(out), "--workers", "1"]
    argv += ["--rerank", "1", "--rerank-seeds", "2", "--no-progress"]
    assert main([*argv, "--rerank-include", str(scheduled), "--rerank-include", str(plain)]) == 0
    doc = json.loads((out / "best_config.json").read_text())
    assert json.loads((out / "study.json").read_text())["fingerprint"] == fingerprint
    assert doc["study"]["complete"] == 2 and doc["study_score"] == before["study_score"]
    grown = json.loads(cache_file.read_text())
    assert len(grown) == len(cache) + 2 * 2 * 2 and all(grown[k] == v for k, v in cache.items())

    scs = {k: s.scaled("go2") for k, s in load_scenarios(sc_file).items()}
    tuned_dir = tmp_path / "tuned"
    tuned_dir.mkdir()
    (tuned_dir / "go2.json").write_text(scheduled.read_text())
    monkeypatch.setattr(ss, "TUNED_DIR", tuned_dir)
    for name, sc in scs.items():
        for seed in (0, 1):
            ep = grown[_episode_key(TRIAL39, name, seed, SCHEDULE)]
            ref = _slim(run_job(EpisodeJob(0, "go2", "classical_tuned", sc, seed, {}, 0.002)))
            assert ep == {**ref, "controller": "classical"}, (name, seed)
            unscheduled = grown[_episode_key(TRIAL39, name, seed)]
            # Below the first level (0.65 m/s) the scheduled config is the tuned one; above, a blend.
            same = ep["metrics"] == unscheduled["metrics"]
            assert same == (name == "tiny_latency"), (name, seed)

    ranking = json.loads((out / "rerank" / "ranking.json").read_text())
    assert ranking["include"] == [str(scheduled), str(plain)]
    rows = ranking["rows"]
    assert [r["trial"] for r in rows].count(None) == 2 and sorted(
        r["trial"] for r in rows if r["trial"] is not None
    ) == [0, 1]
    keys = [(not eligible(r["score"]), -r["score"]["value"]) for r in rows]
    assert keys == sorted(keys)
    best = rows[0]
    assert best["file"] == str(scheduled) and best["speed_schedule_mps"] == SCHEDULE
    assert best["score"]["wins"] == ["tiny_latency", "tiny_fast_low_friction"] and eligible(best["score"])
    row_plain = next(r for r in rows if r.get("file") == str(plain))
    assert "speed_schedule_mps" not in row_plain and row_plain["score"]["wins"] == ["tiny_latency"]
    # The untuned row is the same episodes as before the option: the reference did not move.
    assert ranking["reference"] == ranking_before["reference"]
    assert [r for r in rows if r["trial"] is not None] == ranking_before["rows"]  # the study's rows, unmoved
    assert doc["params"] == TRIAL39 and doc["speed_schedule_mps"] == SCHEDULE and doc["score"] == best["score"]
    assert doc["rerank"]["best_trial"] is None and doc["rerank"]["best_file"] == str(scheduled)
    assert doc["study"]["command"].endswith(f"--rerank-include {scheduled} --rerank-include {plain}")
    md = (out / "rerank.md").read_text()
    assert f"Chosen (the best eligible): {scheduled} (speed schedule 0.6-1.2 m/s)" in md
    assert "\n| trial or file | study score" in md  # the first column names files too
    assert md.count("\n| ") == 1 + 4 and f"| {plain} | – |" in md
    # best_config.json is a tuned file as is: read back, it builds the scored controller's config.
    go2 = load_robot("go2")
    back = load_tuned("go2", out / "best_config.json")
    expected = scheduled_config(go2, default_classical_config(go2), TRIAL39, SCHEDULE)
    assert classical_config(go2, params=back["params"], speed_schedule_mps=back["speed_schedule_mps"]) == expected

    # Without the option again (all cached): a study row is chosen, and best_config.json has no schedule.
    mtime = cache_file.stat().st_mtime_ns
    again = tune("go2", sc_file, **kw)
    assert cache_file.stat().st_mtime_ns == mtime
    assert "speed_schedule_mps" not in again and again["rerank"]["best_trial"] == before["rerank"]["best_trial"]
    assert again["params"] == before["params"]


def test_episode_key_of_unscheduled_configs_is_unchanged():
    """The re-ranking cache's key of a config without a schedule is the one from before schedules (the
    committed studies' rerank/episodes.json stay valid); a schedule makes another key."""
    p = {"wbc_mu_ratio": 0.9, "mpc_alpha": 2.0}
    assert _episode_key(None, "val_nominal", 0) == "776f341c3700b06f"
    assert _episode_key(p, "val_push", 2) == "4bd0bd5db3c81e6b"
    assert _episode_key(p, "val_push", 2, None) == "4bd0bd5db3c81e6b"
    assert _episode_key(p, "val_push", 2, [0.6, 1.2]) not in (
        "4bd0bd5db3c81e6b",
        _episode_key(p, "val_push", 2, [0.6, 1.3]),
    )


@pytest.mark.parametrize(
    ("content", "contains"),
    [
        ({"robot": "go2", "params": {"wbc_mu_ratio": 3.0}}, "outside its range"),
        ({"robot": "go2", "params": {"bogus": 1.0}}, "unknown parameter 'bogus'"),
        ({"params": {"contact_mu": 0.4}}, "not tunable"),
        ({"robot": "go2", "params": {"wbc_mu_ratio": 0.9}, "speed_schedule_mps": [1.2, 0.6]}, "speed_schedule_mps"),
        ({"robot": "go2"}, "'params' mapping"),
        ("{", "not valid JSON"),
    ],
)
def test_rerank_include_bad_file(content, contains, capsys, tmp_path):
    """A bad ``--rerank-include`` file: one line naming the option and the file's fault, exit 2, nothing
    written (checked before the study folder is touched)."""
    f = tmp_path / "bad.json"
    f.write_text(content if isinstance(content, str) else json.dumps(content))
    argv = ["tune", "go2", "--scenario-file", VAL, "--rerank", "2", "--rerank-include", str(f)]
    code = main([*argv, "--out", str(tmp_path / "o")])
    _, err = capsys.readouterr()
    assert code == 2
    lines = [ln for ln in err.strip().splitlines() if ln]
    assert "--rerank-include" in lines[-1] and contains in lines[-1]
    assert not (tmp_path / "o").exists()
