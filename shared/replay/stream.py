"""Replaying a :class:`ReplaySequence` on ``fsnet/frames/<source_id>`` as a live camera streams.

Each frame goes out as a :func:`fsnet.shared.messages.encode_frame` payload with :data:`FRAMES_QOS`, the
render stream's key, QoS and message, so ``fsnet serve --subscribe`` and everything downstream (``fsnet
watch``, the trainer) cannot tell the two apart. Frame k of the replay (k counts on through ``loop``
passes) has ``seq`` k, so a skipped frame leaves a gap, and the stamp of its slot in the
:class:`~fsnet.shared.replay.pacing.Schedule`. The stream holds the liveliness token
``fsnet/alive/replay/<source_id>`` while it runs.

It waits for a first subscriber before frame 0 (``wait_for_subscriber``), since a replay started before its
consumer would lose its first frames for nothing; after that it runs on the clock whoever listens, as a
camera does. A frame is skipped and counted by reason when it is late (its slot passed before it was read)
or unreadable (a file of it missing or malformed: logged, at most once every 5 s, naming the file).
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from enum import Enum

import zenoh

from fsnet.shared.messages import Frame, encode_frame, make_frame
from fsnet.shared.messages.keys import alive_key, frames_key
from fsnet.shared.replay.pacing import Schedule
from fsnet.shared.replay.sequence import FrameReadError, ReplaySequence
from fsnet.shared.transport import FRAMES_QOS, declare_publisher, wait_for_subscriber

log = logging.getLogger(__name__)

_LOG_EVERY_S = 5.0


class ReplaySkip(Enum):
    """Why a frame of the replay was not sent; the value says it in words."""

    LATE = "late: its slot passed before it was read (reading and sending are slower than --fps)"
    UNREADABLE = "unreadable: a file of it is missing or malformed"


@dataclass
class ReplayReport:
    """What a replay did.

    Attributes:
        sent: frames published.
        skips: :class:`ReplaySkip` name -> frames skipped for it.
        examples: :class:`ReplaySkip` name -> the first message of that reason (unreadable: the file and
            the problem).
        waiting_s: seconds spent waiting for a first subscriber.
        first_sent_s, last_sent_s: when the first and the last frame went out (``time.monotonic()``).
        aborted: why the replay stopped before its end (every frame of a whole pass unreadable), else None.
    """

    sent: int = 0
    skips: dict[str, int] = field(default_factory=dict)
    examples: dict[str, str] = field(default_factory=dict)
    waiting_s: float = 0.0
    first_sent_s: float | None = None
    last_sent_s: float | None = None
    aborted: str | None = None

    @property
    def skipped(self) -> int:
        return sum(self.skips.values())

    @property
    def frames_per_s(self) -> float:
        """The achieved rate: frames sent per second between the first and the last (0 below two frames)."""
        if self.sent < 2 or self.first_sent_s is None or self.last_sent_s is None:
            return 0.0
        span = self.last_sent_s - self.first_sent_s
        return (self.sent - 1) / span if span > 0 else float("inf")

    def skip(self, reason: ReplaySkip, count: int = 1, example: str | None = None) -> None:
        self.skips[reason.name] = self.skips.get(reason.name, 0) + count
        if example is not None:
            self.examples.setdefault(reason.name, example)

    def record_sent(self, now_s: float) -> None:
        self.sent += 1
        self.first_sent_s = now_s if self.first_sent_s is None else self.first_sent_s
        self.last_sent_s = now_s


def camera_frame(frame: Frame, source_id: str, seq: int, stamp_ns: int) -> Frame:
    """``frame`` as sent by the camera ``source_id``: its sequence number and capture stamp replaced."""
    meta = frame.meta.model_copy(update={"source_id": source_id, "seq": seq, "stamp_ns": stamp_ns})
    return make_frame(meta, frame.rgb, frame.depth, frame.mask)


def replay_frames(sequence: ReplaySequence, session: zenoh.Session, *, source_id: str, fps: float,
                  loop: bool = False, max_frames: int | None = None, wait_for_first_subscriber: bool = True,
                  stop: threading.Event | None = None) -> ReplayReport:
    """Publish ``sequence`` on ``fsnet/frames/<source_id>`` at ``fps`` until it ends or ``stop`` is set.

    Args:
        sequence: the frames to replay.
        session: an open zenoh session.
        source_id: the camera's id, the last chunk of the key (``fsnet serve`` answers on
            ``fsnet/poses/<source_id>``).
        fps: frames per second; 0: as fast as reading and sending allow, none skipped as late.
        loop: start again from the first frame after the last, until ``max_frames`` or ``stop``.
        max_frames: replay only the first N frames of the sequence (of the sequence repeated, with ``loop``),
            sent or skipped.
        wait_for_first_subscriber: before frame 0, wait until something subscribes to the key.
        stop: set it to end the replay after the current frame.
    """
    stop = stop or threading.Event()
    key = frames_key(source_id)
    total = max_frames if loop else min(max_frames or len(sequence), len(sequence))
    report = ReplayReport()
    publisher = declare_publisher(session, key, FRAMES_QOS)
    token = session.liveliness().declare_token(alive_key("replay", source_id))
    log.info("replay %s: %d frames of %s on %s (%s%s)", source_id, len(sequence), sequence.folder, key,
             f"{fps:g} frames/s" if fps else "as fast as possible", ", looped" if loop else "")
    try:
        if wait_for_first_subscriber:
            report.waiting_s = wait_for_subscriber(publisher, key, stop, _LOG_EVERY_S)
        _publish(sequence, publisher, Schedule.starting_now(fps), source_id, total, stop, report)
    finally:
        token.undeclare()
        publisher.undeclare()
    log.info("replay %s: %s", source_id, summary(report))
    return report


def _publish(sequence: ReplaySequence, publisher: zenoh.Publisher, schedule: Schedule, source_id: str,
             total: int | None, stop: threading.Event, report: ReplayReport) -> None:
    k, unreadable_in_a_row = 0, 0
    last_log, last_warning = time.monotonic(), -_LOG_EVERY_S
    while not stop.is_set() and (total is None or k < total):
        on_time = schedule.first_on_time(k, time.monotonic())
        if total is not None:
            on_time = min(on_time, total)
        if on_time > k:
            report.skip(ReplaySkip.LATE, on_time - k)
            k = on_time
            continue
        try:
            frame = sequence[k % len(sequence)]
        except FrameReadError as e:
            report.skip(ReplaySkip.UNREADABLE, example=str(e))
            unreadable_in_a_row += 1
            now = time.monotonic()
            if now - last_warning >= _LOG_EVERY_S:
                log.warning("replay %s: frame %d skipped (%d unreadable so far): %s", source_id, k,
                            report.skips[ReplaySkip.UNREADABLE.name], e)
                last_warning = now
            if unreadable_in_a_row >= len(sequence):
                report.aborted = f"no frame of {sequence.folder} could be read in a whole pass, e.g. {e}"
                return
            k += 1
            continue
        unreadable_in_a_row = 0
        payload = encode_frame(camera_frame(frame, source_id, k, schedule.stamp_ns(k)))
        wait_s = schedule.due_s(k) - time.monotonic()
        if wait_s > 0 and stop.wait(wait_s):
            return
        publisher.put(payload)
        now = time.monotonic()
        report.record_sent(now)
        k += 1
        if now - last_log >= _LOG_EVERY_S:
            log.info("replay %s: %s", source_id, summary(report))
            last_log = now


def summary(report: ReplayReport) -> str:
    """The report in one line: frames sent, the achieved rate, skips by reason."""
    skips = "; ".join(f"{count} {ReplaySkip[reason].value}" for reason, count in sorted(report.skips.items()))
    return (f"{report.sent} frames sent at {report.frames_per_s:.1f} frames/s, {report.skipped} skipped"
            + (f" ({skips})" if skips else ""))


__all__ = ["ReplayReport", "ReplaySkip", "camera_frame", "replay_frames", "summary"]
