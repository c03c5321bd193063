"""Replaying a recorded BOP sequence as a live camera: paced, stamped frames on ``fsnet/frames/<source_id>``.

The sequence (shared/replay/sequence.py), its pacing (pacing.py) and the stream (stream.py); docs/replay.md.
"""

from fsnet.shared.replay.pacing import Schedule
from fsnet.shared.replay.sequence import FrameReadError, ReplaySequence
from fsnet.shared.replay.stream import ReplayReport, ReplaySkip, camera_frame, replay_frames, summary

__all__ = ["FrameReadError", "ReplayReport", "ReplaySequence", "ReplaySkip", "Schedule", "camera_frame",
           "replay_frames", "summary"]
