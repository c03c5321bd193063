"""The model benchmark runs end to end and reports every --json key (a tiny budget; no timing asserted)."""

from __future__ import annotations

import math

import torch

from fsnet.tools.bench.model import run_model_bench


def test_model_bench_reports_every_key():
    lines: list[str] = []
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as `fsnet bench model` runs by default; robust on a shared 2-core machine
    try:
        figures = run_model_bench(presets=("cpu",), train_batch=2, train_steps=1, reference_steps=1,
                                  infer_repeats=1, progress=lines.append)
    finally:
        torch.set_num_threads(threads)
    for key in ("infer_ms_b1", "infer_ms_b8", "train_samples_per_s", "reference_train_samples_per_s",
                "train_speedup", "peak_mem_mb"):
        value = figures[f"cpu_{key}"]
        assert math.isfinite(value) and value > 0, key
    assert math.isclose(figures["cpu_train_speedup"],
                        figures["cpu_train_samples_per_s"] / figures["cpu_reference_train_samples_per_s"])
    assert len(lines) == 4 and all(line.startswith("cpu: ") for line in lines)
