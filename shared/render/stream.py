"""Streaming rendered frames over zenoh: ``fsnet/frames/<source_id>``, paced, announced, logged.

The stream publishes :func:`fsnet.shared.messages.encode_frame` payloads with :data:`FRAMES_QOS`
(reliable, blocking: a slow subscriber slows the renderer down instead of losing fragments)
and holds the liveliness token ``fsnet/alive/render/<source_id>`` while it runs.

With no matching subscriber it does not render into the void: it waits, logging
"no subscriber" every ``log_every_s``, and resumes as soon as one appears. Frame numbers
(``seq``) continue where they stopped, so a subscriber sees every frame published.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass

import zenoh

from fsnet.shared.messages import encode_frame
from fsnet.shared.messages.keys import alive_key, frames_key
from fsnet.shared.render.frames import FrameRenderer
from fsnet.shared.transport import FRAMES_QOS, declare_publisher, wait_for_subscriber

log = logging.getLogger(__name__)


@dataclass
class StreamReport:
    """What a stream did: frames published, seconds spent publishing and waiting for subscribers."""

    frames: int = 0
    publishing_s: float = 0.0
    waiting_s: float = 0.0

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.publishing_s if self.publishing_s > 0 else 0.0


def stream_frames(renderer: FrameRenderer, session: zenoh.Session, *, fps: float = 0.0,
                  frames: int | None = None, stop: threading.Event | None = None,
                  log_every_s: float = 5.0) -> StreamReport:
    """Render and publish frames until ``frames`` are out, ``stop`` is set, or forever.

    Args:
        renderer: the worker's frame renderer; its ``source_id`` names the key.
        session: an open zenoh session.
        fps: target frames per second; 0 means as fast as rendering allows.
        frames: how many frames to publish; None for no limit.
        stop: set it to end the stream after the current frame.
        log_every_s: interval of the progress and "no subscriber" log lines.
    """
    if fps < 0:
        raise ValueError(f"fps must be >= 0, got {fps}")
    stop = stop or threading.Event()
    key = frames_key(renderer.source_id)
    report = StreamReport()
    publisher = declare_publisher(session, key, FRAMES_QOS)
    token = session.liveliness().declare_token(alive_key("render", renderer.source_id))
    period = 1.0 / fps if fps > 0 else 0.0
    log.info("render %s: streaming on %s (%s, %s frames)", renderer.source_id, key,
             f"{fps:g} frames/s" if fps else "as fast as possible",
             frames if frames is not None else "unlimited")
    try:
        stream = renderer.stream()
        last_log, logged_frames = time.monotonic(), 0
        next_due = time.monotonic()
        while not stop.is_set() and (frames is None or report.frames < frames):
            if not publisher.matching_status.matching:
                report.waiting_s += wait_for_subscriber(publisher, key, stop, log_every_s)
                next_due = last_log = time.monotonic()
                logged_frames = report.frames
                continue
            start = time.monotonic()
            publisher.put(encode_frame(next(stream).frame))
            report.frames += 1
            now = time.monotonic()
            report.publishing_s += now - start
            if period:
                next_due += period
                if next_due > now:
                    stop.wait(next_due - now)
                else:
                    next_due = now  # running late: do not try to catch up with a burst
            if now - last_log >= log_every_s:
                log.info("render %s: %d frames, %.1f frames/s", renderer.source_id, report.frames,
                         (report.frames - logged_frames) / (now - last_log))
                last_log, logged_frames = now, report.frames
    finally:
        token.undeclare()
        publisher.undeclare()
    log.info("render %s: published %d frames at %.1f frames/s (rendering + publishing), "
             "%.1f s without subscriber", renderer.source_id, report.frames, report.frames_per_s,
             report.waiting_s)
    return report


__all__ = ["StreamReport", "stream_frames"]
