"""The model benchmark runs end to end and reports every --json key (a tiny budget; no timing asserted)."""

from __future__ import annotations

import math

import pytest
import torch

from fsnet.tools.bench.model import SERVING_BATCHES, run_model_bench


def test_model_bench_reports_every_key():
    lines: list[str] = []
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as `fsnet bench model` runs by default; robust on a shared 2-core machine
    try:
        figures = run_model_bench(presets=("cpu",), train_batch=2, train_steps=1, reference_steps=1,
                                  infer_repeats=1, progress=lines.append)
    finally:
        torch.set_num_threads(threads)
    for key in ("infer_ms_b1", "infer_ms_b8", "infer_ms_b10", "train_samples_per_s", "reference_train_samples_per_s",
                "train_speedup", "peak_mem_mb"):
        value = figures[f"cpu_{key}"]
        assert math.isfinite(value) and value > 0, key
    assert math.isclose(figures["cpu_train_speedup"],
                        figures["cpu_train_samples_per_s"] / figures["cpu_reference_train_samples_per_s"])
    assert len(lines) == 5 and all(line.startswith("cpu: ") for line in lines)


@pytest.mark.slow
def test_model_bench_reports_the_onnxruntime_comparison():
    pytest.importorskip("onnxruntime", reason="onnxruntime is not installed (the optional export extra)")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        figures = run_model_bench(presets=("cpu",), device="cpu", train_batch=2, train_steps=1, infer_repeats=1,
                                  reference=False, onnxruntime=True)
    finally:
        torch.set_num_threads(threads)
    for b in SERVING_BATCHES:
        ort_ms, torch_ms = figures[f"cpu_onnxruntime_ms_b{b}"], figures[f"cpu_onnxruntime_torch_ms_b{b}"]
        assert math.isfinite(ort_ms) and ort_ms > 0 and math.isfinite(torch_ms) and torch_ms > 0
        assert math.isclose(figures[f"cpu_onnxruntime_speedup_b{b}"], torch_ms / ort_ms)
