"""Curves of accuracy (or AP) against the IoU, rotation and translation thresholds, one line per category.

The figure has the three panels of the paper's result figure: 3D IoU threshold (0..1), rotation
threshold (0..60 degrees, translation unconstrained) and translation threshold (0..15 cm, rotation
unconstrained), one curve per category plus the mean over categories. It is drawn with
matplotlib's object API on an Agg canvas, so it needs no display and touches no pyplot state.
"""

from __future__ import annotations

from pathlib import Path
from typing import BinaryIO, Literal

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from fsnet.shared.categories import CATEGORIES

#: One fixed colour per category (tab10), so that a category looks the same in every report.
CATEGORY_COLOURS = {c: f"C{i}" for i, c in enumerate(CATEGORIES)}
_PANELS = (("iou", "3D IoU threshold"), ("rot_deg", "rotation error threshold (°)"),
           ("trans_cm", "translation error threshold (cm)"))


def plot_curves(summary: dict, path: Path | BinaryIO, kind: Literal["accuracy", "ap"] = "accuracy"
                ) -> Path | BinaryIO:
    """Write the three-panel PNG of ``kind`` curves of a summary to ``path``; returns ``path``."""
    fig = Figure(figsize=(13.5, 4.2), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3, sharey=True)
    ylabel = "accuracy (%)" if kind == "accuracy" else "average precision (%)"
    for ax, (name, xlabel) in zip(axes, _PANELS, strict=True):
        x = summary["thresholds"][name]
        for category in summary["categories"]:
            y = summary["per_category"][category]["curves"][name][kind]
            ax.plot(x, [100.0 * v for v in y], color=CATEGORY_COLOURS[category], lw=1.6, label=category)
        if summary["mean"] is not None:
            y = summary["mean"]["curves"][name][kind]
            ax.plot(x, [100.0 * v for v in y], color="black", lw=2.4, ls="--", label="mean")
        ax.set_xlabel(xlabel)
        ax.set_xlim(x[0], x[-1])
        ax.set_ylim(0, 102)
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel(ylabel)
    # The IoU curves fall from left to right, so their lower left corner is free for the legend.
    axes[0].legend(loc="lower left", fontsize=9)
    fig.suptitle(f"{ylabel} vs threshold ({summary['n_objects']} objects)")
    # The format is explicit because callers may write to a temporary name without a .png suffix.
    fig.savefig(path, format="png")
    return path
