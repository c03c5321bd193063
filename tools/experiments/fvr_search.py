"""``fsnet experiment fvr-search``: the paper's search over the FVR lengths and angles.

Protocol (paper, section 5, "Rotation Representation Comparison"), decoupled FVR, ``L_g = L_r = L``:

1. ``L`` over ``{1, 10, 50, 100, 200, 500, 1000}`` with ``theta_g = theta_r = 0``  ->  ``L*``;
2. ``theta_g`` over 0°, 30°, ..., 330° with ``L*`` and ``theta_r = 0``  ->  ``theta_g*``;
3. ``theta_r`` over the same angles with ``L*`` and ``theta_g*``  ->  ``theta_r*``.

Every run is scored on the validation split (selection: the lowest mean rotation error over
categories; a tie keeps the earlier grid value) and on the test split (reporting only). A run that
two stages share (``theta = 0``) is trained once. ``selection.json`` records the choice; the
rotations experiment reads it (``--tuned``) to add the tuned row to its table. Symmetric categories
keep their green vector on the symmetry axis whatever the angles (shared/model/representations.py),
as the paper does ("for symmetric objects we only use L*").
"""

from __future__ import annotations

import math
import threading
from pathlib import Path

from fsnet.shared.files import write_json_atomic
from fsnet.shared.model.config import RotationConfig
from fsnet.tools.experiments.config import Budget, ExperimentSettings, RunSpec
from fsnet.tools.experiments.figures import PAPER_CATEGORY_ORDER, figure, format_value
from fsnet.tools.experiments.report import ExperimentReport, markdown_table, new_figure, write_report
from fsnet.tools.experiments.runner import RunResult, run_specs

EXPERIMENT = "fvr-search"
SELECTION_JSON = "selection.json"
STAGES = ("length", "theta_g_deg", "theta_r_deg")

BUDGETS: dict[str, Budget] = {
    "smoke": Budget("smoke", "cpu", steps=2, batch_size=4, lr_decay_every=1000, warmup_steps=1, checkpoint_every=1,
                    eval_max_frames=1, lengths=(1.0, 10.0), angles_deg=(0.0, 180.0)),
    "small": Budget("small", "cpu", steps=200, batch_size=32, lr_decay_every=67, warmup_steps=20,
                    checkpoint_every=100),
    "paper": Budget("paper", "paper", steps=60_000, batch_size=32, lr_decay_every=20_000, warmup_steps=100,
                    checkpoint_every=2_000),
}


def run_name(length: float, theta_g_deg: float, theta_r_deg: float, seed: int) -> str:
    return f"fvr-L{length:g}-tg{theta_g_deg:g}-tr{theta_r_deg:g}-s{seed}"


def spec_for(budget: Budget, length: float, theta_g_deg: float, theta_r_deg: float, stage: str) -> RunSpec:
    seed = budget.seeds[0]
    rotation = RotationConfig(name="fvr", decoupled=True, length_g=length, length_r=length,
                              theta_g_deg=theta_g_deg, theta_r_deg=theta_r_deg)
    model = budget.model_config(rotation=rotation)
    tags = {"stage": stage, "length": length, "theta_g_deg": theta_g_deg, "theta_r_deg": theta_r_deg, "seed": seed}
    return RunSpec(run_name(length, theta_g_deg, theta_r_deg, seed), model, budget.train_config(model, seed),
                   eval_splits=("val", "test"), tags=tags)


def stage_specs(budget: Budget, stage: str, length: float = 1.0, theta_g_deg: float = 0.0) -> list[RunSpec]:
    """The runs of one stage, given the values the earlier stages selected."""
    if stage == "length":
        return [spec_for(budget, v, 0.0, 0.0, stage) for v in budget.lengths]
    if stage == "theta_g_deg":
        return [spec_for(budget, length, v, 0.0, stage) for v in budget.angles_deg]
    if stage == "theta_r_deg":
        return [spec_for(budget, length, theta_g_deg, v, stage) for v in budget.angles_deg]
    raise ValueError(f"unknown stage {stage!r}")


def mean_rotation_error(result: RunResult, split: str) -> float | None:
    return figure(result.figures[split], None, "errors", "rot_err_deg_mean")


def select(results: list[RunResult], split: str = "val") -> RunResult:
    """The run with the lowest mean rotation error on ``split``; the first of equals (grid order)."""
    scored = [(mean_rotation_error(r, split), i, r) for i, r in enumerate(results)]
    scored = [(v if v is not None and math.isfinite(v) else math.inf, i, r) for v, i, r in scored]
    return min(scored, key=lambda t: (t[0], t[1]))[2]


def _stage_table(stage: str, runs: list[RunResult], chosen: RunResult) -> str:
    rows = []
    for r in runs:
        rows.append([f"{r.tags[stage]:g}", format_value(mean_rotation_error(r, "val")),
                     format_value(mean_rotation_error(r, "test")), "**selected**" if r.name == chosen.name else ""])
    header = {"length": "L", "theta_g_deg": "θg (°)", "theta_r_deg": "θr (°)"}[stage]
    return markdown_table([header, "val: mean rot. error (°)", "test: mean rot. error (°)", ""], rows)


def _category_row(label: str, r: RunResult) -> list[str]:
    cells = [format_value(figure(r.figures["test"], c, "errors", "rot_err_deg_mean")) for c in PAPER_CATEGORY_ORDER]
    return [label, *cells, format_value(mean_rotation_error(r, "test"))]


def plot(stages: dict[str, list[RunResult]], chosen: dict[str, RunResult]):
    fig, axes = new_figure(3)
    names = {"length": "L (log scale)", "theta_g_deg": "θg (°)", "theta_r_deg": "θr (°)"}
    for ax, stage in zip(axes, STAGES, strict=True):
        runs = stages.get(stage, [])
        if not runs:
            ax.set_visible(False)
            continue
        x = [r.tags[stage] for r in runs]
        for split, style in (("val", "o-"), ("test", "s--")):
            y = [mean_rotation_error(r, split) for r in runs]
            ax.plot(x, [math.nan if v is None else v for v in y], style, lw=1.6, label=f"{split} split")
        best = chosen[stage]
        ax.plot([best.tags[stage]], [mean_rotation_error(best, "val")], "*", ms=16, color="crimson",
                label="selected (val)")
        if stage == "length":
            ax.set_xscale("log")
        ax.set_xlabel(names[stage])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(f"stage {STAGES.index(stage) + 1}: {names[stage].split(' ')[0]}")
    axes[0].set_ylabel("mean rotation error (°)")
    return fig


def run_fvr_search(settings: ExperimentSettings, stop: threading.Event | None = None) -> ExperimentReport:
    budget = settings.budget
    stages: dict[str, list[RunResult]] = {}
    chosen: dict[str, RunResult] = {}
    length, theta_g = 1.0, 0.0
    all_results: dict[str, RunResult] = {}
    for stage in STAGES:
        specs = stage_specs(budget, stage, length=length, theta_g_deg=theta_g)
        results = run_specs(settings, specs, stop)
        stages[stage] = [results[s.name] for s in specs]
        chosen[stage] = select(stages[stage])
        all_results.update(results)
        length, theta_g = chosen[stage].tags["length"], chosen[stage].tags["theta_g_deg"]
    best = chosen["theta_r_deg"]
    baseline = next((r for r in stages["length"] if r.tags["length"] == 1.0), stages["length"][0])
    selection = {"selected": {k: best.tags[k] for k in STAGES}, "run": best.name,
                 "val_rot_err_deg": mean_rotation_error(best, "val"),
                 "test_rot_err_deg": mean_rotation_error(best, "test"),
                 "baseline": {"run": baseline.name, "val_rot_err_deg": mean_rotation_error(baseline, "val"),
                              "test_rot_err_deg": mean_rotation_error(baseline, "test")},
                 "per_stage": {k: v.tags[k] for k, v in chosen.items()}}
    Path(settings.out).mkdir(parents=True, exist_ok=True)
    write_json_atomic(Path(settings.out) / SELECTION_JSON, selection)

    headers = ["Method", *[c.capitalize() for c in PAPER_CATEGORY_ORDER], "Average"]
    s = selection["selected"]
    table = markdown_table(headers, [
        _category_row("FS-Net+FVR (L=1, θg=0°, θr=0°)", baseline),
        _category_row(f"FS-Net+FVR+θg*+θr*+L* (L={s['length']:g}, θg={s['theta_g_deg']:g}°, "
                      f"θr={s['theta_r_deg']:g}°)", best)])
    body = ("## Selected parameters, reported on the test split (mean geodesic rotation error, degrees)\n\n"
            f"Selection on the validation split, one seed ({budget.seeds[0]}).\n\n{table}\n"
            + "".join(f"## Stage {i + 1}: {stage}\n\n{_stage_table(stage, stages[stage], chosen[stage])}\n"
                      for i, stage in enumerate(STAGES)))
    return write_report(settings, "FVR parameter search (the paper's protocol)", body, plot(stages, chosen),
                        all_results, extra={"selection": selection})
