"""Sources of new models: a watched checkpoint path and model announcements over zenoh.

Both only *request* a load from :class:`ModelRegistry`, which builds and warms the model in the
background and swaps it in between batches (or keeps the old one if the new one fails).

Announcements: a signed :class:`ModelAnnouncement` on ``fsnet/models/<name>`` names the weights key;
the service verifies the signature before fetching anything, then queries the key and expects one
reply whose payload is the ``model.safetensors`` bytes and whose attachment is the ``model.json``
bytes. Both must match the announced size and SHA-256 digests before anything is built from them.
"""

from __future__ import annotations

import hashlib
import logging
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import zenoh

from fsnet.shared.inference.checkpoints import (
    ModelLoadError,
    build_model,
    checkpoint_signature,
    load_checkpoint_model,
    parse_model_json,
    recorded_crop,
)
from fsnet.shared.inference.detector_slot import DetectorSlot
from fsnet.shared.inference.metrics import InferenceMetrics
from fsnet.shared.inference.model import ModelFactory, ModelIdentity, PoseModel
from fsnet.shared.inference.registry import ModelRegistry
from fsnet.shared.messages import ModelAnnouncement, decode_model_announcement
from fsnet.shared.messages.keys import models_key
from fsnet.shared.security import AnnouncementRefused, VerifyKey, verify_announcement
from fsnet.shared.transport import DecodingSubscriber

log = logging.getLogger(__name__)


def registry_loader(registry: ModelRegistry, factory: ModelFactory) -> Callable[[Path], None]:
    """What a :class:`CheckpointWatcher` of the pose model does with a changed checkpoint: a background load."""
    return lambda path: registry.request_load(str(path), lambda: load_checkpoint_model(path, factory))


class CheckpointWatcher:
    """Poll ``resolve()`` every ``interval_s``; call ``load(path)`` whenever the checkpoint's files change.

    Polling (stat only) rather than inotify: it works on every filesystem, including bind mounts
    and network volumes, and costs nothing at a 1-2 s interval. The first poll loads whatever is
    there, so this is also how the service loads its start-up model (and its detector).
    """

    def __init__(self, resolve: Callable[[], Path | None], load: Callable[[Path], Any], interval_s: float = 2.0,
                 watch: bool = True, name: str = "fsnet-checkpoint-watch"):
        self._resolve = resolve
        self._load = load
        self._interval_s = interval_s
        self._seen: tuple[Any, ...] | None = None
        self._stop = threading.Event()
        self.poll()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        if watch:
            self._thread.start()

    def poll(self) -> None:
        path = self._resolve()
        signature = checkpoint_signature(path)
        if path is None or signature is None or signature == self._seen:
            return
        self._seen = signature
        self._load(path)

    def _run(self) -> None:
        while not self._stop.wait(self._interval_s):
            try:
                self.poll()
            except OSError as e:  # a checkpoint being replaced can vanish between resolve and stat
                log.debug("checkpoint poll: %s", e)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=10)


def fetch_announced_model(session: zenoh.Session, announcement: ModelAnnouncement, factory: ModelFactory,
                          timeout_s: float = 30.0) -> PoseModel:
    """Query the announced weights, check them against the announcement's size and digests, build the model."""
    weights, config = fetch_announced_bytes(session, announcement, timeout_s)
    key = announcement.weights_key
    model_json = parse_model_json(config, key)
    identity = ModelIdentity(announcement.version, announcement.sha256, key, recorded_crop(model_json),
                             config_sha256=announcement.config_sha256)
    return build_model(weights, model_json, identity, factory)


def fetch_announced_bytes(session: zenoh.Session, announcement: ModelAnnouncement, timeout_s: float = 30.0
                          ) -> tuple[bytes, bytes]:
    """Query the announced weights: the ``model.safetensors`` and ``model.json`` bytes, each checked against
    the announcement's size and digests.

    Whoever answers the query, the bytes are only used if they are the ones the (verified) announcement names.
    """
    key = announcement.weights_key
    for reply in session.get(key, timeout=timeout_s):
        if reply.err is not None:
            raise ModelLoadError(f"{key} answered an error: {reply.err.payload.to_bytes()[:200]!r}")
        weights = reply.ok.payload.to_bytes()
        if len(weights) != announcement.nbytes:
            raise ModelLoadError(f"{key}: got {len(weights)} bytes, the announcement says {announcement.nbytes}")
        sha256 = hashlib.sha256(weights).hexdigest()
        if sha256 != announcement.sha256:
            raise ModelLoadError(f"{key}: SHA-256 {sha256} does not match the announced {announcement.sha256}")
        if reply.ok.attachment is None:
            raise ModelLoadError(f"{key}: the reply has no model.json attachment")
        config = reply.ok.attachment.to_bytes()
        if hashlib.sha256(config).hexdigest() != announcement.config_sha256:
            raise ModelLoadError(f"{key}: model.json does not match the announced config_sha256")
        return weights, config
    raise ModelLoadError(f"no reply from {key} within {timeout_s:.0f} s")


class AnnouncementReloader:
    """Subscribe to model announcements on ``key``; load each one that is authentic and new.

    Refused before anything is fetched, counted in ``fsnet_model_announcements_total{result}`` and
    logged: announcements not signed by ``verify_key`` (unless ``allow_unsigned``, development only),
    one published on another model's key, replays (not newer than the last one accepted for that
    model name, so an old signed announcement cannot roll a server back), and detectors announced to
    a server that runs none (``detectors`` None).

    A pose model goes to the registry's loader thread; a detector (``kind`` "detector") is fetched and
    loaded on this reloader's own thread into ``detectors``, which keeps its detector if the candidate
    fails. Neither ever runs in zenoh's callback.
    """

    def __init__(self, session: zenoh.Session, key: str, registry: ModelRegistry, factory: ModelFactory,
                 metrics: InferenceMetrics, verify_key: VerifyKey | None, allow_unsigned: bool = False,
                 timeout_s: float = 30.0, detectors: DetectorSlot | None = None):
        self._session = session
        self._detectors = detectors
        self._detector_loads = ThreadPoolExecutor(max_workers=1, thread_name_prefix="fsnet-detector-fetch")
        self._registry = registry
        self._factory = factory
        self._metrics = metrics
        self._verify_key = verify_key
        self._allow_unsigned = allow_unsigned
        self._timeout_s = timeout_s
        self._newest_ns: dict[str, int] = {}
        if verify_key is None and not allow_unsigned:
            log.warning("no model verify key (FSNET_MODEL_VERIFY_KEY): every model announcement will be refused")
        self.subscriber = DecodingSubscriber(session, key, decode_model_announcement, self._on_announcement)

    def _check(self, announcement: ModelAnnouncement, sample_key: str) -> None:
        if sample_key != models_key(announcement.name):
            raise AnnouncementRefused("wrong_key", f"announcement of {announcement.name!r} arrived on {sample_key}")
        verify_announcement(announcement, self._verify_key, self._allow_unsigned)
        if announcement.kind == "detector" and self._detectors is None:
            raise AnnouncementRefused("no_detector", f"detector {announcement.version!r} announced, but this server "
                                      "runs no detector (--detector none)")
        newest = self._newest_ns.get(announcement.name, -1)
        if announcement.created_ns <= newest:
            raise AnnouncementRefused("replayed", f"announcement {announcement.version!r} is not newer than the "
                                      f"last one accepted for {announcement.name!r}")

    def _on_announcement(self, announcement: ModelAnnouncement, sample: zenoh.Sample) -> None:
        try:
            self._check(announcement, str(sample.key_expr))
        except AnnouncementRefused as e:
            self._metrics.announcements.labels(result=e.reason).inc()
            log.warning("refused model announcement (%s): %s", e.reason, e)
            return
        self._newest_ns[announcement.name] = announcement.created_ns
        self._metrics.announcements.labels(result="accepted").inc()
        if announcement.kind == "detector":
            log.info("detector %s announced, fetching %s", announcement.version, announcement.weights_key)
            self._detector_loads.submit(self._load_detector, announcement)
            return
        current = self._registry.current
        if current is not None and (current.info.sha256, current.info.config_sha256) == (
                announcement.sha256, announcement.config_sha256):
            return
        log.info("model %s announced, fetching %s", announcement.version, announcement.weights_key)
        # Only hand over: the query and the load run on the registry's loader thread, not this callback.
        self._registry.request_load(announcement.weights_key, lambda: fetch_announced_model(
            self._session, announcement, self._factory, self._timeout_s))

    def _load_detector(self, announcement: ModelAnnouncement) -> None:
        self._detectors.load_announced(announcement.weights_key, announcement.version,
                                       lambda: fetch_announced_bytes(self._session, announcement, self._timeout_s))

    def close(self) -> None:
        self.subscriber.close()
        self._detector_loads.shutdown(wait=True, cancel_futures=True)
