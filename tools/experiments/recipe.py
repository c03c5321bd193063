"""``fsnet experiment recipe``: the training recipe's changes of issue 14, each alone and all together.

Every row starts from the recipe the project used before (``before``): pooling over the point itself,
point labels from the enlarged ground-truth 3D box, pose heads fed the ground-truth object points for
every step, one learning rate for every head, the rate divided by 4 at 1/3 and 2/3 of the run. A row
switches on one change:

- **pooling**: the public code's pooling, over the 4 nearest points other than the point itself
  (``EncoderConfig.pool_includes_self=False``).
- **mask labels**: points labelled by the rendered instance mask (``SampleConfig.point_labels="mask"``).
- **predicted mask**: the pose heads work on the points the segmentation head marks from the first
  step, as at test time and in the public code (``TrainConfig.head_mask="predicted"``).
- **head rates**: the public code's per-head learning rates, rotation x20 and residual network x10
  (``OptimConfig.rotation_lr_scale``, ``residual_lr_scale``).
- **halving**: the paper's schedule, the rate halved at every fifth of the run (5 stages; the public
  code and ``before`` divide by 4, 3 stages).
- **coarse points**: 768 input points pooled by 3, so the coarsest 3DGC level has 85 points with
  k = 10 instead of 32 with k = 4 (costs about 1.35x per step; the budget's steps stay the same).

``after`` switches on every change but the coarse points. Rows ``before`` and ``after`` run with two seeds.
"""

from __future__ import annotations

import dataclasses
import threading
from dataclasses import dataclass

from fsnet.shared.model.config import FSNetConfig
from fsnet.shared.train.config import TrainConfig
from fsnet.tools.experiments.config import Budget, ExperimentSettings, RunSpec
from fsnet.tools.experiments.figures import format_value, mean_std, runs_by_row, values_on_test
from fsnet.tools.experiments.report import ExperimentReport, markdown_table, new_figure, write_report
from fsnet.tools.experiments.runner import RunResult, run_specs

EXPERIMENT = "recipe"
METRICS: tuple[tuple[str, str], ...] = (("iou50", "IoU50"), ("iou75", "IoU75"), ("10deg5cm", "10°5cm"),
                                        ("5deg5cm", "5°5cm"))
FOCUS_CATEGORIES = ("camera", "laptop")
PAIRED_SEEDS = (0, 1)


@dataclass(frozen=True)
class RecipeRow:
    key: str
    label: str
    pooling: bool = False
    mask_labels: bool = False
    predicted_mask: bool = False
    head_rates: bool = False
    halving: bool = False
    coarse: bool = False

    @property
    def paired(self) -> bool:
        return self.key in ("before", "after")

    def model_config(self, budget: Budget) -> FSNetConfig:
        base = budget.model_config()
        encoder = dataclasses.replace(base.encoder, pool_includes_self=not self.pooling)
        if self.coarse:
            return dataclasses.replace(base, n_points=768, encoder=dataclasses.replace(encoder, pool_rate=3))
        return dataclasses.replace(base, encoder=encoder)

    def train_config(self, budget: Budget, model: FSNetConfig, seed: int) -> TrainConfig:
        train = budget.train_config(model, seed)
        optim = dataclasses.replace(train.optim, rotation_lr_scale=20.0 if self.head_rates else 1.0,
                                    residual_lr_scale=10.0 if self.head_rates else 1.0)
        if self.halving:
            optim = dataclasses.replace(optim, lr_decay=0.5, lr_decay_every=max(1, budget.steps // 5))
        else:
            optim = dataclasses.replace(optim, lr_decay=0.25, lr_decay_every=budget.lr_decay_every)
        sample = dataclasses.replace(train.sample, point_labels="mask" if self.mask_labels else "box")
        return dataclasses.replace(train, optim=optim, sample=sample,
                                   head_mask="predicted" if self.predicted_mask else "ground_truth")


# In the order they run: the two ends first, then the single changes, the riskiest first.
ROWS: tuple[RecipeRow, ...] = (
    RecipeRow("before", "before (the previous recipe)"),
    RecipeRow("after", "after (all but the coarse points)", pooling=True, mask_labels=True, predicted_mask=True,
              head_rates=True, halving=True),
    RecipeRow("head-rates", "+ per-head learning rates", head_rates=True),
    RecipeRow("predicted-mask", "+ heads on the predicted mask", predicted_mask=True),
    RecipeRow("halving", "+ the paper's halving schedule", halving=True),
    RecipeRow("mask-labels", "+ mask labels", mask_labels=True),
    RecipeRow("pooling", "+ pooling as the public code", pooling=True),
    RecipeRow("coarse", "+ 768 points pooled by 3", coarse=True),
)

BUDGETS: dict[str, Budget] = {
    "smoke": Budget("smoke", "cpu", steps=2, batch_size=4, lr_decay_every=1000, warmup_steps=1, checkpoint_every=1,
                    eval_max_frames=1, rows=("before", "after")),
    "small": Budget("small", "cpu", steps=600, batch_size=32, lr_decay_every=200, warmup_steps=60,
                    checkpoint_every=200),
}


def plan(budget: Budget) -> list[RunSpec]:
    specs = []
    for row in ROWS:
        if budget.rows is not None and row.key not in budget.rows:
            continue
        model = row.model_config(budget)
        for seed in PAIRED_SEEDS if row.paired else budget.seeds:
            tags = {"row": row.key, "label": row.label, "seed": seed}
            specs.append(RunSpec(f"{row.key}-s{seed}", model, row.train_config(budget, model, seed),
                                 eval_splits=("test",), tags=tags))
    return specs


def render_tables(results: dict[str, RunResult]) -> str:
    grouped = runs_by_row(results.values())
    rows = []
    for row in ROWS:
        runs = grouped.get(row.key)
        if not runs:
            continue
        cells = [format_value(*mean_std(values_on_test(runs, None, "accuracy", k))[:2], scale=100.0, digits=1)
                 for k, _ in METRICS]
        focus = [format_value(mean_std(values_on_test(runs, c, "accuracy", "10deg5cm"))[0], scale=100.0, digits=1)
                 for c in FOCUS_CATEGORIES]
        rot = format_value(*mean_std(values_on_test(runs, None, "errors", "rot_err_deg_mean"))[:2], digits=2)
        trans = format_value(*mean_std(values_on_test(runs, None, "errors", "trans_err_cm_mean"))[:2], digits=2)
        rows.append([row.label, *cells, *focus, rot, trans, len(runs)])
    headers = ["recipe", *[h for _, h in METRICS], *[f"{c} 10°5cm" for c in FOCUS_CATEGORIES],
               "rot. error (°)", "trans. error (cm)", "seeds"]
    return ("## Training recipe (test split, ground-truth boxes; accuracy in %, mean ± std over seeds)\n\n"
            + markdown_table(headers, rows))


def plot(results: dict[str, RunResult]):
    grouped = runs_by_row(results.values())
    rows = [r for r in ROWS if r.key in grouped]
    fig, axes = new_figure(1, width_per_panel=max(7.0, 1.0 * len(rows) + 2), height=4.6)
    ax = axes[0]
    keys = ("10deg5cm", "5deg5cm")
    width = 0.8 / len(keys)
    for j, key in enumerate(keys):
        means = [100 * (mean_std(values_on_test(grouped[r.key], None, "accuracy", key))[0] or 0.0) for r in rows]
        xs = [i + (j - (len(keys) - 1) / 2) * width for i in range(len(rows))]
        ax.bar(xs, means, width, label=dict(METRICS)[key], color=f"C{j}")
    ax.set_xticks(range(len(rows)))
    ax.set_xticklabels([r.key for r in rows], rotation=25, ha="right", fontsize=8)
    ax.set_ylabel("accuracy (%), mean over categories")
    ax.set_ylim(0, 100)
    ax.grid(axis="y", alpha=0.3)
    ax.legend()
    ax.set_title("Training recipe (test split)")
    return fig


def run_recipe(settings: ExperimentSettings, stop: threading.Event | None = None) -> ExperimentReport:
    results = run_specs(settings, plan(settings.budget), stop)
    return write_report(settings, "Training recipe (issue 14: each change alone, then all)",
                        render_tables(results), plot(results), results)
