"""The zenoh queryable ``fsnet/estimate``: the same request and reply as ``POST /estimate``.

The query payload is an :class:`EstimateRequest` as JSON; the reply is the :class:`PoseEstimate`
JSON (the bytes an HTTP client would get), or ``reply_err`` with the RFC 9457 problem as JSON.
The same limits apply as over HTTP: at most ``max_objects`` detections and ``max_image_pixels``
pixels per image, checked before any image is decoded. The zenoh callback only hands the query to
a small thread pool (callbacks must not block), which answers after the estimate; at most
``max_pending`` queries wait, beyond that they get a 503 problem at once.

Where ``FSNET_API_KEY`` is set, a query must carry ``Bearer <key>`` as its attachment (the same check
as HTTP's ``Authorization`` header), else it gets a 401 problem before its payload is read. Every
query is finalised (dropped) as soon as it is answered, so a querier never waits out its timeout
for a final reply that is not coming.
"""

from __future__ import annotations

import json
import logging
import threading
from concurrent.futures import ThreadPoolExecutor

import zenoh
from pydantic import SecretStr

from fsnet.shared.inference.errors import BadInput, InferenceError, Overloaded, Unauthorized
from fsnet.shared.inference.estimator import Estimator
from fsnet.shared.inference.inputs import decode_request, parse_estimate_request
from fsnet.shared.inference.metrics import InferenceMetrics
from fsnet.shared.messages.keys import ESTIMATE
from fsnet.shared.security.api_key import api_key_matches, bearer_token

log = logging.getLogger(__name__)


class EstimateQueryable:
    def __init__(self, session: zenoh.Session, estimator: Estimator, metrics: InferenceMetrics,
                 api_key: SecretStr | None = None, max_objects: int | None = None,
                 max_image_pixels: int | None = None, workers: int = 2, max_pending: int = 16):
        self._estimator = estimator
        self._max_objects = max_objects
        self._max_image_pixels = max_image_pixels
        self._metrics = metrics
        self._api_key = api_key
        self._pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="fsnet-estimate-query")
        self._slots = threading.BoundedSemaphore(max_pending)
        self._queryable = session.declare_queryable(ESTIMATE, self._on_query)

    def _on_query(self, query: zenoh.Query) -> None:
        attachment = query.attachment.to_bytes() if query.attachment is not None else None
        if not api_key_matches(self._api_key, bearer_token(attachment)):
            self._metrics.queries.labels(result="unauthorized").inc()
            _reply_problem(query, Unauthorized("fsnet/estimate needs the attachment 'Bearer <FSNET_API_KEY>'"))
            return
        if not self._slots.acquire(blocking=False):
            self._metrics.queries.labels(result="busy").inc()
            _reply_problem(query, Overloaded("too many fsnet/estimate queries in flight"))
            return
        self._pool.submit(self._answer, query)

    def _answer(self, query: zenoh.Query) -> None:
        result = "error"
        try:
            if query.payload is None:
                raise BadInput("the query has no payload; send an EstimateRequest as JSON")
            request = parse_estimate_request(query.payload.to_bytes(), self._max_objects)
            _, payload = self._estimator.estimate(decode_request(request, self._max_image_pixels))
            query.reply(ESTIMATE, payload, encoding=zenoh.Encoding.APPLICATION_JSON)
            query.drop()
            result = "ok"
        except InferenceError as e:
            _reply_problem(query, e)
        except Exception as e:  # a bug must still answer the querier, not leave it waiting for its timeout
            log.exception("fsnet/estimate query failed")
            _reply_problem(query, InferenceError(f"{type(e).__name__}: {e}"))
        finally:
            self._metrics.queries.labels(result=result).inc()
            self._slots.release()

    def close(self) -> None:
        self._queryable.undeclare()
        self._pool.shutdown(wait=True, cancel_futures=True)


def _reply_problem(query: zenoh.Query, error: InferenceError) -> None:
    query.reply_err(json.dumps(error.problem_json(ESTIMATE)), encoding=zenoh.Encoding.APPLICATION_JSON)
    query.drop()
