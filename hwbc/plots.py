"""Plots and the side-by-side video of a comparison (reads the dict :func:`hwbc.compare.compare` writes).

Uses matplotlib's object API (``Figure``, Agg canvas) so nothing depends on a display or on pyplot state.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

__all__ = ["plot_all", "plot_metric_bars", "plot_survival", "plot_velocity_tracking", "side_by_side_video"]

#: Metrics drawn as bars per scenario (those with no value for any controller are skipped).
BAR_METRICS = (
    "lin_vel_rmse",
    "yaw_rate_rmse",
    "cost_of_transport",
    "torque_rms",
    "joint_power_mean",
    "foot_slip",
    "q_des_rate_rms_50hz",
    "control_ms_median",
    "max_impulse_survived_Ns",
)

_UNITS = {
    "lin_vel_rmse": "m/s",
    "yaw_rate_rmse": "rad/s",
    "cost_of_transport": "-",
    "torque_rms": "N m",
    "joint_power_mean": "W",
    "foot_slip": "m/s",
    "q_des_rate_rms_50hz": "rad/s",
    "control_ms_median": "ms",
    "max_impulse_survived_Ns": "N s",
}


def _colors(n: int) -> list:
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return [cmap(i % 10) for i in range(n)]


def plot_velocity_tracking(traces: dict[str, dict], path: str | Path, title: str = "") -> Path:
    """vx, vy (heading frame, [m/s]) and yaw rate ([rad/s]) of each controller against the command.

    Args:
        traces: controller -> ``{"t": (T,), "cmd": (T, 3), "v": (T, 3)}`` (see :func:`hwbc.compare.velocity_trace`).
        path: PNG file.
    """
    fig = Figure(figsize=(10, 7), constrained_layout=True)
    axes = fig.subplots(3, 1, sharex=True)
    labels = ("vx [m/s]", "vy [m/s]", "yaw rate [rad/s]")
    cmd_drawn = False
    for (ctrl, tr), color in zip(traces.items(), _colors(len(traces)), strict=True):
        t, cmd, v = np.asarray(tr["t"]), np.asarray(tr["cmd"]), np.asarray(tr["v"])
        if len(t) == 0:
            continue
        for k, ax in enumerate(axes):
            if not cmd_drawn:
                ax.plot(t, cmd[:, k], "k--", lw=1.5, label="command")
            ax.plot(t, v[:, k], color=color, lw=1.2, label=ctrl)
        cmd_drawn = True
    for ax, lab in zip(axes, labels, strict=True):
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title or "velocity tracking (0.2 s moving average)")
    p = Path(path)
    fig.savefig(p, dpi=110)
    return p


def plot_metric_bars(
    by_controller: dict[str, dict], path: str | Path, title: str = "", metrics: Sequence[str] = BAR_METRICS
) -> Path | None:
    """Bars (mean, std error bar) of each metric for each controller in one scenario.

    Args:
        by_controller: ``aggregates[scenario]``: controller -> metric -> ``{"mean", "std"}``.
    Returns:
        The PNG path, or None when no metric has a value.
    """
    ctrls = list(by_controller)
    shown = [m for m in metrics if any((by_controller[c].get(m) or {}).get("mean") is not None for c in ctrls)]
    if not shown:
        return None
    ncol = min(3, len(shown))
    nrow = int(np.ceil(len(shown) / ncol))
    fig = Figure(figsize=(4 * ncol, 2.8 * nrow + 0.6), constrained_layout=True)
    axes = np.atleast_1d(fig.subplots(nrow, ncol)).ravel()
    colors = _colors(len(ctrls))
    for ax, m in zip(axes, shown, strict=False):
        means = [(by_controller[c].get(m) or {}).get("mean") for c in ctrls]
        stds = [(by_controller[c].get(m) or {}).get("std") for c in ctrls]
        x = np.arange(len(ctrls))
        ax.bar(
            x,
            [0.0 if v is None else v for v in means],
            yerr=[0.0 if s is None else s for s in stds],
            color=colors,
            capsize=3,
        )
        for xi, v in zip(x, means, strict=True):
            if v is None:
                ax.text(xi, 0.0, "n/a", ha="center", va="bottom", fontsize=8)
        ax.set_xticks(x, ctrls, rotation=20, fontsize=8)
        ax.set_title(f"{m} [{_UNITS.get(m, '')}]", fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    for ax in axes[len(shown) :]:
        ax.set_visible(False)
    fig.suptitle(title)
    p = Path(path)
    fig.savefig(p, dpi=100)
    return p


def plot_survival(aggregates: dict, controllers: Sequence[str], path: str | Path, title: str = "") -> Path:
    """Survival rate of each controller in each scenario (grouped bars)."""
    scs = list(aggregates)
    fig = Figure(figsize=(max(6, 1.3 * len(scs) * max(1, len(controllers)) / 2), 3.5), constrained_layout=True)
    ax = fig.subplots()
    width = 0.8 / max(1, len(controllers))
    x = np.arange(len(scs))
    for i, (c, color) in enumerate(zip(controllers, _colors(len(controllers)), strict=True)):
        rates = [aggregates[s].get(c, {}).get("survival_rate", np.nan) for s in scs]
        ax.bar(x + (i - (len(controllers) - 1) / 2) * width, rates, width, label=c, color=color)
    ax.set_xticks(x, scs, rotation=15)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("survival rate")
    ax.legend(fontsize=8)
    ax.set_title(title or "survival rate per scenario")
    p = Path(path)
    fig.savefig(p, dpi=100)
    return p


def plot_all(results: dict, out_dir: str | Path) -> list[Path]:
    """Every plot of a comparison into ``out_dir``: ``velocity_tracking.png``, ``survival.png`` and
    ``metrics_<scenario>.png``."""
    out = Path(out_dir)
    meta, agg = results["meta"], results["aggregates"]
    written: list[Path] = []
    tr = results.get("traces", {})
    if tr.get("controllers"):
        written.append(
            plot_velocity_tracking(
                tr["controllers"],
                out / "velocity_tracking.png",
                f"{meta['robot']}: velocity tracking on '{tr['scenario']}' (seed {tr['seed']}, 0.2 s moving average)",
            )
        )
    written.append(plot_survival(agg, meta["controllers"], out / "survival.png", f"{meta['robot']}: survival rate"))
    for sc, by_ctrl in agg.items():
        p = plot_metric_bars(by_ctrl, out / f"metrics_{sc}.png", f"{meta['robot']} / {sc}: mean ± std over seeds")
        if p is not None:
            written.append(p)
    return written


def _label(frame: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img)
    draw.rectangle([0, 0, 8 * len(text) + 12, 22], fill=(0, 0, 0))
    draw.text((6, 5), text, fill=(255, 255, 255))
    return np.asarray(img)


def side_by_side_video(videos: Sequence[str | Path], labels: Sequence[str], path: str | Path, fps: int = 30) -> Path:
    """Stack MP4s horizontally, frame by frame, one labelled panel each (a run that ended early, e.g. by a
    fall, holds its last frame). Streams the inputs: memory stays at one frame per panel."""
    import imageio.v2 as imageio

    if len(videos) != len(labels) or not videos:
        raise ValueError("give one label per video, and at least one video")
    readers = [imageio.get_reader(str(v)) for v in videos]
    iters = [iter(r) for r in readers]
    last: list[np.ndarray | None] = [None] * len(readers)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    try:
        with imageio.get_writer(p, fps=fps, codec="libx264", quality=7, macro_block_size=8) as w:
            while True:
                alive = False
                for i, it in enumerate(iters):
                    try:
                        last[i] = next(it)
                        alive = True
                    except StopIteration:
                        pass
                if not alive:
                    break
                panels = [_label(np.asarray(f), lab) for f, lab in zip(last, labels, strict=True) if f is not None]
                h = min(f.shape[0] for f in panels)
                w.append_data(np.hstack([f[:h] for f in panels]))
    finally:
        for r in readers:
            r.close()
    return p
