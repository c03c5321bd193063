"""Zenoh key expressions of every stream, built in one place.

=============================  ===========================  ==================================
key expression                 payload                      producer -> consumers
=============================  ===========================  ==================================
fsnet/frames/<source_id>       Frame (binary envelope)      render, replay -> train, infer
fsnet/poses/<camera_id>        PoseEstimate (JSON)          infer -> subscribers, fsnet watch
fsnet/models/<name>            ModelAnnouncement (JSON)     train -> infer (hot reload)
fsnet/models/<name>/weights    query -> checkpoint bytes    infer -> train (queryable)
fsnet/estimate                 query EstimateRequest JSON   clients -> infer (queryable)
                               -> reply PoseEstimate JSON
fsnet/alive/<role>/<id>        liveliness token             every service -> observers
fsnet/detections/<camera_id>   Detection3DArray (ROS 2 CDR) infer -> ROS 2 (zenoh-bridge-ros2dds)
=============================  ===========================  ==================================

The ROS 2 keys (``fsnet/detections/<camera_id>`` and a camera's topics) are the bridge's mapping of ROS
topic names, built in ``fsnet.shared.ros.names`` (docs/ros.md).
"""

from __future__ import annotations

import re

#: One key-expression chunk: no ``/``, no wildcard, no space.
KEY_CHUNK_PATTERN = r"^[A-Za-z0-9_.\-]+$"
_CHUNK = re.compile(KEY_CHUNK_PATTERN)

FRAMES_ALL = "fsnet/frames/**"
POSES_ALL = "fsnet/poses/**"
MODELS_ALL = "fsnet/models/*"
ESTIMATE = "fsnet/estimate"
ALIVE_ALL = "fsnet/alive/**"


def check_key_chunk(value: str, what: str) -> str:
    """A single key-expression chunk: letters, digits, ``_ . -``; no ``/``, wildcards or spaces."""
    if not _CHUNK.match(value):
        raise ValueError(f"{what} {value!r} is not a valid key chunk (use letters, digits, '_', '.', '-')")
    return value


def frames_key(source_id: str) -> str:
    return f"fsnet/frames/{check_key_chunk(source_id, 'source_id')}"


def poses_key(camera_id: str) -> str:
    return f"fsnet/poses/{check_key_chunk(camera_id, 'camera_id')}"


def models_key(name: str) -> str:
    return f"fsnet/models/{check_key_chunk(name, 'model name')}"


def model_weights_key(name: str) -> str:
    return f"{models_key(name)}/weights"


def alive_key(role: str, instance_id: str) -> str:
    return f"fsnet/alive/{check_key_chunk(role, 'role')}/{check_key_chunk(instance_id, 'instance id')}"
