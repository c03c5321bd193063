"""Zenoh transport: sessions from settings, per-stream QoS, decoding subscribers, waiting for a subscriber, a free
loopback port."""

from fsnet.shared.transport.matching import wait_for_subscriber
from fsnet.shared.transport.ports import free_tcp_port
from fsnet.shared.transport.qos import FRAMES_QOS, MODELS_QOS, POSES_QOS, StreamQoS, declare_publisher
from fsnet.shared.transport.session import open_session, zenoh_config
from fsnet.shared.transport.settings import ZenohSettings, check_endpoint
from fsnet.shared.transport.subscribers import DecodingSubscriber, ReceiveStats

__all__ = [
    "FRAMES_QOS", "MODELS_QOS", "POSES_QOS", "DecodingSubscriber", "ReceiveStats", "StreamQoS",
    "ZenohSettings", "check_endpoint", "declare_publisher", "free_tcp_port", "open_session", "wait_for_subscriber",
    "zenoh_config",
]
