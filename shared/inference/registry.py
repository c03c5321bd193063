"""The model being served, and background loading of the next one.

Loads run on one background thread: a new model is built, warmed up (a forward pass at the
batch sizes the worker will use, which also catches a model that loads but cannot run) and only
then published as :attr:`ModelRegistry.current`. The inference worker reads ``current`` once per
batch, so a swap always falls between two batches and no request ever sees half a model. A model
that fails to load or warm is reported (:attr:`last_event`, a metric, a log line) and the old one
keeps serving. Requests that arrive while a load is running coalesce: only the newest is loaded.
A candidate that is the model already served (the same weights, ``model.json`` content and version)
is dropped before its warm-up; an edit of ``model.json`` alone makes a new model.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fsnet.shared.categories import CATEGORIES
from fsnet.shared.inference.metrics import InferenceMetrics
from fsnet.shared.inference.model import ModelInfo, PoseModel, check_prediction

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LoadEvent:
    """The outcome of the latest load attempt."""

    origin: str
    ok: bool
    version: str | None
    error: str | None
    at_ns: int


def warm_up(model: PoseModel, batch_sizes: tuple[int, ...]) -> None:
    """Run the model once per batch size on plausible points; raise if it fails or misbehaves."""
    rng = np.random.default_rng(0)
    n = model.info.n_points
    for b in batch_sizes:
        points = (rng.normal(0.0, 0.05, (b, n, 3)) + [0.0, 0.0, 0.8]).astype(np.float32)
        category = np.arange(b, dtype=np.int64) % len(CATEGORIES)
        check_prediction(model.predict(points, category), b)


def _same_model(a: ModelInfo, b: ModelInfo) -> bool:
    """The same weights, the same config (a model.json-only edit is a new model) and the same version."""
    return (a.sha256, a.config_sha256, a.version) == (b.sha256, b.config_sha256, b.version)


class ModelRegistry:
    def __init__(self, metrics: InferenceMetrics, warm_batch_sizes: tuple[int, ...] = (1,)):
        self._metrics = metrics
        self._warm_batch_sizes = warm_batch_sizes
        self._current: PoseModel | None = None
        self._pending: tuple[str, Callable[[], PoseModel]] | None = None
        self._busy = False
        self._cond = threading.Condition()
        self._closed = False
        self.last_event: LoadEvent | None = None
        self._thread = threading.Thread(target=self._run, name="fsnet-model-loader", daemon=True)
        self._thread.start()

    @property
    def current(self) -> PoseModel | None:
        """The model serving now (a plain attribute read: swaps are atomic)."""
        return self._current

    @property
    def loading(self) -> bool:
        with self._cond:
            return self._busy or self._pending is not None

    def request_load(self, origin: str, load: Callable[[], PoseModel]) -> None:
        """Load ``load()`` in the background and swap it in once warm; returns at once."""
        with self._cond:
            self._pending = (origin, load)
            self._cond.notify_all()

    def wait_idle(self, timeout_s: float) -> bool:
        """Block until no load is pending or running; False on timeout."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._busy or self._pending is not None:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
        return True

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._thread.join(timeout=30)

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._pending is None and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                origin, load = self._pending
                self._pending, self._busy = None, True
            try:
                self._load(origin, load)
            finally:
                with self._cond:
                    self._busy = False
                    self._cond.notify_all()

    def _load(self, origin: str, load: Callable[[], PoseModel]) -> None:
        try:
            model = load()
            current = self._current
            if current is not None and _same_model(current.info, model.info):
                log.debug("%s is the model already served (%s)", origin, model.info.version)
                return
            warm_up(model, self._warm_batch_sizes)
        except Exception as e:  # any failure of a candidate model is reported; the old model stays
            self.last_event = LoadEvent(origin, False, None, f"{type(e).__name__}: {e}", time.time_ns())
            self._metrics.reloads.labels(result="failed").inc()
            log.error("model from %s failed to load, still serving %s: %s", origin,
                      self._current.info.version if self._current else "nothing", self.last_event.error)
            return
        self._current = model
        self.last_event = LoadEvent(origin, True, model.info.version, None, time.time_ns())
        self._metrics.reloads.labels(result="ok").inc()
        self._metrics.serving(model.info.version)
        log.info("serving model %s (%s, %d points) from %s", model.info.version, model.info.preset,
                 model.info.n_points, origin)
