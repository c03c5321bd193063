"""``fsnet bench model``: FS-Net inference latency and training throughput, fast path vs eager reference.

For each preset (``cpu``, ``paper``), on one device (CUDA when present, else CPU), with synthetic
crops of the preset's point count (shared/model/synthetic.py):

- ``P_infer_ms_b1`` / ``P_infer_ms_b8``: eval-mode forward, milliseconds per object at batch 1 and 8;
- ``P_train_samples_per_s``: one training step (forward with the ground-truth mask, loss, backward,
  Adam step) at batch 32, fast path;
- ``P_reference_train_samples_per_s``: the same step with the eager reference (every 3DGC
  neighbour tensor materialised, the heads' concatenated input built: written like the public
  gcn3d.py), same weights; ``P_train_speedup`` is the ratio;
- ``P_peak_mem_mb``: peak memory during the fast training steps: on CUDA the peak allocated by
  torch, on CPU the process's peak resident set (Linux VmHWM, reset before the steps), MB.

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
                 progress: Callable[[str], None] | None = None) -> dict[str, float]:
    """The figures of one preset (keys prefixed with ``name``)."""
    say = progress or (lambda _line: None)
    torch.manual_seed(0)
    config = preset_config(name)
    model = config.setup("fast").to(device)
    figures: dict[str, float] = {}

    model.eval()
    for b in (1, 8):
        batch = _to(synthetic_batch(config.n_points, b, seed=b), device)
        with torch.inference_mode():
            s = _best_seconds(lambda batch=batch: model(batch["points"], batch["category"]),
                              infer_repeats if b == 1 else max(3, infer_repeats // 4), 3, device)
        figures[f"{name}_infer_ms_b{b}"] = 1e3 * s / b
        say(f"{name}: inference at batch {b}: {figures[f'{name}_infer_ms_b{b}']:.2f} ms per object")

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
                    progress: Callable[[str], None] | None = None) -> dict[str, float]:
    """Run the model benchmark; returns the ``--json`` figures (see the module docstring).

    Args:
        presets: which presets to measure.
        device: ``None``: CUDA when available, else CPU.
        train_batch: batch of the training steps (the targets are stated at 32).
        train_steps, reference_steps: timed training steps (best of) for the fast path and the reference.
        infer_repeats: timed forwards at batch 1 (a quarter of that at batch 8).
        reference: also time the eager reference (slow: tens of seconds a step for ``paper`` on a CPU).
        progress: called with one line of text per measurement.
    """
    dev = torch.device(device) if device is not None else torch.device("cuda" if torch.cuda.is_available()
                                                                        else "cpu")
    figures: dict[str, float] = {}
    for name in presets:
        figures.update(bench_preset(name, dev, train_batch, train_steps, reference_steps, infer_repeats,
                                    reference, progress))
    figures["threads"] = float(torch.get_num_threads())
    figures["cuda"] = float(dev.type == "cuda")
    return figures
