"""After each checkpoint: announce it, signed, on fsnet/models/<name> and serve its bytes to queries."""

from __future__ import annotations

import hashlib
import logging
import threading
import time
from typing import Literal

import zenoh

from fsnet.shared.messages.keys import model_weights_key, models_key
from fsnet.shared.messages.model import ModelAnnouncement, encode_model_announcement
from fsnet.shared.security import SigningKey, sign_announcement
from fsnet.shared.train.checkpoint import MODEL_JSON, MODEL_WEIGHTS, SavedCheckpoint
from fsnet.shared.transport.qos import MODELS_QOS, declare_publisher

log = logging.getLogger(__name__)


class ModelAnnouncer:
    """Publishes a :class:`ModelAnnouncement` per checkpoint and answers ``<key>/weights`` queries.

    A reply carries the safetensors bytes as payload and ``model.json`` as attachment; the
    receiver checks the signature, then size and both SHA-256 digests (shared/inference/reload.py).
    :meth:`close` keeps answering queries until ``grace_s`` after the last announcement, so servers
    that are still busy (loading the previous model, say) fetch the final checkpoint too.
    """

    def __init__(self, session: zenoh.Session, name: str, run_name: str, preset: str, representation: str,
                 categories: list[str], signing_key: SigningKey | None, grace_s: float = 10.0,
                 kind: Literal["pose", "detector"] = "pose"):
        self.name = name
        self.kind = kind
        self.run_name = run_name
        self.preset = preset
        self.representation = representation
        self.categories = categories
        self._signing_key = signing_key
        self._grace_s = grace_s
        self._lock = threading.Lock()
        self._current: tuple[bytes, bytes] | None = None
        self._announced_at: float | None = None
        self._publisher = declare_publisher(session, models_key(name), MODELS_QOS,
                                            encoding=zenoh.Encoding.APPLICATION_JSON)
        self._weights_key = model_weights_key(name)
        self._queryable = session.declare_queryable(self._weights_key, self._on_query)
        if signing_key is None:
            log.warning("no FSNET_MODEL_SIGNING_KEY: model announcements go out unsigned, and servers refuse them "
                        "unless started with --allow-unsigned-models")

    def announce(self, saved: SavedCheckpoint) -> ModelAnnouncement:
        weights = (saved.path / MODEL_WEIGHTS).read_bytes()
        model_json = (saved.path / MODEL_JSON).read_bytes()
        with self._lock:
            self._current = (weights, model_json)
        message = ModelAnnouncement(name=self.name, kind=self.kind, version=f"{self.run_name}-step{saved.step:06d}",
                                    step=saved.step, preset=self.preset, representation=self.representation,
                                    categories=self.categories, sha256=saved.sha256, nbytes=len(weights),
                                    config_sha256=hashlib.sha256(model_json).hexdigest(),
                                    weights_key=self._weights_key, created_ns=time.time_ns())
        if self._signing_key is not None:
            message = sign_announcement(message, self._signing_key)
        self._publisher.put(encode_model_announcement(message))
        self._announced_at = time.monotonic()
        log.info("announced %s on %s (%d bytes, %s)", message.version, models_key(self.name), len(weights),
                 "signed" if message.signature else "unsigned")
        return message

    def _on_query(self, query: zenoh.Query) -> None:
        with self._lock:
            current = self._current
        if current is None:
            query.reply_err(b"no checkpoint written yet")
        else:
            weights, model_json = current
            query.reply(self._weights_key, weights, attachment=model_json)
        query.drop()  # the final reply: the querier need not wait out its timeout

    def close(self) -> None:
        if self._announced_at is not None:
            left = self._announced_at + self._grace_s - time.monotonic()
            if left > 0:
                log.info("serving the last checkpoint's weights for %.0f s more (FSNET_ANNOUNCE_GRACE_S)", left)
                time.sleep(left)
        self._queryable.undeclare()
        self._publisher.undeclare()
