"""Waiting for a publisher's first subscriber, so that a stream does not send into the void."""

from __future__ import annotations

import logging
import threading
import time

import zenoh

log = logging.getLogger(__name__)


def wait_for_subscriber(publisher: zenoh.Publisher, key: str, stop: threading.Event, log_every_s: float) -> float:
    """Block until ``publisher`` matches a subscriber or ``stop`` is set, logging "no subscriber" every
    ``log_every_s``; returns the seconds waited."""
    start = time.monotonic()
    last_log = start - log_every_s
    while not stop.is_set() and not publisher.matching_status.matching:
        now = time.monotonic()
        if now - last_log >= log_every_s:
            log.info("no subscriber on %s yet: waiting (%.0f s so far)", key, now - start)
            last_log = now
        stop.wait(0.05)
    return time.monotonic() - start


__all__ = ["wait_for_subscriber"]
