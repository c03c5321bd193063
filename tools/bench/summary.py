"""``fsnet bench all``: every benchmark in one run, on one machine, with its description."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from fsnet.tools.bench.report import machine_description, write_json

#: The project's performance bar, what each figure is read against: (key, comparison, bound). They are
#: printed as the "target" column of docs/bench/bench.md, beside the figure measured on that machine.
TARGETS: tuple[tuple[str, str, float], ...] = (
    ("transport.frames_per_s", ">=", 1000.0), ("transport.ratio", ">=", 0.6),
    ("render.service_fps", ">=", 10.0), ("render.ratio", ">=", 0.6), ("render.ratio_no_visibility", ">=", 0.85),
    ("model.paper_train_speedup", ">=", 5.0), ("model.paper_infer_ms_b1", "<=", 35.0),
    ("model.cpu_train_samples_per_s", ">=", 20.0), ("model.cpu_infer_ms_b1", "<=", 15.0),
    ("serve.p50_ms_1obj", "<=", 40.0), ("serve.p50_ms_5obj", "<=", 100.0), ("serve.concurrent_errors", "<=", 0.0),
    ("eval.iou_ms_symmetric", "<=", 5.0),
    ("detect.detect_ms_p50", "<=", 40.0), ("detect.estimate_nobox_ms_p50_5obj", "<=", 120.0),
)


def _benchmarks() -> dict[str, Callable[[], dict[str, Any]]]:
    from fsnet.shared.default_model import DEFAULT_DETECTOR_DIR
    from fsnet.tools.bench.detect import run_detect_bench
    from fsnet.tools.bench.eval import run_eval_bench
    from fsnet.tools.bench.model import run_model_bench
    from fsnet.tools.bench.render import run_render_bench
    from fsnet.tools.bench.serve import run_serve_bench
    from fsnet.tools.bench.transport import run_transport_bench

    def model_bench() -> dict[str, Any]:
        import torch

        # One intra-op thread, as fsnet up runs every service: on a 2-core machine shared with other
        # work torch's one thread per core is several times slower (docs/model.md, docs/training.md).
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            return run_model_bench()
        finally:
            torch.set_num_threads(threads)

    serve_command = [sys.executable, "-m", "fsnet.services", "serve", "--no-watch"]
    return {"transport": run_transport_bench, "render": run_render_bench, "model": model_bench,
            "serve": lambda: run_serve_bench(server_command=serve_command), "eval": run_eval_bench,
            "detect": lambda: run_detect_bench(DEFAULT_DETECTOR_DIR, serve_command)}


def run_all_benchmarks(out_dir: Path, echo: Callable[[str], None] = print) -> list[Path]:
    figures: dict[str, Any] = {}
    for name, bench in _benchmarks().items():
        echo(f"--- bench {name}")
        started = time.perf_counter()
        for key, value in bench().items():
            figures[f"{name}.{key}"] = value
        figures[f"{name}.wall_s"] = round(time.perf_counter() - started, 1)
    machine = machine_description()
    json_path = Path(out_dir) / "bench.json"
    write_json(json_path, {**figures, **{f"machine.{k}": v for k, v in machine.items()}})
    md_path = Path(out_dir) / "bench.md"
    md_path.write_text(summary_markdown(figures, machine))
    return [json_path, md_path]


def summary_markdown(figures: dict[str, Any], machine: dict[str, Any]) -> str:
    lines = ["# Benchmarks", "", f"`fsnet bench all` on {machine['cpu_count']} CPU(s) ({machine['processor']}), "
             f"Python {machine['python']}, {time.strftime('%Y-%m-%d')}.", "",
             "| figure | value | target | met |", "|---|---|---|---|"]
    targets = {key: (op, bound) for key, op, bound in TARGETS}
    for key, value in figures.items():
        if key.endswith(".wall_s") or not isinstance(value, int | float):
            continue
        target, met = "", ""
        if key in targets:
            op, bound = targets[key]
            target = f"{op} {bound:g}"
            met = "yes" if (value >= bound if op == ">=" else value <= bound) else "no"
        lines.append(f"| `{key}` | {value:.4g} | {target} | {met} |")
    return "\n".join(lines) + "\n"
