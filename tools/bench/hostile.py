"""``fsnet bench hostile``: does hostile traffic cost honest clients anything? One real server, in turn:

0. Refusal: how long a 2000-detection request takes to be refused, end to end (the target: under 10 ms).
1. Poisoning: ``clients`` honest clients send 1-object requests for ``seconds`` while one client sends
   poisoning requests at ``poison_rps`` (a focal length of 1e-40, 2000 detections, a PNG that declares
   8192 x 8192 pixels, box coordinates beyond a double, an unknown category, bytes that are not JSON, a
   multipart body with two meta parts). Reports honest failures (the target: 0) and whether every
   poisoning request got a 4xx or a 200 whose every object carries an error (the target: all).
2. Half-open connections: the p50 of sequential honest requests without, then with ``half_open``
   connections that sent half a request header and stopped (the target: at most 2x), and how many of
   them the server closed within its header timeout plus a second.
"""

from __future__ import annotations

import base64
import io
import json
import socket
import threading
import time
from collections import Counter
from collections.abc import Callable
from urllib.parse import urlsplit

import httpx
import numpy as np
from PIL import Image

from fsnet.tools.bench.report import percentile_ms
from fsnet.tools.bench.serve import estimate_body, serving

Poison = Callable[[httpx.Client], httpx.Response]


def _json_poison(body: dict) -> Poison:
    content = json.dumps(body).encode()
    return lambda client: client.post("/estimate", content=content, headers={"content-type": "application/json"})


def _bomb_png(side: int) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.zeros((side, side), np.uint16)).save(buf, format="PNG")
    return buf.getvalue()


def poisons() -> dict[str, Poison]:
    """Every kind of poisoning request the bench sends, by name."""
    honest = json.loads(estimate_body(1))
    intrinsics = honest["intrinsics"]
    side = 8192
    bomb = {**honest, "intrinsics": {**intrinsics, "width": side, "height": side, "cx": side / 2, "cy": side / 2},
            "depth": {"png_base64": base64.b64encode(_bomb_png(side)).decode(), "scale_m": 0.001}}
    meta = {k: v for k, v in honest.items() if k not in ("depth", "rgb")}
    depth_png = base64.b64decode(honest["depth"]["png_base64"])
    infinite_box = json.dumps({**honest, "detections": [{**honest["detections"][0], "bbox_xyxy": [0, 0, 10, 0]}]})
    infinite_box = infinite_box.replace("[0, 0, 10, 0]", "[0, 0, 1e999, 1e999]")
    return {
        "tiny_focal": _json_poison({**honest, "intrinsics": {**intrinsics, "fx": 1e-40}}),
        "2000_detections": _json_poison({**honest, "detections": honest["detections"] * 2000}),
        "pixel_bomb": _json_poison(bomb),
        "infinite_box": lambda client: client.post("/estimate", content=infinite_box.encode(),
                                                   headers={"content-type": "application/json"}),
        "unknown_category": _json_poison({**honest, "detections": [{**honest["detections"][0],
                                                                    "category": "teapot"}]}),
        "not_json": lambda client: client.post("/estimate", content=b"{\"camera_id\": ",
                                               headers={"content-type": "application/json"}),
        "two_meta_parts": lambda client: client.post("/estimate", files=[
            ("meta", (None, json.dumps(meta), "application/json")),
            ("meta", (None, json.dumps(meta), "application/json")),
            ("depth", ("depth.png", depth_png, "image/png"))]),
    }


def refused_or_flagged(response: httpx.Response) -> bool:
    """A 4xx, or a 200 in which every object carries an error: what a poisoning request must get."""
    if 400 <= response.status_code < 500:
        return True
    return response.status_code == 200 and all(o["error"] for o in response.json()["objects"])


def _poisoning(url: str, kinds: dict[str, Poison], seconds: float, clients: int,
               poison_rps: float) -> dict[str, float | int]:
    body = estimate_body(1)
    stop = threading.Event()
    lock = threading.Lock()
    latencies: list[float] = []
    failures: Counter[str] = Counter()
    poison_outcomes: Counter[str] = Counter()

    def honest() -> None:
        with httpx.Client(base_url=url, timeout=30) as client:
            while not stop.is_set():
                t0 = time.perf_counter()
                try:
                    status = client.post("/estimate", content=body,
                                         headers={"content-type": "application/json"}).status_code
                except httpx.HTTPError as e:
                    status = type(e).__name__
                with lock:
                    latencies.append(time.perf_counter() - t0)
                    if status != 200:
                        failures[str(status)] += 1

    def poisoner() -> None:
        names = list(kinds)
        with httpx.Client(base_url=url, timeout=30) as client:
            i = 0
            while not stop.wait(1.0 / poison_rps):
                name = names[i % len(names)]
                try:
                    ok = refused_or_flagged(kinds[name](client))
                except httpx.HTTPError:
                    ok = False
                poison_outcomes[f"{name}_{'refused' if ok else 'ACCEPTED'}"] += 1
                i += 1

    threads = [threading.Thread(target=honest) for _ in range(clients)] + [threading.Thread(target=poisoner)]
    for t in threads:
        t.start()
    time.sleep(seconds)
    stop.set()
    for t in threads:
        t.join()
    sent = sum(poison_outcomes.values())
    figures: dict[str, float | int] = {
        "poison_seconds": seconds, "poison_clients": clients, "honest_requests": len(latencies),
        "honest_failures": sum(failures.values()), "honest_p50_ms": percentile_ms(latencies, 50),
        "honest_p99_ms": percentile_ms(latencies, 99), "poison_requests": sent,
        "poison_refused": sum(n for k, n in poison_outcomes.items() if k.endswith("_refused")),
    }
    figures.update({f"honest_failures_{k}": n for k, n in failures.items()})
    figures.update({f"poison_{k}": n for k, n in poison_outcomes.items()})
    return figures


def _sequential_p50_ms(client: httpx.Client, body: bytes, n: int) -> float:
    latencies = []
    for _ in range(n):
        t0 = time.perf_counter()
        client.post("/estimate", content=body, headers={"content-type": "application/json"}).raise_for_status()
        latencies.append(time.perf_counter() - t0)
    return percentile_ms(latencies, 50)


def _closed_by_peer(sock: socket.socket) -> bool:
    try:
        return sock.recv(65536) == b""  # a 408 or nothing, then EOF
    except (BlockingIOError, TimeoutError):
        return False
    except OSError:
        return True


def _half_open(url: str, connections: int, header_timeout_s: float, requests: int) -> dict[str, float | int]:
    host, port = urlsplit(url).hostname, urlsplit(url).port
    body = estimate_body(1)
    with httpx.Client(base_url=url, timeout=30) as client:
        _sequential_p50_ms(client, body, 10)
        baseline = _sequential_p50_ms(client, body, requests)
        sockets = []
        opened = time.monotonic()
        for _ in range(connections):
            sock = socket.create_connection((host, port), timeout=5)
            sock.sendall(b"POST /estimate HTTP/1.1\r\nHost: bench\r\nContent-Type: app")  # and nothing more
            sockets.append(sock)
        held = _sequential_p50_ms(client, body, requests)
    left = opened + header_timeout_s + 1.0 - time.monotonic()
    time.sleep(max(left, 0.0))
    for sock in sockets:
        sock.settimeout(0.05)
    closed = sum(_closed_by_peer(s) for s in sockets)
    for sock in sockets:
        sock.close()
    return {"half_open_connections": connections, "half_open_header_timeout_s": header_timeout_s,
            "p50_ms_without_half_open": baseline, "p50_ms_with_half_open": held,
            "half_open_p50_ratio": held / baseline, "half_open_closed_in_time": closed}


def _refusal(url: str, poison: Poison, requests: int) -> dict[str, float]:
    """How long a 2000-detection request takes to be refused, end to end over loopback, one at a time."""
    latencies = []
    with httpx.Client(base_url=url, timeout=30) as client:
        for _ in range(3):  # warm-up: the first requests of a connection pay for its set-up
            poison(client)
        for _ in range(requests):
            t0 = time.perf_counter()
            if poison(client).status_code != 422:
                raise RuntimeError("a 2000-detection request was not refused with 422")
            latencies.append(time.perf_counter() - t0)
    return {"refuse_2000_objects_p50_ms": percentile_ms(latencies, 50),
            "refuse_2000_objects_p99_ms": percentile_ms(latencies, 99)}


def run_hostile_bench(server_command: list[str], seconds: float = 30.0, clients: int = 8, poison_rps: float = 10.0,
                      half_open: int = 100, header_timeout_s: float = 10.0,
                      requests: int = 50) -> dict[str, float | int]:
    """Both phases against one server started from ``server_command``; returns the figures."""
    kinds = poisons()  # built once: the 8192 x 8192 PNG takes seconds to encode
    with serving(server_command) as url:
        figures = _refusal(url, kinds["2000_detections"], requests)
        figures.update(_poisoning(url, kinds, seconds, clients, poison_rps))
        figures.update(_half_open(url, half_open, header_timeout_s, requests))
    return figures
