"""``fsnet experiment data-size``: accuracy vs the share of the training set, with and without DEF.

The paper's "Generalization performance" figure: the full network (decoupled FVR, 3DGC, OPR,
residual) trained on a share of the training scenes (nested seeded subsets, tools/experiments/data.py),
with the online 3D deformation and without it (``DeformConfig(probability=0)``), scored on the whole
test split with ground-truth 2D boxes. Every run gets the same number of steps, so a smaller share
means the same optimisation on fewer distinct scenes (the paper does not say whether it kept epochs
or steps fixed).
"""

from __future__ import annotations

import math
import threading

from fsnet.tools.experiments.config import Budget, ExperimentSettings, RunSpec
from fsnet.tools.experiments.figures import figure, format_value, mean_std
from fsnet.tools.experiments.report import ExperimentReport, markdown_table, new_figure, write_report
from fsnet.tools.experiments.runner import RunResult, run_specs

EXPERIMENT = "data-size"
METRICS: tuple[tuple[str, str, str], ...] = (("accuracy", "iou50", "IoU50 (%)"), ("accuracy", "10deg5cm", "10°5cm (%)"),
                                             ("accuracy", "5deg5cm", "5°5cm (%)"))
SUBSET_SEED = 0

BUDGETS: dict[str, Budget] = {
    "smoke": Budget("smoke", "cpu", steps=2, batch_size=4, lr_decay_every=1000, warmup_steps=1, checkpoint_every=1,
                    eval_max_frames=1, fractions=(0.5, 1.0)),
    "small": Budget("small", "cpu", steps=500, batch_size=32, lr_decay_every=167, warmup_steps=50,
                    checkpoint_every=250, fractions=(0.05, 0.1, 0.2, 0.5, 1.0)),
    "paper": Budget("paper", "paper", steps=60_000, batch_size=32, lr_decay_every=20_000, warmup_steps=100,
                    checkpoint_every=2_000, fractions=(0.1, 0.2, 0.4, 0.6, 0.8, 1.0)),
}


def plan(budget: Budget) -> list[RunSpec]:
    specs = []
    model = budget.model_config()
    for fraction in budget.fractions:
        for deform in (True, False):
            for seed in budget.seeds:
                tags = {"fraction": fraction, "def": deform, "seed": seed}
                name = f"frac{fraction:g}-{'def' if deform else 'nodef'}-s{seed}"
                specs.append(RunSpec(name, model, budget.train_config(model, seed, deform=deform),
                                     eval_splits=("test",), train_fraction=fraction, subset_seed=SUBSET_SEED,
                                     tags=tags))
    return specs


def _cell(runs: list[RunResult], group: str, key: str) -> tuple[float | None, float | None]:
    m, s, _ = mean_std([figure(r.figures["test"], None, group, key) for r in runs])
    return m, s


def _grouped(results: dict[str, RunResult]) -> dict[tuple[float, bool], list[RunResult]]:
    out: dict[tuple[float, bool], list[RunResult]] = {}
    for r in results.values():
        out.setdefault((r.tags["fraction"], r.tags["def"]), []).append(r)
    return out


def render_table(results: dict[str, RunResult], fractions: tuple[float, ...]) -> str:
    grouped = _grouped(results)
    headers = ["training set", "frames"]
    for deform in (True, False):
        suffix = "" if deform else " w/o DEF"
        headers += [f"{h}{suffix}" for _, _, h in METRICS] + [f"rot. error (°){suffix}"]
    rows = []
    for fraction in fractions:
        cells = [f"{100 * fraction:g}%", "-"]
        for deform in (True, False):
            runs = grouped.get((fraction, deform), [])
            if runs:
                cells[1] = str(runs[0].train_frames)
            cells += [format_value(*_cell(runs, g, k), scale=100.0, digits=1) for g, k, _ in METRICS]
            cells.append(format_value(*_cell(runs, "errors", "rot_err_deg_mean"), digits=1))
        rows.append(cells)
    return ("## Generalization performance (test split, mean over categories, mean ± std over seeds)\n\n"
            + markdown_table(headers, rows))


def plot(results: dict[str, RunResult], fractions: tuple[float, ...]):
    grouped = _grouped(results)
    fig, axes = new_figure(len(METRICS))
    for ax, (group, key, title) in zip(axes, METRICS, strict=True):
        for deform, style in ((True, "o-"), (False, "s--")):
            ys = [_cell(grouped.get((f, deform), []), group, key)[0] for f in fractions]
            ax.plot([100 * f for f in fractions], [math.nan if y is None else 100 * y for y in ys], style, lw=1.8,
                    label="FS-Net" if deform else "FS-Net w/o DEF")
        ax.set_xlabel("share of the training scenes (%)")
        ax.set_title(title)
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylabel("accuracy (%)")
    return fig


def run_data_size(settings: ExperimentSettings, stop: threading.Event | None = None) -> ExperimentReport:
    fractions = settings.budget.fractions
    results = run_specs(settings, plan(settings.budget), stop)
    return write_report(settings, "Training-set size (the paper's \"Generalization performance\" figure)",
                        render_table(results, fractions), plot(results, fractions), results)
