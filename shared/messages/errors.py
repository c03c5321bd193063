"""The one error type every decoder raises."""

from __future__ import annotations


class MessageDecodeError(ValueError):
    """A payload that is not a valid message of the expected kind and schema version.

    Receivers catch it, log it and count it (see shared/transport/subscribers.py); it never
    escapes into a zenoh callback. ``reason`` is a short machine-friendly tag for counters.
    """

    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail
