"""What a person follows during training: a metrics CSV and a PNG of the loss curves."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from fsnet.shared.files import write_atomic

METRICS_CSV = "metrics.csv"
LOSS_PNG = "loss.png"


class MetricsLog:
    """Append-only CSV of per-step figures; columns are fixed by the first row written.

    Re-opening an existing log (a resumed run) keeps its rows up to ``resume_step`` and
    appends after them, so a resumed run does not duplicate steps.
    """

    def __init__(self, run_dir: Path, resume_step: int | None = None):
        self.path = Path(run_dir) / METRICS_CSV
        self._fields: list[str] | None = None
        if self.path.exists():
            with open(self.path, newline="") as f:
                reader = csv.DictReader(f)
                self._fields = reader.fieldnames
                kept = [r for r in reader if resume_step is None or int(r["step"]) <= resume_step]
            self._rewrite(kept)

    def _rewrite(self, rows: list[dict[str, str]]) -> None:
        text = io.StringIO(newline="")
        if self._fields:
            writer = csv.DictWriter(text, fieldnames=self._fields)
            writer.writeheader()
            writer.writerows(rows)
        write_atomic(self.path, text.getvalue())

    def append(self, row: dict[str, float | int | str]) -> None:
        if self._fields is None:
            self._fields = list(row)
            with open(self.path, "w", newline="") as f:
                csv.DictWriter(f, fieldnames=self._fields).writeheader()
        with open(self.path, "a", newline="") as f:
            csv.DictWriter(f, fieldnames=self._fields, extrasaction="ignore").writerow(row)

    def read(self) -> list[dict[str, float]]:
        if not self.path.exists():
            return []
        with open(self.path, newline="") as f:
            return [{k: _to_float(v) for k, v in r.items()} for r in csv.DictReader(f)]


def _to_float(value: str) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def plot_losses(run_dir: Path, rows: list[dict[str, float]]) -> Path | None:
    """Draw every ``loss*`` column against ``step`` (log scale) into ``run_dir/loss.png``."""
    if len(rows) < 2:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [r["step"] for r in rows]
    columns = [c for c in rows[0] if c.startswith("loss")]
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=100)
    for column in columns:
        values = [r[column] for r in rows]
        if any(v > 0 for v in values if not math.isnan(v)):
            ax.plot(steps, values, label=column, linewidth=1.5 if column == "loss" else 0.9)
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss (weighted)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    out = Path(run_dir) / LOSS_PNG
    png = io.BytesIO()
    fig.savefig(png, format="png")
    plt.close(fig)
    write_atomic(out, png.getvalue())
    return out
