"""Quality of service per stream, chosen once here (the reasons are in docs/messages.md)."""

from __future__ import annotations

from dataclasses import dataclass

import zenoh


@dataclass(frozen=True)
class StreamQoS:
    reliability: zenoh.Reliability
    congestion_control: zenoh.CongestionControl
    priority: zenoh.Priority
    express: bool


#: Frames are megabytes split into fragments: under DROP one lost fragment silently loses the
#: frame, so they block (back-pressure to the renderer). Receivers never block the RX thread.
FRAMES_QOS = StreamQoS(zenoh.Reliability.RELIABLE, zenoh.CongestionControl.BLOCK, zenoh.Priority.DATA, False)

#: Poses are small and only the latest matters: never stall the estimator for a slow subscriber.
POSES_QOS = StreamQoS(zenoh.Reliability.RELIABLE, zenoh.CongestionControl.DROP,
                      zenoh.Priority.INTERACTIVE_HIGH, True)

#: Model announcements are rare and must arrive: block, and skip batching.
MODELS_QOS = StreamQoS(zenoh.Reliability.RELIABLE, zenoh.CongestionControl.BLOCK, zenoh.Priority.DATA_HIGH, True)


def declare_publisher(session: zenoh.Session, key: str, qos: StreamQoS,
                      encoding: zenoh.Encoding = zenoh.Encoding.ZENOH_BYTES) -> zenoh.Publisher:
    """A publisher on ``key`` with the stream's QoS."""
    return session.declare_publisher(key, encoding=encoding, congestion_control=qos.congestion_control,
                                     priority=qos.priority, express=qos.express, reliability=qos.reliability)
