"""The server's 2D detector: loaded, swapped whole on reload, kept when a candidate fails.

A candidate is loaded and run once on a blank frame before it replaces the served detector, so a
detector that loads but cannot run never serves. A failed candidate leaves the previous detector
serving; the reason is :attr:`DetectorSlot.last_event` (``GET /v2/models/detector``) and a log line.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path

from fsnet.shared.detection.checkpoint import detector_from_bytes
from fsnet.shared.detection.detector import Detector
from fsnet.shared.inference.registry import LoadEvent

log = logging.getLogger(__name__)

_WARM_SIZE = (48, 64)  # (height, width) of the blank frame a candidate must get through


def _version(detector: Detector) -> str:
    if detector.version is not None:
        return detector.version
    metadata = detector.description.get("metadata", {})
    run, step = metadata.get("run"), metadata.get("step")
    return f"{run}-step{int(step):06d}" if run is not None and isinstance(step, int) else Path(detector.source).name


class DetectorSlot:
    """Holds at most one :class:`Detector` (``current``); reads of ``current`` are atomic."""

    def __init__(self) -> None:
        self._current: Detector | None = None
        self._lock = threading.Lock()
        self.last_event: LoadEvent | None = None

    @property
    def current(self) -> Detector | None:
        return self._current

    @property
    def version(self) -> str | None:
        detector = self._current
        return None if detector is None else _version(detector)

    def load(self, path: str | Path) -> bool:
        """Load the detector in ``path`` and serve it; False (the previous one kept) when it fails."""
        return self._swap(str(path), lambda: Detector.load(path))

    def load_announced(self, origin: str, version: str, fetch: Callable[[], tuple[bytes, bytes]]) -> bool:
        """Serve the detector whose ``model.safetensors`` and ``model.json`` bytes ``fetch`` returns (an
        announcement's, already checked against its digests); False (the previous one kept) when it fails."""
        def build() -> Detector:
            weights, model_json = fetch()
            model, description = detector_from_bytes(weights, model_json, origin)
            return Detector(model, description, origin, version=version)
        return self._swap(origin, build)

    def _swap(self, origin: str, build: Callable[[], Detector]) -> bool:
        with self._lock:
            try:
                candidate = build()
                candidate.warm_up(*_WARM_SIZE)
            except Exception as e:  # every failure of a candidate is reported; the served detector stays
                self.last_event = LoadEvent(origin, False, None, f"{type(e).__name__}: {e}", time.time_ns())
                log.error("detector from %s refused, still serving %s: %s", origin, self.version or "none",
                          self.last_event.error)
                return False
            self._current = candidate
            self.last_event = LoadEvent(origin, True, _version(candidate), None, time.time_ns())
            log.info("serving detector %s (%s input, %d px) from %s", _version(candidate), candidate.config.input,
                     candidate.config.max_side_px, origin)
            return True
