"""What every experiment writes next to its runs: ``results.md`` (tables), a PNG plot and ``results.json``.

Figures are drawn with matplotlib's object API on an Agg canvas (no display, no pyplot state).
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from fsnet.shared.config import jsonable
from fsnet.shared.files import write_atomic, write_json_atomic
from fsnet.tools.experiments.config import ExperimentSettings
from fsnet.tools.experiments.runner import RunResult

RESULTS_MD = "results.md"
RESULTS_JSON = "results.json"


@dataclass(frozen=True)
class ExperimentReport:
    """The files an experiment wrote and its results by run name."""

    markdown: Path
    plot: Path
    json: Path
    results: dict[str, RunResult]


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A GitHub markdown table; the first column is left-aligned, the others right-aligned."""
    align = ["---"] + ["---:"] * (len(headers) - 1)
    lines = ["| " + " | ".join(str(h) for h in headers) + " |", "| " + " | ".join(align) + " |"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def new_figure(ncols: int, width_per_panel: float = 4.6, height: float = 4.0) -> tuple[Figure, list]:
    fig = Figure(figsize=(width_per_panel * ncols, height), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, ncols, squeeze=False)[0]
    return fig, list(axes)


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:.2f} h" if seconds >= 360 else f"{seconds / 60:.1f} min"


def provenance(settings: ExperimentSettings, results: dict[str, RunResult]) -> str:
    """The budget, data, protocol and cost of an experiment, as a markdown list."""
    b = settings.budget
    steps = sum(r.step for r in results.values())
    train_s = math.fsum(r.train_wall_s for r in results.values())
    eval_s = math.fsum(r.eval_wall_s for r in results.values())
    rates = [r.samples_per_s for r in results.values()
             if r.samples_per_s is not None and math.isfinite(r.samples_per_s)]
    rate = f"{sum(rates) / len(rates):.1f} samples/s" if rates else "-"
    return "\n".join([
        f"- budget `{b.name}`: preset `{b.preset}`, {b.steps} steps per run at batch {b.batch_size} (Adam, lr 1e-3, "
        f"warm-up {b.warmup_steps} steps, x0.25 every {b.lr_decay_every} steps), seeds {list(b.seeds)}",
        f"- data: train `{settings.data.train}`"
        + (f", val `{settings.data.val}` (selection)" if settings.data.val is not None else "")
        + f", test `{settings.data.test}`; "
        f"{settings.boxes} 2D boxes at evaluation"
        + (f", first {b.eval_max_frames} frames of each split" if b.eval_max_frames else ""),
        f"- {len(results)} runs, {steps} training steps; training {_hours(train_s)}, evaluation {_hours(eval_s)} "
        f"(mean training speed {rate})",
        "- metrics: exact 3D IoU and pose accuracies (docs/evaluation.md), each the unweighted mean over categories; "
        "rotation error is the geodesic angle, the Y-axis angle for symmetric objects",
    ]) + "\n"


def runs_table(results: dict[str, RunResult]) -> str:
    rows = [[f"`{r.name}`", r.tags.get("seed", "-"), r.step, r.train_frames, f"{r.train_wall_s / 60:.1f}",
             f"{r.samples_per_s:.1f}" if r.samples_per_s is not None else "-", f"{r.eval_wall_s:.0f}"]
            for r in results.values()]
    return markdown_table(["run", "seed", "steps", "train frames", "train (min)", "samples/s", "eval (s)"], rows)


def write_report(settings: ExperimentSettings, title: str, body: str, figure: Figure,
                 results: dict[str, RunResult], extra: dict | None = None) -> ExperimentReport:
    """``results.md`` (title, provenance, ``body``, the runs), ``<experiment>.png`` and ``results.json``."""
    out = Path(settings.out)
    out.mkdir(parents=True, exist_ok=True)
    plot = out / f"{settings.experiment}.png"
    markdown = out / RESULTS_MD
    text = (f"# {title}\n\n{provenance(settings, results)}\n{body.rstrip()}\n\n![{settings.experiment}]({plot.name})"
            f"\n\n## Runs\n\n{runs_table(results)}")
    png = io.BytesIO()
    figure.savefig(png, format="png")
    write_atomic(plot, png.getvalue())
    write_atomic(markdown, text)
    payload = {"experiment": settings.experiment, "settings": json.loads(settings.to_json()),
               "runs": {name: r.__dict__ for name, r in results.items()}, **jsonable(extra or {})}
    path = out / RESULTS_JSON
    write_json_atomic(path, payload)
    return ExperimentReport(markdown=markdown, plot=plot, json=path, results=results)
