"""``fsnet experiment rotations``: the paper's "Rotation error comparison" table.

The same network (the budget's preset), data stream, seeds and step budget with every rotation
representation, joint ("w/o decoupled") and decoupled, plus the smooth-L1 rows; FVR and R6D (the
paper's key comparison) are trained with every seed of the budget and reported as mean ± standard
deviation. Reported: the mean geodesic rotation error per category on the test split (the Y-axis
angle for symmetric objects), and the mean accuracy-vs-rotation-threshold curves of the paper's
figure. With ``tuned`` (the ``selection.json`` of an fvr-search), the tuned FVR row is added.
"""

from __future__ import annotations

import dataclasses
import json
import math
import threading
from dataclasses import dataclass
from pathlib import Path

from fsnet.shared.model.config import RotationConfig
from fsnet.shared.model.representations import REPRESENTATIONS
from fsnet.tools.experiments.config import Budget, ExperimentSettings, RunSpec
from fsnet.tools.experiments.figures import PAPER_CATEGORY_ORDER, figure, format_value, mean_std
from fsnet.tools.experiments.report import ExperimentReport, markdown_table, new_figure, write_report
from fsnet.tools.experiments.runner import RunResult, run_specs

EXPERIMENT = "rotations"
BLOCKS = ("w/o decoupled", "decoupled", "different losses", "tuned")
COLOURS = {"corners": "C0", "matrix": "C1", "euler": "C2", "quaternion": "C3", "axis_angle": "C4", "r6d": "C5",
           "fvr": "C6"}


@dataclass(frozen=True)
class RotationRow:
    """One row of the table: ``key`` names it in ``Budget.rows`` and in its run names."""

    key: str
    block: str
    rotation: RotationConfig
    rotation_loss: str = "mse"
    multi_seed: bool = False

    @property
    def label(self) -> str:
        r = self.rotation
        text = f"FS-Net+{REPRESENTATIONS[r.name].label}"
        if self.block == "tuned":
            text += f" (L={r.length_g:g}, θg={r.theta_g_deg:g}°, θr={r.theta_r_deg:g}°)"
        if self.rotation_loss == "smooth_l1":
            text += "+smooth-L1"
        return text


def table_rows(tuned: RotationConfig | None = None) -> list[RotationRow]:
    """The paper's rows, in its order; ``tuned`` adds FVR with the searched parameters."""
    joint = [RotationRow(f"{n}-joint", "w/o decoupled", RotationConfig(name=n, decoupled=False),
                         multi_seed=n in ("r6d", "fvr"))
             for n in ("corners", "matrix", "euler", "quaternion", "axis_angle", "r6d", "fvr")]
    decoupled = [RotationRow(f"{n}-dec", "decoupled", RotationConfig(name=n, decoupled=True),
                             multi_seed=n in ("r6d", "fvr"))
                 for n in ("axis_angle", "euler", "quaternion", "r6d", "fvr")]
    losses = [RotationRow(f"{n}-dec-sl1", "different losses", RotationConfig(name=n, decoupled=True),
                          rotation_loss="smooth_l1") for n in ("r6d", "fvr")]
    rows = joint + decoupled + losses
    if tuned is not None:
        key = f"fvr-dec-L{tuned.length_g:g}-tg{tuned.theta_g_deg:g}-tr{tuned.theta_r_deg:g}"
        rows.append(RotationRow(key, "tuned", dataclasses.replace(tuned, name="fvr", decoupled=True),
                                multi_seed=True))
    return rows


BUDGETS: dict[str, Budget] = {
    "smoke": Budget("smoke", "cpu", steps=2, batch_size=4, lr_decay_every=1000, warmup_steps=1, checkpoint_every=1,
                    seeds=(0, 1), eval_max_frames=1, rows=("fvr-dec", "r6d-dec", "quaternion-joint")),
    "small": Budget("small", "cpu", steps=400, batch_size=32, lr_decay_every=134, warmup_steps=40,
                    checkpoint_every=100, seeds=(0, 1, 2)),
    "paper": Budget("paper", "paper", steps=60_000, batch_size=32, lr_decay_every=20_000, warmup_steps=100,
                    checkpoint_every=2_000, seeds=(0, 1, 2)),
}


def plan(budget: Budget, tuned: RotationConfig | None = None) -> list[RunSpec]:
    """Every run of the table under ``budget`` (rows filtered by ``budget.rows``)."""
    specs = []
    for row in table_rows(tuned):
        if budget.rows is not None and row.key not in budget.rows and row.block != "tuned":
            continue
        base = budget.model_config()
        model = budget.model_config(rotation=row.rotation,
                                    loss=dataclasses.replace(base.loss, rotation_loss=row.rotation_loss))
        for seed in budget.seeds if row.multi_seed else budget.seeds[:1]:
            tags = {"row": row.key, "block": row.block, "label": row.label, "representation": row.rotation.name,
                    "decoupled": row.rotation.decoupled, "rotation_loss": row.rotation_loss, "seed": seed}
            specs.append(RunSpec(f"{row.key}-s{seed}", model, budget.train_config(model, seed),
                                 eval_splits=("test",), tags=tags))
    return specs


def load_tuned(path: Path) -> RotationConfig:
    """The FVR parameters an fvr-search selected (its ``selection.json``, or the folder holding it)."""
    path = Path(path)
    if path.is_dir():
        path = path / "selection.json"
    selected = json.loads(path.read_text())["selected"]
    return RotationConfig(name="fvr", decoupled=True, length_g=selected["length"], length_r=selected["length"],
                          theta_g_deg=selected["theta_g_deg"], theta_r_deg=selected["theta_r_deg"])


def _row_values(results: list[RunResult], category: str | None) -> list[float | None]:
    return [figure(r.figures["test"], category, "errors", "rot_err_deg_mean") for r in results]


def _by_row(results: dict[str, RunResult]) -> dict[str, list[RunResult]]:
    rows: dict[str, list[RunResult]] = {}
    for r in results.values():
        rows.setdefault(r.tags["row"], []).append(r)
    return rows


def comparison(a: list[RunResult], b: list[RunResult]) -> dict[str, float | int | None]:
    """Mean rotation error of ``a`` minus ``b`` over seeds, its standard error and their ratio."""
    ma, sa, na = mean_std(_row_values(a, None))
    mb, sb, nb = mean_std(_row_values(b, None))
    if ma is None or mb is None:
        return {"difference_deg": None, "standard_error_deg": None, "ratio": None, "n_a": na, "n_b": nb}
    se = math.sqrt((sa or 0.0) ** 2 / na + (sb or 0.0) ** 2 / nb) if sa is not None and sb is not None else None
    ratio = (ma - mb) / se if se else None
    return {"difference_deg": ma - mb, "standard_error_deg": se, "ratio": ratio, "n_a": na, "n_b": nb}


def render_table(results: dict[str, RunResult], rows: list[RotationRow]) -> str:
    grouped = _by_row(results)
    headers = ["", "Category", *[c.capitalize() for c in PAPER_CATEGORY_ORDER], "Average", "seeds"]
    lines = []
    for row in rows:
        runs = grouped.get(row.key)
        if not runs:
            continue
        cells = []
        for category in (*PAPER_CATEGORY_ORDER, None):
            m, s, _ = mean_std(_row_values(runs, category))
            cells.append(format_value(m, s))
        lines.append([row.block, row.label, *cells, len(runs)])
    return markdown_table(headers, lines)


#: The differences the paper's claims rest on: (key in results.json, what is compared, row a, row b).
COMPARISONS = (("decoupled", "FVR − R6D, decoupled", "fvr-dec", "r6d-dec"),
               ("w/o decoupled", "FVR − R6D, w/o decoupled", "fvr-joint", "r6d-joint"),
               ("fvr decoupled - joint", "FVR decoupled − FVR w/o decoupled", "fvr-dec", "fvr-joint"),
               ("r6d decoupled - joint", "R6D decoupled − R6D w/o decoupled", "r6d-dec", "r6d-joint"))


def render_comparisons(results: dict[str, RunResult]) -> tuple[str, dict]:
    grouped = _by_row(results)
    lines, out = [], {}
    for key, what, a, b in COMPARISONS:
        if a not in grouped or b not in grouped:
            continue
        c = comparison(grouped[a], grouped[b])
        out[key] = c
        if c["difference_deg"] is None:
            continue
        verdict = ("-" if c["ratio"] is None else
                   "first lower, beyond 2 standard errors" if c["ratio"] < -2 else
                   "second lower, beyond 2 standard errors" if c["ratio"] > 2 else "within 2 standard errors (noise)")
        lines.append([what, f"{c['difference_deg']:+.2f}",
                      "-" if c["standard_error_deg"] is None else f"{c['standard_error_deg']:.2f}",
                      "-" if c["ratio"] is None else f"{c['ratio']:+.2f}", f"{c['n_a']} / {c['n_b']}", verdict])
    if not lines:
        return "", out
    text = ("Differences of the category-averaged rotation error (degrees; negative: the first is better), means "
            "over seeds, standard error `sqrt(s_a²/n_a + s_b²/n_b)`:\n\n" + markdown_table(
                ["comparison", "difference (°)", "std. error (°)", "ratio", "seeds", "verdict"], lines))
    return text, out


def plot(results: dict[str, RunResult], rows: list[RotationRow]):
    """The paper's figure: mean accuracy vs rotation threshold, (a) joint, (b) decoupled, (c) FVR/R6D both."""
    fig, axes = new_figure(3)
    grouped = _by_row(results)
    panels = [("(a) w/o decoupled", [r for r in rows if r.block == "w/o decoupled"]),
              ("(b) decoupled", [r for r in rows if r.block in ("decoupled", "tuned")]),
              ("(c) decoupled and w/o decoupled", [r for r in rows if r.key in ("fvr-dec", "r6d-dec", "fvr-joint",
                                                                                  "r6d-joint")])]
    for ax, (title, panel_rows) in zip(axes, panels, strict=True):
        for row in panel_rows:
            runs = grouped.get(row.key)
            if not runs:
                continue
            curves = [r.figures["test"]["rot_curve"] for r in runs]
            x = curves[0]["thresholds_deg"]
            y = [100.0 * math.fsum(c["accuracy"][j] or 0.0 for c in curves) / len(curves) for j in range(len(x))]
            joint = not row.rotation.decoupled
            label = f"{row.label} (joint)" if joint and title.startswith("(c)") else row.label
            colour = "black" if row.block == "tuned" else COLOURS[row.rotation.name]
            ax.plot(x, y, "--" if joint else "-", color=colour, lw=1.8, label=label)
        ax.set_title(title)
        ax.set_xlabel("rotation error threshold (°)")
        ax.set_xlim(0, 60)
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="lower right")
    axes[0].set_ylabel("accuracy (%), mean over categories")
    return fig


def run_rotations(settings: ExperimentSettings, stop: threading.Event | None = None,
                  tuned: RotationConfig | None = None) -> ExperimentReport:
    specs = plan(settings.budget, tuned)
    results = run_specs(settings, specs, stop)
    rows = table_rows(tuned)
    comparisons_text, comparisons = render_comparisons(results)
    body = ("## Rotation error comparison (test split, mean geodesic error in degrees, mean ± std over seeds)\n\n"
            + render_table(results, rows) + "\n" + comparisons_text)
    return write_report(settings, "Rotation representations (the paper's \"Rotation error comparison\")", body,
                        plot(results, rows), results, extra={"comparisons": comparisons})
