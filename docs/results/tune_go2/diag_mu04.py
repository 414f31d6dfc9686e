"""Diagnosis on validation only (not a selection step): trial 39 with contact_mu 0.4 scored like a re-ranked row
(9 validation scenarios x seeds 0-2, against the cached untuned episodes)."""

import json

from hwbc.compare import EpisodeJob, _run_all, aggregate
from hwbc.scenarios import load_scenarios
from hwbc.tune import _episode_key, _slim, eligible, is_nominal, score_against_reference


def main() -> None:
    scs = {
        k: s.scaled("go2")
        for f in ("examples/validation_scenarios.yaml", "examples/validation_turn_push.yaml")
        for k, s in load_scenarios(f).items()
    }
    cache = json.load(open("out/tune_go2/rerank/episodes.json"))
    # Trial 39 with contact_mu at the profile's 0.4: since session 8b, trial 39 projected (contact_mu is not
    # tunable any more; wbc.search_space.project_params). The same config as the run recorded here.
    import optuna

    from wbc.search_space import project_params

    study = optuna.load_study(study_name="go2-classical-c008129eb0eb", storage="sqlite:///out/tune_go2/study.db")
    params = project_params(next(t for t in study.trials if t.number == 39).params)
    pairs = [(sc, seed) for sc in scs for seed in range(3)]
    jobs = [
        EpisodeJob(i, "go2", "classical", scs[sc], seed, {"params": params}, 0.002)
        for i, (sc, seed) in enumerate(pairs)
    ]
    eps = [_slim(e) for e in _run_all(jobs, 2, progress=False)]
    ref = [cache[_episode_key(None, sc, seed)] for sc, seed in pairs]
    agg = lambda e: {sc: by["classical"] for sc, by in aggregate(e).items()}  # noqa: E731
    nominal = [k for k, s in scs.items() if is_nominal(s)]
    s = score_against_reference(agg(eps), agg(ref), nominal)
    print(
        json.dumps(
            {
                k: s[k]
                for k in (
                    "value",
                    "wins",
                    "losses",
                    "survived",
                    "tracking_sum",
                    "reference_tracking_sum",
                    "nominal_ratio",
                )
            }
        )
    )
    print("eligible", eligible(s))
    for sc, v in s["scenarios"].items():
        print(sc, [round(x, 3) for x in v])
    print("falls", [(e["scenario"], e["seed"], e["fall_time_s"]) for e in eps if e["fell"]])
    json.dump({"params": params, "score": s, "episodes": eps}, open("out/diag_mu04_rerank.json", "w"), indent=1)


if __name__ == "__main__":
    main()
