"""``fsnet bench model``: FS-Net inference latency and training throughput, fast path vs eager reference.

For each preset (``cpu``, ``paper``), on one device (CUDA when present, else CPU), with synthetic
crops of the preset's point count (shared/model/synthetic.py):

- ``P_infer_ms_b1`` / ``P_infer_ms_b8`` / ``P_infer_ms_b10``: eval-mode forward, milliseconds per object at
  batch 1, 8 and 10 (``fsnet serve``'s network batch for five objects at its default two draws);
- ``P_train_samples_per_s``: one training step (forward with the ground-truth mask, loss, backward,
  Adam step) at batch 32, fast path;
- ``P_reference_train_samples_per_s``: the same step with the eager reference (every 3DGC
  neighbour tensor materialised, the heads' concatenated input built: written like the public
  gcn3d.py), same weights; ``P_train_speedup`` is the ratio;
- ``P_peak_mem_mb``: peak memory during the fast training steps: on CUDA the peak allocated by
  torch, on CPU the process's peak resident set (Linux VmHWM, reset before the steps), MB;
- with ``onnxruntime`` (CPU): ``P_onnxruntime_ms_bB`` the same weights exported to ONNX
  (shared/export) and run by ONNX Runtime with as many threads as torch, post-processing included, and
  ``P_onnxruntime_torch_ms_bB`` eager torch timed in the same loop (the two alternate, so a busy
  neighbour slows both alike), milliseconds per object at the batches of :data:`SERVING_BATCHES`;
  ``P_onnxruntime_speedup_bB`` is torch's time over ONNX Runtime's.

Times are the best of the repeats (the machine's capacity; on a shared machine the median mostly
measures the neighbours). The benchmark prints nothing itself; ``progress`` receives one line per
measurement.
"""

from __future__ import annotations

import resource
import time
from collections.abc import Callable
from pathlib import Path

import torch

from fsnet.shared.model import FSNet, preset_config
from fsnet.shared.model.synthetic import synthetic_batch

PRESETS = ("cpu", "paper")
#: Network batches of ``fsnet serve`` at its default two draws per object (one and five objects) and the
#: benchmark's own batches 1 and 8.
SERVING_BATCHES = (1, 2, 8, 10)
#: The eval batches timed for every preset.
INFER_BATCHES = (1, 8, 10)


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _best_seconds(fn: Callable[[], object], repeats: int, warmup: int, device: torch.device) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        _sync(device)
        start = time.perf_counter()
        fn()
        _sync(device)
        times.append(time.perf_counter() - start)
    return min(times)


def _best_alternating(fns: tuple[Callable[[], object], ...], repeats: int, warmup: int) -> list[float]:
    """Best seconds of each function, timed in turn within every repeat (CPU)."""
    for _ in range(warmup):
        for fn in fns:
            fn()
    times: list[list[float]] = [[] for _ in fns]
    for _ in range(repeats):
        for fn, out in zip(fns, times, strict=True):
            start = time.perf_counter()
            fn()
            out.append(time.perf_counter() - start)
    return [min(t) for t in times]


def bench_onnxruntime(name: str, model: FSNet, repeats: int, progress: Callable[[str], None]) -> dict[str, float]:
    """ONNX Runtime against eager torch at :data:`SERVING_BATCHES` (keys in the module docstring)."""
    import tempfile

    from fsnet.shared.data import CropConfig
    from fsnet.shared.export import export_model, load_export
    from fsnet.shared.model.checkpoint import model_json

    config = model.config
    figures: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "onnx"
        export_model(model, "onnx", folder, model_json(model), CropConfig(n_points=config.n_points),
                     {"checkpoint": "fsnet bench model: the benchmark's random weights"})
        exported = load_export(folder)
        model.eval()
        for b in SERVING_BATCHES:
            batch = synthetic_batch(config.n_points, b, seed=b)
            points, category = batch["points"], batch["category"]
            with torch.inference_mode():
                s_torch, s_ort = _best_alternating((lambda p=points, c=category: model(p, c),
                                                    lambda p=points, c=category: exported(p, c)),
                                                   repeats if b <= 2 else max(3, repeats // 4), 2)
            figures[f"{name}_onnxruntime_torch_ms_b{b}"] = 1e3 * s_torch / b
            figures[f"{name}_onnxruntime_ms_b{b}"] = 1e3 * s_ort / b
            figures[f"{name}_onnxruntime_speedup_b{b}"] = s_torch / s_ort
            progress(f"{name}: batch {b}: torch {1e3 * s_torch / b:.2f} ms per object, ONNX Runtime "
                     f"{1e3 * s_ort / b:.2f} ms ({s_torch / s_ort:.2f}x)")
    return figures


def _reset_peak(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
        return
    try:  # Linux: writing 5 to clear_refs resets the peak resident set of this process
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass


def _peak_mb(device: torch.device) -> float:
    if device.type == "cuda":
        return torch.cuda.max_memory_allocated(device) / 2**20
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB, lifetime peak


def _to(batch: dict[str, torch.Tensor], device: torch.device) -> dict[str, torch.Tensor]:
    return {k: v.to(device) for k, v in batch.items()}


def _train_step(model: FSNet, optimizer: torch.optim.Optimizer, batch: dict[str, torch.Tensor]) -> None:
    out = model(batch["points"], batch["category"], object_mask=batch["seg"])
    loss = model.loss(out, batch)["total"]
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()


def bench_preset(name: str, device: torch.device, train_batch: int = 32, train_steps: int = 3,
                 reference_steps: int = 2, infer_repeats: int = 20, reference: bool = True,
                 progress: Callable[[str], None] | None = None, onnxruntime: bool = False) -> dict[str, float]:
    """The figures of one preset (keys prefixed with ``name``)."""
    say = progress or (lambda _line: None)
    torch.manual_seed(0)
    config = preset_config(name)
    model = config.setup("fast").to(device)
    figures: dict[str, float] = {}

    model.eval()
    for b in INFER_BATCHES:
        batch = _to(synthetic_batch(config.n_points, b, seed=b), device)
        with torch.inference_mode():
            s = _best_seconds(lambda batch=batch: model(batch["points"], batch["category"]),
                              infer_repeats if b == 1 else max(3, infer_repeats // 4), 3, device)
        figures[f"{name}_infer_ms_b{b}"] = 1e3 * s / b
        say(f"{name}: inference at batch {b}: {figures[f'{name}_infer_ms_b{b}']:.2f} ms per object")
    if onnxruntime:
        if device.type != "cpu":
            raise ValueError("the ONNX Runtime comparison runs on the CPU (--device cpu)")
        figures.update(bench_onnxruntime(name, model, infer_repeats, say))

    train = _to(synthetic_batch(config.n_points, train_batch, seed=0), device)
    model.train()
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)
    _train_step(model, optimizer, train)  # warm-up (kernel build, allocator)
    _reset_peak(device)
    s = _best_seconds(lambda: _train_step(model, optimizer, train), train_steps, 0, device)
    figures[f"{name}_peak_mem_mb"] = _peak_mb(device)
    figures[f"{name}_train_samples_per_s"] = train_batch / s
    say(f"{name}: training at batch {train_batch}: {train_batch / s:.1f} samples/s "
        f"({s:.2f} s per step), peak {figures[f'{name}_peak_mem_mb']:.0f} MB")

    if reference:
        ref = config.setup("reference").to(device)
        ref.load_state_dict(model.state_dict())
        ref.train()
        ref_opt = torch.optim.Adam(ref.parameters(), lr=1e-4)
        s_ref = _best_seconds(lambda: _train_step(ref, ref_opt, train), reference_steps, 1, device)
        figures[f"{name}_reference_train_samples_per_s"] = train_batch / s_ref
        figures[f"{name}_train_speedup"] = s_ref / s
        say(f"{name}: eager reference: {train_batch / s_ref:.2f} samples/s ({s_ref:.1f} s per step), "
            f"speed-up {s_ref / s:.1f}x")
    return figures


def run_model_bench(presets: tuple[str, ...] = PRESETS, device: str | torch.device | None = None,
                    train_batch: int = 32, train_steps: int = 3, reference_steps: int = 2,
                    infer_repeats: int = 20, reference: bool = True,
                    progress: Callable[[str], None] | None = None, onnxruntime: bool = False) -> dict[str, float]:
    """Run the model benchmark; returns the ``--json`` figures (see the module docstring).

    Args:
        presets: which presets to measure.
        device: ``None``: CUDA when available, else CPU.
        train_batch: batch of the training steps (the targets are stated at 32).
        train_steps, reference_steps: timed training steps (best of) for the fast path and the reference.
        infer_repeats: timed forwards at batch 1 (a quarter of that at batch 8).
        reference: also time the eager reference (slow: tens of seconds a step for ``paper`` on a CPU).
        progress: called with one line of text per measurement.
        onnxruntime: also time the model exported to ONNX under ONNX Runtime (CPU; needs the export extra).
    """
    dev = torch.device(device) if device is not None else torch.device("cuda" if torch.cuda.is_available()
                                                                        else "cpu")
    figures: dict[str, float] = {}
    for name in presets:
        figures.update(bench_preset(name, dev, train_batch, train_steps, reference_steps, infer_repeats,
                                    reference, progress, onnxruntime))
    figures["threads"] = float(torch.get_num_threads())
    figures["cuda"] = float(dev.type == "cuda")
    return figures
