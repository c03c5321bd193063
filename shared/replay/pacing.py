"""Pacing a replay as a camera runs: frame k of the sequence is due at ``start_s + k / fps``.

The due time of every frame is computed from the start, on the monotonic clock, never by sleeping
``1 / fps`` after the previous frame, so the rate does not drift however long each frame takes to read,
encode and send. Frame k owns the slot ``[due_s(k), due_s(k + 1))``; a frame whose slot has passed before
it is read is skipped ("late"), as a camera's frame is lost when nobody takes it in time. The frames
that are sent keep the recording's timeline (frame k, stamped ``start_ns + k / fps``), and a machine
slower than ``fps`` sends fewer frames, not later ones. ``fps`` 0 is "as fast as possible": every frame
is due at once and none is late.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

_NS = 1_000_000_000


@dataclass(frozen=True)
class Schedule:
    """When each frame of a replay is due.

    Attributes:
        fps: frames per second; 0: unpaced.
        start_s: when frame 0 is due, ``time.monotonic()`` seconds.
        start_ns: the wall-clock time of ``start_s``, nanoseconds since the Unix epoch (the stamp of frame 0).
    """

    fps: float
    start_s: float
    start_ns: int

    def __post_init__(self) -> None:
        if not (self.fps >= 0 and math.isfinite(self.fps)):
            raise ValueError(f"fps must be a finite number >= 0, got {self.fps}")

    @classmethod
    def starting_now(cls, fps: float) -> Schedule:
        return cls(fps, time.monotonic(), time.time_ns())

    def due_s(self, k: int) -> float:
        """When frame ``k`` is due (monotonic seconds)."""
        return self.start_s + k / self.fps if self.fps > 0 else self.start_s

    def is_late(self, k: int, now_s: float) -> bool:
        """Whether the slot of frame ``k`` has passed at ``now_s``."""
        return self.fps > 0 and now_s >= self.due_s(k + 1)

    def first_on_time(self, k: int, now_s: float) -> int:
        """The first frame from ``k`` on whose slot has not passed at ``now_s``: frames ``k`` up to it are late."""
        if not self.is_late(k, now_s):
            return k
        j = max(k, math.floor((now_s - self.start_s) * self.fps))
        while self.is_late(j, now_s):  # floor() of a rounded product can be one off either way
            j += 1
        while j > k and not self.is_late(j - 1, now_s):
            j -= 1
        return j

    def stamp_ns(self, k: int) -> int:
        """The capture stamp of frame ``k``: its due time on the wall clock (``start_ns + k / fps``, rounded to
        the nanosecond, so stamps never drift either); unpaced, the time of the call."""
        return self.start_ns + round(k * _NS / self.fps) if self.fps > 0 else time.time_ns()


__all__ = ["Schedule"]
