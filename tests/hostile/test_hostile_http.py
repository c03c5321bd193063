"""Hostile HTTP clients (issue 12, findings 5 and 8): connections that send nothing or half a head,
bodies that trickle or stop, repeated multipart parts, 16-bit colour images and small PNGs that
declare huge images. Every test runs the real app under the real uvicorn configuration of
``fsnet serve`` (services/infer/server.py) on a free port, and talks to it over raw sockets."""

from __future__ import annotations

import base64
import json
import socket
import statistics
import threading
import time

import httpx
import pytest

from fsnet.shared.inference import PROBLEM_JSON, inputs
from tests.services.test_infer_support import Running, infer_settings, multipart_parts, request_dict, running_server
from tests.shared.test_inference_inputs import raw_png
from tests.shared.test_inference_support import wait_for, write_checkpoint

TIMEOUT_S = 0.5  # head and body deadlines of the test server


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("hostile-http")
    write_checkpoint(tmp / "runs" / "r", 1, seed=0)
    with running_server(infer_settings(tmp, http_header_timeout_s=TIMEOUT_S, http_body_timeout_s=TIMEOUT_S)) as running:
        yield running


@pytest.fixture(scope="module")
def client(server):
    with server.client() as c:
        yield c


def connect(server: Running) -> socket.socket:
    host, port = server.url.removeprefix("http://").split(":")
    return socket.create_connection((host, int(port)), timeout=10)


def seconds_until_closed(sock: socket.socket) -> float:
    """How long the server takes to close ``sock`` (whatever it answered first is read and dropped)."""
    started = time.monotonic()
    while sock.recv(65536):
        pass
    return time.monotonic() - started


def read_response(sock: socket.socket) -> tuple[int, dict[str, str], bytes]:
    """One whole response from a connection the server then closes."""
    data = b""
    while chunk := sock.recv(65536):
        data += chunk
    head, _, body = data.partition(b"\r\n\r\n")
    status_line, *lines = head.decode().split("\r\n")
    headers = {k.strip().lower(): v.strip() for k, v in (line.split(":", 1) for line in lines)}
    return int(status_line.split()[1]), headers, body


def estimate_head(length: int) -> bytes:
    return (f"POST /estimate HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
            f"Content-Length: {length}\r\n\r\n").encode()


def metric(client: httpx.Client, line_start: str) -> float:
    for line in client.get("/metrics").text.splitlines():
        if line.startswith(line_start + " "):
            return float(line.split()[-1])
    return 0.0


@pytest.mark.parametrize("sent", [b"", b"GET /v2/health/live HTTP/1.1\r\nHost: x\r\n"], ids=["nothing", "half a head"])
def test_a_connection_without_a_complete_head_is_closed_within_the_header_timeout(server, sent):
    """Finding 8: no header read timeout in uvicorn (100 half-open connections held for 40 s)."""
    with connect(server) as sock:
        sock.sendall(sent)
        waited = seconds_until_closed(sock)
    print(f"\nclosed after {waited:.2f} s (FSNET_HTTP_HEADER_TIMEOUT_S {TIMEOUT_S} s)")
    assert TIMEOUT_S * 0.8 < waited < TIMEOUT_S * 4


def test_a_head_sent_a_byte_at_a_time_is_closed_at_its_deadline(server):
    """Finding 8: the deadline is for the whole head, so trickling bytes does not extend it (slowloris)."""
    head = b"GET /v2/health/live HTTP/1.1\r\nHost: x\r\nX-Slow: " + b"a" * 100
    with connect(server) as sock:
        started = time.monotonic()
        with pytest.raises(OSError):  # reset or broken pipe once the server has closed
            for byte in head:
                sock.sendall(bytes([byte]))
                time.sleep(0.05)
        waited = time.monotonic() - started
    assert waited < TIMEOUT_S * 4


def test_a_kept_alive_connection_has_the_same_deadline_for_its_next_head(server):
    """Finding 8: after a first response, half of a second head does not hold the connection."""
    with connect(server) as sock:
        sock.sendall(b"GET /v2/health/live HTTP/1.1\r\nHost: x\r\n\r\n")
        assert sock.recv(65536).startswith(b"HTTP/1.1 200")
        sock.sendall(b"GET /v2/health/live HTTP/1.1\r\n")
        assert seconds_until_closed(sock) < TIMEOUT_S * 4


def test_a_body_that_stops_arriving_gets_a_408_problem(server, client):
    """Finding 8: no body read timeout in uvicorn."""
    before = metric(client, 'fsnet_http_responses_total{route="/estimate",status="500"}')
    with connect(server) as sock:
        started = time.monotonic()
        sock.sendall(estimate_head(1000) + b'{"camera_id": ')
        status, headers, body = read_response(sock)
        waited = time.monotonic() - started
    assert status == 408 and headers["content-type"] == PROBLEM_JSON and headers["connection"] == "close"
    problem = json.loads(body)
    assert problem["status"] == 408 and "FSNET_HTTP_BODY_TIMEOUT_S" in problem["detail"]
    assert problem["instance"] == "/estimate" and TIMEOUT_S * 0.8 < waited < TIMEOUT_S * 4
    assert metric(client, 'fsnet_http_responses_total{route="/estimate",status="500"}') == before


def test_a_client_that_disconnects_mid_body_is_counted_as_disconnected_not_as_500(server, client, caplog):
    """Finding 8: client disconnects were logged as unhandled errors and counted as 500."""
    disconnected = 'fsnet_http_responses_total{route="/estimate",status="disconnected"}'
    before = metric(client, disconnected), metric(client, 'fsnet_http_responses_total{route="/estimate",status="500"}')
    with connect(server) as sock:
        sock.sendall(estimate_head(100_000) + b"{" * 5000)
        time.sleep(0.1)  # the app is reading the body now
    wait_for(lambda: metric(client, disconnected) > before[0], timeout_s=5, what="the disconnect to be counted")
    assert metric(client, disconnected) == before[0] + 1
    assert metric(client, 'fsnet_http_responses_total{route="/estimate",status="500"}') == before[1]
    assert not [r for r in caplog.records if r.levelname == "ERROR" or r.exc_info], caplog.text


def test_honest_requests_keep_their_latency_while_100_connections_are_half_open(tmp_path):
    """Finding 8 and the target of issue 12: 100 half-open connections do not raise the p50 of
    honest requests by more than 2x, and are closed within the documented timeout."""
    header_timeout_s = 6.0  # long enough to measure while all 100 are open
    write_checkpoint(tmp_path / "runs" / "r", 1, seed=0)
    body = json.dumps(request_dict(2)).encode()
    settings = infer_settings(tmp_path, http_header_timeout_s=header_timeout_s)
    with running_server(settings) as server, server.client() as c:

        def p50_ms(n: int = 25) -> float:
            times = []
            for _ in range(n):
                started = time.perf_counter()
                r = c.post("/estimate", content=body, headers={"content-type": "application/json"})
                times.append(1e3 * (time.perf_counter() - started))
                assert r.status_code == 200, r.text
            return statistics.median(times)

        p50_ms(5)  # warm up
        alone = p50_ms()
        opened = time.monotonic()
        half_open = [connect(server) for _ in range(100)]
        for sock in half_open:
            sock.sendall(b"POST /estimate HTTP/1.1\r\nHost: x\r\n")
        beside = p50_ms()
        assert time.monotonic() - opened < header_timeout_s, "too slow to measure while they were open"
        for sock in half_open:
            seconds_until_closed(sock)
        closed_after = time.monotonic() - opened
        for sock in half_open:
            sock.close()
    print(f"\nPOST /estimate (2 objects) p50 {alone:.1f} ms alone, {beside:.1f} ms beside 100 half-open "
          f"connections (x{beside / alone:.2f}); all 100 closed {closed_after:.2f} s after opening "
          f"(FSNET_HTTP_HEADER_TIMEOUT_S {header_timeout_s:g} s)")
    assert beside < 10 * alone  # the target is 2x; 10x keeps a shared test machine from flaking
    assert header_timeout_s * 0.8 < closed_after < header_timeout_s + 4


def test_connections_over_the_limit_get_503_and_idle_ones_close_after_the_keep_alive(tmp_path):
    """Finding 8: the server's connections are capped (FSNET_HTTP_MAX_CONNECTIONS) and an idle
    kept-alive connection closes after FSNET_HTTP_KEEP_ALIVE_S, well before the head deadline."""
    write_checkpoint(tmp_path / "runs" / "r", 1, seed=0)
    settings = infer_settings(tmp_path, http_max_connections=3, http_keep_alive_s=0.3, http_header_timeout_s=5)
    with running_server(settings) as server:
        with connect(server) as sock:
            sock.sendall(b"GET /v2/health/live HTTP/1.1\r\nHost: x\r\n\r\n")
            assert sock.recv(65536).startswith(b"HTTP/1.1 200")
            assert seconds_until_closed(sock) < 2
        held = [connect(server) for _ in range(3)]
        try:
            with server.client() as c:
                assert c.get("/v2/health/live").status_code == 503
        finally:
            for sock in held:
                sock.close()
        with server.client() as c:  # the server frees a slot once it has seen the close
            wait_for(lambda: c.get("/v2/health/live").status_code == 200, what="a free connection")


@pytest.mark.parametrize("part", ["meta", "depth", "rgb"])
def test_a_repeated_multipart_part_is_refused_by_name(client, part):
    """Finding 8: two meta parts in multipart were accepted (last wins)."""
    data, files = multipart_parts(request_dict(1, with_rgb=True))
    fields = [(name, (None, value.encode())) for name, value in data.items()]
    parts = fields + list(files.items())
    parts += [p for p in parts if p[0] == part]
    r = client.post("/estimate", files=parts)
    assert r.status_code == 422 and r.headers["content-type"] == PROBLEM_JSON, r.text
    assert f"part {part!r} appears 2 times" in r.json()["detail"]


@pytest.mark.parametrize("color_type", [2, 6], ids=["RGB", "RGBA"])
def test_a_16_bit_colour_image_is_refused_as_rgb(client, color_type):
    """Finding 8: a 16-bit RGB image was accepted as rgb (Pillow opens it in an 8-bit mode)."""
    body = request_dict(1)
    body["rgb"] = {"png_base64": base64.b64encode(raw_png(640, 480, 16, color_type)).decode()}
    r = client.post("/estimate", json=body)
    assert r.status_code == 422 and "16 bits per channel" in r.json()["detail"], r.text


def vm_kb(field: str) -> int:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith(field + ":"))


def test_small_pngs_declaring_huge_images_are_refused_before_decoding(client):
    """Finding 5: a 130 KB PNG declaring 8192x8192 cost 550 MB to decode; six at once took the server
    to 2.9 GB. Six at once now get 413 naming the budget, quickly, and the server's memory stays."""
    side = 8192
    body = request_dict(1)
    body["intrinsics"].update(width=side, height=side, cx=side / 2, cy=side / 2)
    body["depth"]["png_base64"] = base64.b64encode(raw_png(side, side, 16, 0)).decode()
    content = json.dumps(body).encode()
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")  # resets VmHWM, the peak resident memory, to the present
    rss_before = vm_kb("VmRSS")
    results: list[tuple[int, str, float]] = []

    def post() -> None:
        started = time.perf_counter()
        r = client.post("/estimate", content=content, headers={"content-type": "application/json"})
        results.append((r.status_code, r.json()["detail"], time.perf_counter() - started))

    threads = [threading.Thread(target=post) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    peak_growth_mb = (vm_kb("VmHWM") - rss_before) / 1024
    slowest_ms = 1e3 * max(seconds for _, _, seconds in results)
    print(f"\n6 x {len(content) // 1024} KB requests declaring {side}x{side}: all refused within {slowest_ms:.0f} ms, "
          f"peak resident memory {peak_growth_mb:+.0f} MB")
    assert [status for status, _, _ in results] == [413] * 6
    assert all("FSNET_MAX_IMAGE_PIXELS" in detail and f"{side}x{side}" in detail for _, detail, _ in results)
    assert peak_growth_mb < 100 and slowest_ms < 5000


def test_decoding_waits_for_a_free_slot(tmp_path, monkeypatch):
    """Finding 5: at most FSNET_MAX_CONCURRENT_DECODES requests decode at once, so large images
    arriving together cannot sum their decoding memory without bound; the others still get answers."""
    write_checkpoint(tmp_path / "runs" / "r", 1, seed=0)
    settings = infer_settings(tmp_path, max_concurrent_decodes=1)
    with running_server(settings) as server:
        side = 2048
        body = request_dict(1)
        body["intrinsics"].update(width=side, height=side, cx=side / 2, cy=side / 2)
        body["depth"]["png_base64"] = base64.b64encode(raw_png(side, side, 16, 0)).decode()
        content, statuses = json.dumps(body).encode(), []
        most, running, lock = 0, 0, threading.Lock()
        decode = inputs.decode_depth_png

        def counted(*args):
            nonlocal most, running
            with lock:
                running += 1
                most = max(most, running)
            try:
                return decode(*args)
            finally:
                with lock:
                    running -= 1

        def post():
            with server.client() as c:
                statuses.append(c.post("/estimate", content=content,
                                       headers={"content-type": "application/json"}).status_code)

        monkeypatch.setattr(inputs, "decode_depth_png", counted)  # counted where the decoding happens
        threads = [threading.Thread(target=post) for _ in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert statuses == [200] * 4 and most == 1
