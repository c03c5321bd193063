"""``fsnet train``: flags mirror :class:`TrainSettings` (each also readable from ``FSNET_<NAME>``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from fsnet.services.errors import fail, settings_or_exit
from fsnet.services.zenoh_options import ZenohConnectOpt, ZenohListenOpt, ZenohModeOpt, zenoh_overrides


def train(
    preset: Annotated[str | None, typer.Option(help="network preset: cpu or paper [default: cpu]")] = None,
    out: Annotated[Path | None, typer.Option(help="run folder [default: runs/train]")] = None,
    data: Annotated[list[Path] | None, typer.Option(help="BOP dataset folder (repeatable)")] = None,
    val_data: Annotated[Path | None, typer.Option(help="BOP dataset folder for validation")] = None,
    subscribe: Annotated[str | None, typer.Option(help="zenoh key of live frames, e.g. 'fsnet/frames/**'")] = None,
    steps: Annotated[int | None, typer.Option(help="total training steps [default: 1000]")] = None,
    batch_size: Annotated[int | None, typer.Option(help="objects per step [default: the preset's]")] = None,
    lr: Annotated[float | None, typer.Option(help="peak learning rate [default: the preset's]")] = None,
    lr_decay_every: Annotated[int | None, typer.Option(help="steps between learning-rate drops")] = None,
    device: Annotated[str | None, typer.Option(help="auto, cpu, cuda or cuda:N [default: auto]")] = None,
    bf16: Annotated[bool | None, typer.Option("--bf16/--no-bf16", help="bf16 autocast on CUDA")] = None,
    seed: Annotated[int | None, typer.Option(help="random seed [default: 0]")] = None,
    resume: Annotated[bool | None, typer.Option("--resume/--no-resume", help="continue the run in --out")] = None,
    init_from: Annotated[Path | None, typer.Option(help="start from this checkpoint's weights")] = None,
    checkpoint_every: Annotated[int | None, typer.Option(help="steps between checkpoints [default: 500]")] = None,
    keep_last: Annotated[int | None, typer.Option(help="checkpoints kept [default: 3]")] = None,
    val_every: Annotated[int | None, typer.Option(help="steps between validations (0: never)")] = None,
    replay_frames: Annotated[int | None, typer.Option(help="live frames held [default: 256]")] = None,
    stream_timeout_s: Annotated[float | None, typer.Option(help="wait for the first frames [default: 60]")] = None,
    model_name: Annotated[str | None, typer.Option(help="announced on fsnet/models/<name> [default: fsnet]")] = None,
    torch_threads: Annotated[int | None, typer.Option(help="torch intra-op threads [default: torch's]")] = None,
    announce_grace_s: Annotated[float | None, typer.Option(
        help="keep serving the last checkpoint's weights this long before exiting [default: 10]")] = None,
    zenoh_mode: ZenohModeOpt = None,
    zenoh_connect: ZenohConnectOpt = None,
    zenoh_listen: ZenohListenOpt = None,
) -> None:
    """Train FS-Net on frames from zenoh (--subscribe) and/or BOP datasets (--data), on CUDA or the CPU."""
    from fsnet.services.train.service import TrainingInputError, run_training
    from fsnet.services.train.settings import TrainSettings
    from fsnet.shared.model.checkpoint import ModelCheckpointError
    from fsnet.shared.train.loop import RunExistsError

    settings = settings_or_exit(
        TrainSettings, preset=preset, out=out, data=data or None, val_data=val_data, subscribe=subscribe, steps=steps,
        batch_size=batch_size, lr=lr, lr_decay_every=lr_decay_every, device=device, bf16=bf16, seed=seed,
        resume=resume, init_from=init_from, checkpoint_every=checkpoint_every, keep_last=keep_last,
        val_every=val_every, replay_frames=replay_frames, stream_timeout_s=stream_timeout_s, model_name=model_name,
        torch_threads=torch_threads, announce_grace_s=announce_grace_s,
        **zenoh_overrides(zenoh_mode, zenoh_connect, zenoh_listen))
    try:
        result = run_training(settings)
    except (TrainingInputError, ModelCheckpointError, RunExistsError, RuntimeError) as e:
        raise fail(str(e), code=3) from None
    failures = f", {result.checkpoint_failures} checkpoint writes failed" if result.checkpoint_failures else ""
    typer.echo(f"step {result.step}, loss {result.final_loss:.4f}, {result.samples_per_s:.1f} samples/s, "
               f"checkpoint {result.last_checkpoint.path if result.last_checkpoint else '-'}{failures}")
    if not result.final_saved:
        raise fail(f"the checkpoint of step {result.step} could not be written (see the log above)", code=3)
