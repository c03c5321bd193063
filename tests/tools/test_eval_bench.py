"""`fsnet bench eval`: runs end to end on a few objects and writes every --json key (no timing asserted)."""

from __future__ import annotations

import json
import math

from typer.testing import CliRunner

from fsnet.services.cli import app
from fsnet.shared.categories import CATEGORIES
from fsnet.shared.evaluation import PoseEvaluator
from fsnet.tools.bench.eval import synthetic_pairs


def test_bench_eval_writes_every_key(tmp_path):
    path = tmp_path / "eval.json"
    result = CliRunner().invoke(app, ["bench", "eval", "--objects", "12", "--repeats", "1", "--json", str(path)])
    assert result.exit_code == 0, result.output
    figures = json.loads(path.read_text())
    for key in ("iou_ms_pair", "iou_ms_symmetric", "eval_objects_per_s", "iou_first_call_s"):
        assert math.isfinite(figures[key]) and figures[key] > 0, key
        assert key in result.output
    # bottle, bowl, can, and the mug of every other round: 7 of 12
    assert figures["eval_symmetric_fraction"] == 7 / 12 and figures["objects"] == 12


def test_synthetic_predictions_err_as_a_trained_network():
    pairs = synthetic_pairs(60, seed=3)
    assert [gt.category for _, gt in pairs[:6]] == list(CATEGORIES)
    assert [p.model_dump() for p, _ in synthetic_pairs(60, seed=3)] == [p.model_dump() for p, _ in pairs]  # seeded
    evaluator = PoseEvaluator()
    records = [evaluator.add_estimate(pred, gt) for pred, gt in pairs]
    assert all(r.rot_err_deg < 25 and r.trans_err_cm < 6 for r in records)
    assert 0.3 < sum(r.iou_3d for r in records) / len(records) < 0.95
