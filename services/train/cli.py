"""``fsnet train``: its flags are generated from :class:`TrainSettings` (each also ``FSNET_<NAME>``)."""

from __future__ import annotations

import typer

from fsnet.services.errors import fail
from fsnet.services.train.detector_settings import DetectorTrainSettings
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


def train_detector(settings: DetectorTrainSettings) -> None:
    """Train the 2D detector of the six categories on BOP frames from scratch, in two stages (docs/detection.md)."""
    from contextlib import ExitStack

    import torch

    from fsnet.services.train.announce import ModelAnnouncer
    from fsnet.shared.detection.checkpoint import DetectorCheckpointError
    from fsnet.shared.detection.classifier_train import CropClassifierTrainer
    from fsnet.shared.detection.train import DetectorTrainer
    from fsnet.shared.pipeline.signals import stop_event_on_signals
    from fsnet.shared.train.distributed import pick_device
    from fsnet.shared.train.loop import RunExistsError
    from fsnet.shared.transport.session import open_session

    if (error := settings.stage_error()) is not None:
        raise fail(error, code=3)
    if settings.torch_threads:
        torch.set_num_threads(settings.torch_threads)
    try:
        config = settings.train_config()
        with ExitStack() as stack:
            announce = None
            if settings.zenoh_connect or settings.zenoh_listen:  # servers follow its checkpoints
                session = stack.enter_context(open_session(settings))
                net = config.model
                announcer = ModelAnnouncer(session, settings.model_name, settings.out.name, net.backbone, "fcos",
                                           list(net.categories), settings.signing_key, settings.announce_grace_s,
                                           kind="detector")
                stack.callback(announcer.close)
                announce = announcer.announce
            if settings.stage == "classifier":
                trainer = CropClassifierTrainer(settings.classifier_config(), settings.first_stage, settings.data,
                                                settings.out, resume=settings.resume,
                                                category_map=settings.object_mappings(), on_checkpoint=announce)
            else:
                trainer = DetectorTrainer(config, settings.data, settings.out, resume=settings.resume,
                                          device=pick_device(settings.device), category_map=settings.object_mappings(),
                                          on_checkpoint=announce)
            result = trainer.run(stop_event_on_signals())
    except (RunExistsError, DetectorCheckpointError, FileNotFoundError, ValueError) as e:
        raise fail(str(e), code=3) from None
    saved = result.last_checkpoint
    rate = (f"{result.images_per_s:.1f} images/s" if settings.stage == "detector"
            else f"{result.crops_per_s:.0f} crops/s")
    typer.echo(f"step {result.step}, loss {result.final_loss:.4f}, {rate}, checkpoint {saved.path if saved else '-'}")
    if saved is None or saved.step != result.step:
        raise fail(f"the checkpoint of step {result.step} could not be written (see the log above)", code=3)
