"""uvicorn's h11 protocol with deadlines for the request head and body.

uvicorn arms no timer on a connection until a first response completes, and its keep-alive timer
stops at the first byte of the next request; a client that sends nothing, half a head or a body
one byte at a time holds its connection (and a ``limit_concurrency`` slot) for ever.
:class:`TimedH11Protocol` gives every connection two deadlines:

- the head: from the connection's opening, or the end of its previous response, the complete
  request head must arrive within ``header_timeout_s``, else the connection is closed (there is
  no request to answer);
- the body: from the end of the head, the whole body must arrive within ``body_timeout_s``, else
  the client gets a 408 problem (or, if a response has started, a closed connection) and the
  app's read ends as a disconnect.

While the app works on a complete request no deadline runs: the per-request deadline of the
inference pipeline bounds that.
"""

from __future__ import annotations

import asyncio
import json
import logging
from typing import Any

from uvicorn.protocols.http.h11_impl import H11Protocol, RequestResponseCycle

from fsnet.shared.inference.errors import PROBLEM_JSON, InferenceError

log = logging.getLogger(__name__)


class RequestTimeout(InferenceError):
    status, slug, title = 408, "request-timeout", "Request body too slow"


def _cancel(timer: asyncio.TimerHandle | None) -> None:
    if timer is not None:
        timer.cancel()


class TimedH11Protocol(H11Protocol):
    """Pass to ``uvicorn.Config(http=...)`` through ``functools.partial`` with both timeouts."""

    def __init__(self, *args: Any, header_timeout_s: float, body_timeout_s: float, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.header_timeout_s, self.body_timeout_s = header_timeout_s, body_timeout_s
        self._head_timer: asyncio.TimerHandle | None = None
        self._body_timer: asyncio.TimerHandle | None = None
        self._timed_cycle: RequestResponseCycle | None = None  # the request whose head has arrived

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._await_head()

    def connection_lost(self, exc: Exception | None) -> None:
        _cancel(self._head_timer)
        _cancel(self._body_timer)
        super().connection_lost(exc)

    def handle_events(self) -> None:
        super().handle_events()
        cycle = self.cycle
        if cycle is None:  # no complete head yet
            return
        if cycle is not self._timed_cycle:  # a new request head arrived
            self._timed_cycle = cycle
            _cancel(self._head_timer)
            if cycle.more_body:
                self._body_timer = self.loop.call_later(self.body_timeout_s, self._body_timed_out)
        if not cycle.more_body:
            _cancel(self._body_timer)

    def on_response_complete(self) -> None:
        _cancel(self._body_timer)  # a body the app did not read must now end before the next head's deadline
        self._await_head()
        super().on_response_complete()  # may go on to a pipelined request, which cancels the head deadline

    def _await_head(self) -> None:
        _cancel(self._head_timer)
        self._head_timer = self.loop.call_later(self.header_timeout_s, self._head_timed_out)

    def _head_timed_out(self) -> None:
        if not self.transport.is_closing():
            log.debug("closed the connection of %s: no complete request head within %g s",
                      self.client, self.header_timeout_s)
            self.transport.close()

    def _body_timed_out(self) -> None:
        cycle = self.cycle
        log.info("%s %s from %s: the body did not arrive within %g s (408)", cycle.scope["method"],
                 cycle.scope["path"], self.client, self.body_timeout_s)
        if cycle.response_started:
            self.transport.close()
            return
        problem = RequestTimeout(f"the request body did not arrive within {self.body_timeout_s:g} s "
                                 "(FSNET_HTTP_BODY_TIMEOUT_S)").problem_json(cycle.scope["path"])
        # Through the cycle's own send: it keeps h11's state right, closes the connection after the
        # response (connection: close) and ends the app's pending read with a disconnect.
        self.loop.create_task(_send_problem(cycle, 408, json.dumps(problem).encode()))


async def _send_problem(cycle: RequestResponseCycle, status: int, body: bytes) -> None:
    await cycle.send({"type": "http.response.start", "status": status,
                      "headers": [(b"content-type", PROBLEM_JSON.encode()), (b"connection", b"close"),
                                  (b"content-length", str(len(body)).encode())]})
    await cycle.send({"type": "http.response.body", "body": body, "more_body": False})
    cycle.disconnected = True  # whatever the app still sends goes nowhere
