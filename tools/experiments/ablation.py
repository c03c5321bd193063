"""``fsnet experiment ablation``: the paper's "Ablation studies" table, one switch at a time.

Rows follow the paper's table (ground-truth 2D boxes at evaluation, as there). The switches:

- **3DGC**: the 3D graph convolution encoder, or a plain PointNet of the same widths
  (``EncoderConfig.kind="pointnet"``). The paper's G2L rows are G2L-Net itself; here they are this
  network with the PointNet encoder ("PointNet (G2L-like)"), which is not G2L-Net.
- **DEF**: the online box-cage deformation (``DeformConfig(probability=0)`` turns it off).
- **OPR**: observed-points reconstruction (``LossConfig(rec=0)``: the head is still computed, its loss
  weighs nothing, so the encoder gets no reconstruction gradient).
- **FVR**: decoupled FVR, or joint 3D box corners (G2L's representation), as in the paper.
- **residual**: the residual network, or translation = mean of the segmented points and size =
  the category mean (``HeadsConfig(residual=False)``).

The paper's Med6 (reconstruction of the whole object model) is not done: a rendered frame does not
carry the full model points. Accuracies are the exact-IoU IoU50 / IoU90 and the pose thresholds
10°10cm, 10°5cm, 5°5cm, 2°2cm, each the mean over categories, mean ± std over the budget's seeds.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from dataclasses import dataclass

from fsnet.shared.model.config import FSNetConfig, RotationConfig
from fsnet.tools.experiments.config import Budget, ExperimentSettings, RunSpec
from fsnet.tools.experiments.figures import format_value, mean_std, runs_by_row, values_on_test
from fsnet.tools.experiments.report import ExperimentReport, markdown_table, new_figure, write_report
from fsnet.tools.experiments.runner import RunResult, run_specs

EXPERIMENT = "ablation"
METRICS: tuple[tuple[str, str], ...] = (("iou50", "IoU50"), ("iou90", "IoU90"), ("10deg10cm", "10°10cm"),
                                        ("10deg5cm", "10°5cm"), ("5deg5cm", "5°5cm"), ("2deg2cm", "2°2cm"))
PLOTTED = ("iou50", "10deg5cm", "5deg5cm")


@dataclass(frozen=True)
class AblationRow:
    key: str
    label: str
    gcn: bool = True
    deform: bool = True
    opr: bool = True
    fvr: bool = True
    residual: bool = True

    def model_config(self, budget: Budget) -> FSNetConfig:
        base = budget.model_config()
        rotation = RotationConfig(name="fvr", decoupled=True) if self.fvr else RotationConfig(name="corners",
                                                                                               decoupled=False)
        return budget.model_config(
            encoder=dataclasses.replace(base.encoder, kind="3dgc" if self.gcn else "pointnet"),
            heads=dataclasses.replace(base.heads, residual=self.residual),
            loss=dataclasses.replace(base.loss, rec=base.loss.rec if self.opr else 0.0),
            rotation=rotation)


ROWS: tuple[AblationRow, ...] = (
    AblationRow("g2l", "PointNet (G2L-like)", gcn=False, opr=False, fvr=False),
    AblationRow("g2l-fvr", "PointNet (G2L-like)+FVR", gcn=False, opr=False),
    AblationRow("med1", "Med1", opr=False, fvr=False),
    AblationRow("med2", "Med2", fvr=False),
    AblationRow("med3", "Med3", opr=False),
    AblationRow("med4", "Med4", deform=False),
    AblationRow("med5", "Med5 (full)"),
    AblationRow("no-residual", "w/o residual", residual=False),
    AblationRow("pointnet", "w/o 3DGC (PointNet encoder)", gcn=False),
)

#: Single-switch comparisons: (switch, row with it, row without it).
SWITCHES: tuple[tuple[str, str, str], ...] = (("DEF", "med5", "med4"), ("OPR", "med5", "med3"),
                                              ("residual", "med5", "no-residual"), ("3DGC", "med5", "pointnet"),
                                              ("FVR", "med5", "med2"))

BUDGETS: dict[str, Budget] = {
    "smoke": Budget("smoke", "cpu", steps=2, batch_size=4, lr_decay_every=1000, warmup_steps=1, checkpoint_every=1,
                    eval_max_frames=1, rows=("med5", "med4", "no-residual", "pointnet")),
    "small": Budget("small", "cpu", steps=600, batch_size=32, lr_decay_every=200, warmup_steps=60,
                    checkpoint_every=200),
    "paper": Budget("paper", "paper", steps=60_000, batch_size=32, lr_decay_every=20_000, warmup_steps=100,
                    checkpoint_every=2_000),
}


def plan(budget: Budget) -> list[RunSpec]:
    specs = []
    for row in ROWS:
        if budget.rows is not None and row.key not in budget.rows:
            continue
        model = row.model_config(budget)
        for seed in budget.seeds:
            tags = {"row": row.key, "label": row.label, "3dgc": row.gcn, "def": row.deform, "opr": row.opr,
                    "fvr": row.fvr, "residual": row.residual, "seed": seed}
            specs.append(RunSpec(f"{row.key}-s{seed}", model, budget.train_config(model, seed, deform=row.deform),
                                 eval_splits=("test",), tags=tags))
    return specs


def render_tables(results: dict[str, RunResult]) -> str:
    grouped = runs_by_row(results.values())
    mark = {True: "✓", False: "×"}
    rows = []
    for row in ROWS:
        runs = grouped.get(row.key)
        if not runs:
            continue
        cells = [format_value(*mean_std(values_on_test(runs, None, "accuracy", k))[:2], scale=100.0, digits=1)
                 for k, _ in METRICS]
        rot = format_value(*mean_std(values_on_test(runs, None, "errors", "rot_err_deg_mean"))[:2], digits=1)
        trans = format_value(*mean_std(values_on_test(runs, None, "errors", "trans_err_cm_mean"))[:2], digits=2)
        rows.append([row.label, mark[row.gcn], mark[row.deform], mark[row.opr], mark[row.fvr], mark[row.residual],
                     *cells, rot, trans, len(runs)])
    table = markdown_table(["Method", "3DGC", "DEF", "OPR", "FVR", "residual", *[h for _, h in METRICS],
                            "rot. error (°)", "trans. error (cm)", "seeds"], rows)
    deltas = []
    for switch, on, off in SWITCHES:
        if on not in grouped or off not in grouped:
            continue
        cells = []
        for key, _ in (("iou50", ""), ("10deg5cm", ""), ("5deg5cm", "")):
            a, _, _ = mean_std(values_on_test(grouped[on], None, "accuracy", key))
            b, _, _ = mean_std(values_on_test(grouped[off], None, "accuracy", key))
            cells.append("-" if a is None or b is None else f"{100 * (a - b):+.1f}")
        deltas.append([switch, f"{on} − {off}", *cells])
    text = "## Ablation studies (test split, accuracy in %, mean ± std over seeds)\n\n" + table
    if deltas:
        text += ("\nWhat each switch adds (accuracy with it minus without it, percentage points):\n\n"
                 + markdown_table(["switch", "rows", "IoU50", "10°5cm", "5°5cm"], deltas))
    return text


def plot(results: dict[str, RunResult]):
    grouped = runs_by_row(results.values())
    rows = [r for r in ROWS if r.key in grouped]
    fig, axes = new_figure(1, width_per_panel=max(7.0, 1.1 * len(rows) + 2), height=4.6)
    ax = axes[0]
    width = 0.8 / len(PLOTTED)
    names = dict(METRICS)
    for j, key in enumerate(PLOTTED):
        means, errs = [], []
        for row in rows:
            m, s, _ = mean_std(values_on_test(grouped[row.key], None, "accuracy", key))
            means.append(math.nan if m is None else 100 * m)
            errs.append(0.0 if s is None else 100 * s)
        xs = [i + (j - (len(PLOTTED) - 1) / 2) * width for i in range(len(rows))]
        # Error bars only where seeds give a spread: a single seed's zero-height bar would read as certainty.
        ax.bar(xs, means, width, yerr=errs if any(errs) else None, capsize=3, label=names[key], color=f"C{j}")
    ax.set_xticks(range(len(rows)))
    ax.set_xticklabels([r.label for r in rows], rotation=25, ha="right", fontsize=8)
    ax.set_ylabel("accuracy (%), mean over categories")
    ax.set_ylim(0, 100)
    ax.grid(axis="y", alpha=0.3)
    ax.legend()
    ax.set_title("Ablation (test split)")
    return fig


def run_ablation(settings: ExperimentSettings, stop: threading.Event | None = None) -> ExperimentReport:
    results = run_specs(settings, plan(settings.budget), stop)
    return write_report(settings, "Ablation studies (the paper's \"Ablation studies\" table)", render_tables(results),
                        plot(results), results)
