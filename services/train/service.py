"""``fsnet train``: wire settings, data sources, zenoh and the shared training loop together."""

from __future__ import annotations

import logging
from contextlib import ExitStack
from dataclasses import replace

import numpy as np
import torch

from fsnet.services.train.announce import ModelAnnouncer
from fsnet.services.train.settings import TrainSettings
from fsnet.shared.bop.reader import read_bop_frames
from fsnet.shared.data.box_jitter import BoxJitterConfig
from fsnet.shared.data.replay import ReplayBuffer
from fsnet.shared.data.samples import SampleConfig, samples_from_frame
from fsnet.shared.messages.frame import Frame, decode_frame
from fsnet.shared.model.config import FSNetConfig
from fsnet.shared.model.presets import preset_config
from fsnet.shared.pipeline.signals import stop_event_on_signals
from fsnet.shared.train.config import TrainConfig
from fsnet.shared.train.distributed import init_distributed, shutdown_distributed
from fsnet.shared.train.loop import Trainer, TrainResult, check_new_run
from fsnet.shared.train.presets import preset_train_defaults
from fsnet.shared.train.sources import BatchSource, without_rgb
from fsnet.shared.train.validation import Validator
from fsnet.shared.transport.session import open_session
from fsnet.shared.transport.subscribers import DecodingSubscriber

log = logging.getLogger(__name__)


class TrainingInputError(RuntimeError):
    """No usable training data: an empty dataset, or no frames on the stream in time."""


def build_configs(settings: TrainSettings) -> tuple[TrainConfig, FSNetConfig]:
    """The model config of the preset and the train config from the settings on top of the preset's defaults."""
    model_config = preset_config(settings.preset)
    defaults = preset_train_defaults(settings.preset)
    optim = replace(defaults.optim, lr=settings.lr or defaults.optim.lr,
                    lr_decay_every=settings.lr_decay_every or defaults.optim.lr_decay_every)
    sample = replace(defaults.sample, crop=replace(defaults.sample.crop, n_points=model_config.n_points))
    config = replace(defaults, steps=settings.steps, batch_size=settings.batch_size or defaults.batch_size,
                     seed=settings.seed, device=settings.device, bf16=settings.bf16,
                     checkpoint_every=settings.checkpoint_every, keep_last=settings.keep_last,
                     val_every=settings.val_every, stream_timeout_s=settings.stream_timeout_s,
                     optim=optim, sample=sample)
    return config, model_config


def run_training(settings: TrainSettings) -> TrainResult:
    if not settings.resume:  # refused before any data is read or any rank starts
        check_new_run(settings.out)
    if settings.torch_threads:
        torch.set_num_threads(settings.torch_threads)
    config, model_config = build_configs(settings)
    dist = init_distributed(config.device)
    stop = stop_event_on_signals()
    try:
        with ExitStack() as stack:
            dataset_frames = [without_rgb(f) for d in settings.data
                              for i, f in enumerate(read_bop_frames(d)) if dist.owns(i)]
            if settings.data and not dataset_frames:
                raise TrainingInputError(f"no frames in {', '.join(map(str, settings.data))}")
            buffer = ReplayBuffer(len(dataset_frames) + settings.replay_frames, config.sample)
            source = BatchSource(buffer)
            source.add_frames(dataset_frames)
            session = None
            if settings.subscribe or settings.zenoh_connect or settings.zenoh_listen:
                session = stack.enter_context(open_session(settings))
            if session is not None and settings.subscribe:
                def on_frame(frame: Frame, _sample: object) -> None:
                    if dist.owns(frame.meta.seq):
                        buffer.add(frame)
                stack.enter_context(DecodingSubscriber(session, settings.subscribe, decode_frame, on_frame))
            try:
                source.wait_ready(1, config.stream_timeout_s)
            except TimeoutError as e:
                raise TrainingInputError(str(e)) from None
            announcer = None
            if session is not None and dist.is_main:
                announcer = ModelAnnouncer(session, settings.model_name, settings.out.name, model_config.preset,
                                           model_config.rotation.name, list(model_config.categories),
                                           settings.signing_key, settings.announce_grace_s)
                stack.callback(announcer.close)
            validator = _validator(settings, config) if settings.val_data and settings.val_every else None
            trainer = Trainer(config, model_config, source, settings.out, dist, resume=settings.resume,
                              init_from=settings.init_from, validator=validator,
                              on_checkpoint=announcer.announce if announcer else None)
            result = trainer.run(stop)
            log.info("stopped at step %d (%.1f samples/s), last checkpoint %s", result.step, result.samples_per_s,
                     result.last_checkpoint.path if result.last_checkpoint else None)
            return result
    finally:
        shutdown_distributed()


def _validator(settings: TrainSettings, config: TrainConfig) -> Validator:
    rng = np.random.default_rng(12345)  # the same validation objects in every run
    # Validation crops the ground-truth box, without jitter: what inference with perfect detections sees.
    no_jitter = BoxJitterConfig(shift_fraction=0.0, scale_range=(1.0, 1.0))
    val_sample = SampleConfig(crop=config.sample.crop, jitter=no_jitter)
    samples = []
    for frame in read_bop_frames(settings.val_data):
        samples.extend(samples_from_frame(frame, val_sample, rng))
        if len(samples) >= config.val_objects:
            break
    if not samples:
        raise TrainingInputError(f"no usable validation object in {settings.val_data}")
    return Validator(samples[:config.val_objects])
