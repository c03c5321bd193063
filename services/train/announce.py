"""After each checkpoint: announce it on fsnet/models/<name> and serve its bytes to queries."""

from __future__ import annotations

import logging
import threading
import time

import zenoh

from shared.messages.keys import model_weights_key, models_key
from shared.messages.model import ModelAnnouncement, encode_model_announcement
from shared.train.checkpoint import MODEL_JSON, MODEL_WEIGHTS, SavedCheckpoint
from shared.transport.qos import MODELS_QOS, declare_publisher

log = logging.getLogger(__name__)


class ModelAnnouncer:
    """Publishes a :class:`ModelAnnouncement` per checkpoint and answers ``<key>/weights`` queries.

    A reply carries the safetensors bytes as payload and ``model.json`` as attachment; the
    receiver checks size and SHA-256 against the announcement (shared/inference/reload.py).
    """

    def __init__(self, session: zenoh.Session, name: str, run_name: str, preset: str, representation: str,
                 categories: list[str]):
        self.name = name
        self.run_name = run_name
        self.preset = preset
        self.representation = representation
        self.categories = categories
        self._lock = threading.Lock()
        self._current: tuple[bytes, bytes] | None = None
        self._publisher = declare_publisher(session, models_key(name), MODELS_QOS,
                                            encoding=zenoh.Encoding.APPLICATION_JSON)
        self._weights_key = model_weights_key(name)
        self._queryable = session.declare_queryable(self._weights_key, self._on_query)

    def announce(self, saved: SavedCheckpoint) -> ModelAnnouncement:
        weights = (saved.path / MODEL_WEIGHTS).read_bytes()
        model_json = (saved.path / MODEL_JSON).read_bytes()
        with self._lock:
            self._current = (weights, model_json)
        message = ModelAnnouncement(name=self.name, version=f"{self.run_name}-step{saved.step:06d}", step=saved.step,
                                    preset=self.preset, representation=self.representation,
                                    categories=self.categories, sha256=saved.sha256, nbytes=len(weights),
                                    weights_key=self._weights_key, created_ns=time.time_ns())
        self._publisher.put(encode_model_announcement(message))
        log.info("announced %s on %s (%d bytes)", message.version, models_key(self.name), len(weights))
        return message

    def _on_query(self, query: zenoh.Query) -> None:
        with self._lock:
            current = self._current
        if current is None:
            query.reply_err(b"no checkpoint written yet")
            return
        weights, model_json = current
        query.reply(self._weights_key, weights, attachment=model_json)

    def close(self) -> None:
        self._queryable.undeclare()
        self._publisher.undeclare()
