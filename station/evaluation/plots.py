"""Plots of a summary (matplotlib's Agg canvas, no display): success vs visible fraction, stage
times per method."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from core.atomic_io import atomic_output

SUCCESS_PLOT = "pick_success_vs_visible.png"
STAGES_PLOT = "stage_times.png"


def _figure(width: float, height: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(figure)
    return figure


def save_plot(figure: Any, path: str | os.PathLike) -> Path:
    """Save a matplotlib figure atomically (format from the extension); returns the path."""
    with atomic_output(path) as tmp:
        figure.savefig(tmp)
    return Path(path)


def _bin_centre(label: str) -> float:
    lo, hi = (float(v) for v in label.split("-"))
    return 0.5 * (lo + hi)


def plot_success_vs_visible(summary: Mapping[str, Any], path: str | os.PathLike) -> Path:
    """Pick success per visible-fraction bin with 95% CI error bars, one line per method."""
    figure = _figure(6.4, 4.2)
    axes = figure.add_subplot()
    methods = summary["methods"]
    for i, (name, m) in enumerate(methods.items()):
        cells = sorted(m["by_visible"].items(), key=lambda item: _bin_centre(item[0]))
        if not cells:
            continue
        shift = 0.012 * (i - (len(methods) - 1) / 2)  # keep error bars apart
        xs = [_bin_centre(label) + shift for label, _ in cells]
        ys = [c["pick_success"] for _, c in cells]
        errors = [[c["pick_success"] - c["ci95"][0] for _, c in cells],
                  [c["ci95"][1] - c["pick_success"] for _, c in cells]]
        axes.errorbar(xs, ys, yerr=errors, marker="o", capsize=3, label=name)
    axes.set_xlim(0.0, 1.0)
    axes.set_ylim(-0.02, 1.02)
    axes.set_xlabel("measured visible fraction of the target (bin centre)")
    axes.set_ylabel("pick success (95% Wilson CI)")
    axes.set_title("Pick success vs occlusion")
    axes.grid(True, alpha=0.3)
    if axes.get_legend_handles_labels()[0]:  # a method with no scored episode draws nothing
        axes.legend(loc="lower right")
    figure.tight_layout()
    return save_plot(figure, path)


def plot_stage_times(summary: Mapping[str, Any], path: str | os.PathLike) -> Path:
    """Mean wall time per stage, stacked, one bar per method."""
    figure = _figure(6.4, 4.2)
    axes = figure.add_subplot()
    methods = list(summary["methods"].items())
    stages = list(dict.fromkeys(s for _, m in methods for s in m["mean_stage_wall_s"]))
    bottoms = [0.0] * len(methods)
    for stage in stages:
        heights = [m["mean_stage_wall_s"].get(stage) or 0.0 for _, m in methods]
        axes.bar([name for name, _ in methods], heights, bottom=bottoms, label=stage)
        bottoms = [b + h for b, h in zip(bottoms, heights, strict=True)]
    axes.set_ylabel("mean wall time per episode (s)")
    axes.set_title("Time per stage")
    axes.grid(True, axis="y", alpha=0.3)
    if stages:
        axes.legend()
    figure.tight_layout()
    return save_plot(figure, path)


def write_plots(summary: Mapping[str, Any], out_dir: str | os.PathLike) -> list[Path]:
    """Both plots into ``out_dir``; returns their paths."""
    out = Path(out_dir)
    return [plot_success_vs_visible(summary, out / SUCCESS_PLOT),
            plot_stage_times(summary, out / STAGES_PLOT)]
