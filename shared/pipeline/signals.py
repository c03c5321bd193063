"""Graceful shutdown: SIGINT and SIGTERM set an event that long-running loops watch."""

from __future__ import annotations

import signal
import threading


def stop_event_on_signals() -> threading.Event:
    """An event set by the first SIGINT or SIGTERM (call from the main thread).

    A second signal restores the default handlers, so a stuck shutdown can still be interrupted.
    """
    stop = threading.Event()

    def handle(signum: int, _frame: object) -> None:
        if stop.is_set():
            signal.signal(signal.SIGINT, signal.default_int_handler)
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
        stop.set()

    signal.signal(signal.SIGINT, handle)
    signal.signal(signal.SIGTERM, handle)
    return stop
