"""Training-curve summary of a run folder: a PNG and a markdown table from its TensorBoard events.

python -m rl_residual.summary RUN_DIR [--out DIR]
python -m rl_residual.summary STAGE1_DIR:450 STAGE2_DIR:850 STAGE3_DIR --out DIR

Several folders are the stages of one policy, each resumed from the previous one's last checkpoint:
``DIR:N`` keeps that stage's iterations up to N (the checkpoint the next stage resumed from); each
stage contributes only the iterations after the previous stage's bound.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from robots.io import atomic_write_json, finite_json

__all__ = ["summarize_run"]

_CURVES = (
    ("Train/mean_reward", "mean episode reward"),
    ("Train/mean_episode_length", "mean episode length [steps]"),
    ("/episode/fall_rate", "fall rate of finished episodes"),
    ("/reward/track_lin_vel", "linear-velocity tracking term"),
)

#: rsl-rl-lib 6 renamed rsl_rl's logger tags (``Train/`` -> ``Training/``, ``Perf/`` -> ``Performance/``,
#: ``total_fps`` -> ``steps_per_second``). Runs of either version are read under the older names, the ones
#: the summaries shipped with the policies use.
_TAG_ALIASES = {
    "Training/mean_reward": "Train/mean_reward",
    "Training/mean_episode_length": "Train/mean_episode_length",
    "Performance/collection_time": "Perf/collection_time",
    "Performance/learning_time": "Perf/learning_time",
    "Performance/steps_per_second": "Perf/total_fps",
}


def _scalars(run_dir: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    files = sorted(run_dir.glob("**/events.out.tfevents.*"))
    if not files:
        raise FileNotFoundError(f"no TensorBoard events under {run_dir}")
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for f in files:
        acc = EventAccumulator(str(f), size_guidance={"scalars": 0})
        acc.Reload()
        for raw_tag in acc.Tags()["scalars"]:
            ev = acc.Scalars(raw_tag)
            tag = _TAG_ALIASES.get(raw_tag, raw_tag)
            steps, values = np.array([e.step for e in ev]), np.array([e.value for e in ev])
            if tag in out:
                steps, values = np.concatenate([out[tag][0], steps]), np.concatenate([out[tag][1], values])
            out[tag] = (steps, values)
    return out


def _parse_stage(stage: str | Path | tuple[str | Path, int | None]) -> tuple[Path, int | None]:
    if isinstance(stage, tuple):
        return Path(stage[0]), stage[1]
    text = str(stage)
    head, sep, tail = text.rpartition(":")
    if sep and tail.isdigit():
        return Path(head), int(tail)
    return Path(text), None


def _stage_scalars(stages: list[tuple[Path, int | None]]) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], list[int]]:
    """Scalars of consecutive stages: stage k keeps the steps in (bound_{k-1}, bound_k]."""
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    if any(hi is None for _, hi in stages[:-1]):
        raise ValueError("every stage but the last needs its bound DIR:N (the checkpoint the next one resumed from)")
    lo, bounds = -1, []
    for run_dir, hi in stages:
        for tag, (steps, values) in _scalars(run_dir).items():
            keep = (steps > lo) & (steps <= (hi if hi is not None else np.inf))
            if tag in out:
                out[tag] = (np.concatenate([out[tag][0], steps[keep]]), np.concatenate([out[tag][1], values[keep]]))
            else:
                out[tag] = (steps[keep], values[keep])
        if hi is not None:
            bounds.append(hi)
            lo = hi
    return out, bounds


def summarize_run(
    run_dir: str | Path | list,
    out_dir: str | Path | None = None,
    window: int = 20,
    marks: list[int] | None = None,
) -> dict:
    """Write ``training_curve.png`` and ``training_summary.json`` for a run; return the summary.

    ``run_dir`` is one run folder, or a list of stages (``"DIR:N"`` strings or ``(dir, N)`` pairs, the
    last bound optional; see the module docstring). The summary holds, for each curve, the mean over
    the first and last ``window`` iterations, and the iteration count and wall time (from rsl_rl's
    per-iteration collection and learning times). The plot draws each curve and its ``window``-iteration
    running mean, with dashed lines at ``marks`` (iterations; default: every stage bound): a run made of
    resumable chunks of one stage marks only where its configs changed.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stages = [_parse_stage(x) for x in (run_dir if isinstance(run_dir, list) else [run_dir])]
    out_dir = Path(out_dir or stages[-1][0])
    out_dir.mkdir(parents=True, exist_ok=True)
    s, bounds = _stage_scalars(stages)
    summary: dict = {"run": [f"{d}:{n}" if n is not None else str(d) for d, n in stages]}
    if len(stages) == 1:
        summary["run"] = summary["run"][0]
    if marks is not None:
        summary["marks"] = [int(m) for m in marks]
    fig, axes = plt.subplots(1, len(_CURVES), figsize=(4 * len(_CURVES), 3.2))
    for ax, (tag, label) in zip(axes, _CURVES, strict=True):
        if tag not in s:
            ax.set_visible(False)
            continue
        steps, values = s[tag]
        order = np.argsort(steps)
        steps, values = steps[order], values[order]
        ax.plot(steps, values, lw=0.6, alpha=0.35 if len(values) > window else 1.0)
        if len(values) > window:
            # The running mean: a per-iteration fall rate over a handful of finished episodes is 0 or 1.
            mean = np.convolve(values, np.ones(window) / window, mode="valid")
            ax.plot(steps[window - 1 :], mean, lw=1.2, color="C0")
        for b in bounds[: len(stages) - 1] if marks is None else marks:
            ax.axvline(b, color="k", lw=0.6, ls="--", alpha=0.5)
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("iteration")
        ax.grid(alpha=0.3)
        summary[tag] = {"first": float(values[:window].mean()), "last": float(values[-window:].mean())}
    if "Perf/collection_time" in s and "Perf/learning_time" in s:
        summary["iterations"] = len(s["Perf/collection_time"][1])
        summary["wall_time_s"] = float(s["Perf/collection_time"][1].sum() + s["Perf/learning_time"][1].sum())
    if "Perf/total_fps" in s:
        summary["env_steps_per_s_median"] = float(np.median(s["Perf/total_fps"][1]))
    fig.tight_layout()
    fig.savefig(out_dir / "training_curve.png", dpi=110)
    plt.close(fig)
    atomic_write_json(out_dir / "training_summary.json", summary, indent=2)
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir", nargs="+", help="run folder, or the stages DIR:N ... of one policy")
    parser.add_argument("--out", default=None, help="output folder (default: the (last) run folder)")
    parser.add_argument(
        "--marks",
        type=_iterations,
        default=None,
        help="comma-separated iterations to mark with dashed lines (default: every stage bound)",
    )
    args = parser.parse_args()
    try:
        summary = summarize_run(args.run_dir, args.out, marks=args.marks)
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(f"error: {e}") from None
    print(json.dumps(finite_json(summary), indent=2, allow_nan=False))


def _iterations(text: str) -> list[int]:
    try:
        marks = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated iterations, got {text!r}") from None
    if any(m < 0 for m in marks):
        raise argparse.ArgumentTypeError(f"iterations must be >= 0, got {text!r}")
    return marks


if __name__ == "__main__":
    main()
