"""The record of gated promotion (shared/train/promotion.py) in the run folder: ``promotion.csv`` and the
``promoted/`` model.

One row per candidate checkpoint: ``step`` (int), ``score`` (float, lower is better), ``served_score``
(the bar it was held to; empty when nothing was served yet), ``promoted`` (0 or 1) and ``gate_set`` (the
fingerprint of the validation samples that gave the scores, ``Validator.fingerprint``; empty in files
written before it existed). Scores are comparable only within one gate set, so a resumed run takes its bar
from the rows of its own set. Kept apart from the gate so that ``fsnet up``'s status line reads it without
loading torch.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

PROMOTION_CSV = "promotion.csv"
#: The last promoted model of a run (model.safetensors + model.json), never pruned: what its servers serve.
PROMOTED_DIR = "promoted"
_FIELDS = ("step", "score", "served_score", "promoted")
_GATE_SET = "gate_set"


@dataclass(frozen=True)
class PromotionDecision:
    step: int
    score: float
    served_score: float | None  # the bar the candidate was held to (None: nothing served yet)
    promoted: bool
    gate_set: str = ""  # fingerprint of the validation samples ("" in files older than the column)


def record_decision(run_dir: Path, decision: PromotionDecision) -> None:
    path = Path(run_dir) / PROMOTION_CSV
    new = not path.exists()
    with open(path, "a", newline="") as f:
        writer = csv.writer(f)
        if new:
            writer.writerow((*_FIELDS, _GATE_SET))
        bar = "" if decision.served_score is None else f"{decision.served_score:.6f}"
        writer.writerow([decision.step, f"{decision.score:.6f}", bar, int(decision.promoted), decision.gate_set])


def read_decisions(run_dir: Path) -> list[PromotionDecision]:
    """Every decision recorded in ``run_dir`` (none for a run without a gate)."""
    path = Path(run_dir) / PROMOTION_CSV
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if set(_FIELDS) <= r.keys() and r["promoted"] in ("0", "1")]
    return [PromotionDecision(int(r["step"]), float(r["score"]),
                              float(r["served_score"]) if r["served_score"] else None, r["promoted"] == "1",
                              r.get(_GATE_SET) or "")
            for r in rows]


def served_score(decisions: list[PromotionDecision]) -> float | None:
    """The bar after ``decisions``: the last promoted score, else the bar the first candidate was held to."""
    promoted = [d for d in decisions if d.promoted]
    if promoted:
        return promoted[-1].score
    return decisions[0].served_score if decisions else None


def resumed_served_score(run_dir: Path, gate_set: str) -> float | None:
    """The bar a resumed run holds its candidates to, from the decisions made on the same gate set (None:
    none yet, or the set changed, and the served model must be scored afresh)."""
    return served_score([d for d in read_decisions(run_dir) if d.gate_set == gate_set])
