"""``fsnet train``: its flags are generated from :class:`TrainSettings` (each also ``FSNET_<NAME>``)."""

from __future__ import annotations

import typer

from fsnet.services.errors import fail
from fsnet.services.train.settings import TrainSettings


def train(settings: TrainSettings) -> None:
    """Train FS-Net on frames from zenoh (--subscribe) and/or BOP datasets (--data), on CUDA or the CPU."""
    from fsnet.services.train.service import TrainingInputError, run_training
    from fsnet.shared.model.checkpoint import ModelCheckpointError
    from fsnet.shared.train.loop import RunExistsError

    try:
        result = run_training(settings)
    except (TrainingInputError, ModelCheckpointError, RunExistsError, RuntimeError) as e:
        raise fail(str(e), code=3) from None
    failures = f", {result.checkpoint_failures} checkpoint writes failed" if result.checkpoint_failures else ""
    typer.echo(f"step {result.step}, loss {result.final_loss:.4f}, {result.samples_per_s:.1f} samples/s, "
               f"checkpoint {result.last_checkpoint.path if result.last_checkpoint else '-'}{failures}")
    if not result.final_saved:
        raise fail(f"the checkpoint of step {result.step} could not be written (see the log above)", code=3)
