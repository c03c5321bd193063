"""`fsnet bench labels`: the box relabelling measured against real rendered instance masks."""

from __future__ import annotations

import json
import subprocess
import sys

from typer.testing import CliRunner

from fsnet.services.cli import app
from fsnet.shared.categories import CATEGORIES
from fsnet.tools.bench.labels import run_labels_bench


def test_the_box_labels_disagree_with_the_mask_mostly_by_marking_background(tmp_path):
    out = tmp_path / "data"
    made = subprocess.run([sys.executable, "-m", "fsnet.services", "dataset", "--out", str(out), "--split", "test",
                           "--scenes", "3", "--frames-per-scene", "1", "--seed", "5", "--min-objects", "4"],
                          capture_output=True, text=True, timeout=300)
    assert made.returncode == 0, made.stderr[-2000:]
    figures = run_labels_bench(out)
    assert figures["points"] > 1000
    assert 0.5 < figures["box_only_pct"] < 40  # the support plane under every object is labelled object
    assert figures["mask_only_pct"] < figures["box_only_pct"]
    assert {k.removeprefix("box_only_pct_") for k in figures if k.startswith("box_only_pct_")} <= set(CATEGORIES)
    result = CliRunner().invoke(app, ["bench", "labels", "--data", str(out), "--json", str(tmp_path / "l.json")])
    assert result.exit_code == 0, result.output
    assert json.loads((tmp_path / "l.json").read_text())["box_only_pct"] == figures["box_only_pct"]
