"""``fsnet bench transport``: frame messages vs raw zenoh bytes of the same size, over loopback.

One process publishes, a second (spawned, so it owns its zenoh runtime) subscribes. Each
mode runs two phases on the same publisher: a flood of ``frames`` messages as fast as the
transport takes them (throughput), then ``latency_frames`` messages paced at ``rate_hz``
(latency without queueing). The frame path includes encoding every frame, decoding every
frame through :class:`DecodingSubscriber`, and the stamp is taken before encoding, so the
latency is end to end.
"""

from __future__ import annotations

import multiprocessing as mp
import struct
import time
from dataclasses import dataclass

import numpy as np

from fsnet.shared.messages import REAL275_INTRINSICS, Frame, FrameMeta, ObjectAnnotation, decode_frame, encode_frame
from fsnet.shared.messages.frame import make_frame
from fsnet.shared.transport import (
    FRAMES_QOS,
    DecodingSubscriber,
    ZenohSettings,
    declare_publisher,
    free_tcp_port,
    open_session,
)
from fsnet.tools.bench.report import percentile_ms

_STAMP = struct.Struct("<qq")  # raw mode: (seq, send time ns) at the start of the payload


def synthetic_frame(seed: int = 0, n_objects: int = 5) -> Frame:
    """A 640x480 frame with noise-like content and ``n_objects`` annotations (float32 depth)."""
    rng = np.random.default_rng(seed)
    intr = REAL275_INTRINSICS
    objects = [
        ObjectAnnotation(instance_id=i + 1, category="mug", mesh_id=f"procedural/mug/{i:06d}",
                         rotation=np.eye(3).tolist(), translation_m=[0.1 * i, 0.0, 0.8],
                         size_m=[0.146, 0.083, 0.114], bbox_xyxy=[10.0 * i, 20.0, 10.0 * i + 60, 90.0],
                         visible_fraction=0.9, visible_pixels=3000, handle_visible=True)
        for i in range(n_objects)
    ]
    meta = FrameMeta(source_id="bench", seq=0, stamp_ns=0, intrinsics=intr, objects=objects)
    rgb = rng.integers(0, 256, (intr.height, intr.width, 3), dtype=np.uint8)
    depth = rng.uniform(0.4, 1.2, (intr.height, intr.width)).astype(np.float32)
    mask = rng.integers(0, n_objects + 1, (intr.height, intr.width), dtype=np.uint8)
    return make_frame(meta, rgb, depth, mask)


@dataclass
class ModeResult:
    frames_per_s: float
    mb_per_s: float
    p50_ms: float
    p99_ms: float
    received: int
    sent: int


def _receiver(mode: str, endpoint: str, key: str, total: int, flood: int, ready: mp.Queue, out: mp.Queue) -> None:
    settings = ZenohSettings(zenoh_connect=[endpoint])
    arrivals: list[float] = []
    latencies: list[float] = []
    sizes: list[int] = []

    def on_frame(frame: Frame, _sample: object) -> None:
        now = time.time_ns()
        arrivals.append(time.perf_counter())
        if frame.meta.seq >= flood:
            latencies.append((now - frame.meta.stamp_ns) * 1e-9)

    def on_raw(sample: object) -> None:
        data = sample.payload.to_bytes()
        now = time.time_ns()
        arrivals.append(time.perf_counter())
        sizes.append(len(data))
        seq, sent_ns = _STAMP.unpack_from(data, 0)
        if seq >= flood:
            latencies.append((now - sent_ns) * 1e-9)

    with open_session(settings) as session:
        if mode == "frames":
            sub = DecodingSubscriber(session, key, decode_frame, on_frame)
        else:
            sub = session.declare_subscriber(key, on_raw)
        ready.put(True)
        deadline = time.monotonic() + 120
        while len(arrivals) < total and time.monotonic() < deadline:
            time.sleep(0.01)
        n = min(len(arrivals), flood)
        fps = (n - 1) / (arrivals[n - 1] - arrivals[0]) if n > 1 else 0.0
        out.put({"fps": fps, "received": len(arrivals), "latencies": latencies})
        sub.undeclare() if mode == "raw" else sub.close()


def _run_mode(mode: str, session: object, endpoint: str, frame: Frame, frames: int,
              latency_frames: int, rate_hz: float) -> ModeResult:
    ctx = mp.get_context("spawn")
    ready, out = ctx.Queue(), ctx.Queue()
    key = f"fsnet/bench/{mode}"
    total = frames + latency_frames
    proc = ctx.Process(target=_receiver, args=(mode, endpoint, key, total, frames, ready, out), daemon=True)
    proc.start()
    try:
        ready.get(timeout=60)
        publisher = declare_publisher(session, key, FRAMES_QOS)
        deadline = time.monotonic() + 10
        while not publisher.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.01)
        nbytes = len(encode_frame(frame))
        raw = bytearray(nbytes)
        for seq in range(total):
            if seq >= frames:
                time.sleep(1.0 / rate_hz)
            if mode == "frames":
                meta = frame.meta.model_copy(update={"seq": seq, "stamp_ns": time.time_ns()})
                publisher.put(encode_frame(Frame(meta, frame.rgb, frame.depth, frame.mask)))
            else:
                _STAMP.pack_into(raw, 0, seq, time.time_ns())
                publisher.put(bytes(raw))
        result = out.get(timeout=180)
        publisher.undeclare()
    finally:
        proc.join(timeout=10)
        if proc.is_alive():
            proc.kill()
    fps = result["fps"]
    return ModeResult(frames_per_s=fps, mb_per_s=fps * nbytes / 1e6, p50_ms=percentile_ms(result["latencies"], 50),
                      p99_ms=percentile_ms(result["latencies"], 99), received=result["received"], sent=total)


def run_transport_bench(frames: int = 2000, latency_frames: int = 300, rate_hz: float = 200.0) -> dict[str, float]:
    """Run both modes against one publisher session; returns the flat figures of ``--json``."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    frame = synthetic_frame()
    with open_session(ZenohSettings(zenoh_listen=[endpoint])) as session:
        framed = _run_mode("frames", session, endpoint, frame, frames, latency_frames, rate_hz)
        raw = _run_mode("raw", session, endpoint, frame, frames, latency_frames, rate_hz)
    payload = len(encode_frame(frame))
    return {
        "frames_per_s": framed.frames_per_s, "raw_frames_per_s": raw.frames_per_s,
        "ratio": framed.frames_per_s / raw.frames_per_s if raw.frames_per_s else 0.0,
        "p50_ms": framed.p50_ms, "p99_ms": framed.p99_ms, "raw_p50_ms": raw.p50_ms, "raw_p99_ms": raw.p99_ms,
        "mb_per_s": framed.mb_per_s, "raw_mb_per_s": raw.mb_per_s, "payload_bytes": payload,
        "frames_sent": framed.sent, "frames_received": framed.received,
        "raw_sent": raw.sent, "raw_received": raw.received,
    }


__all__ = ["ModeResult", "run_transport_bench", "synthetic_frame"]
