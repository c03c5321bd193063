"""End to end: `fsnet up` runs router, render workers, trainer and inference, survives kill -9, stops clean."""

from __future__ import annotations

import base64
import io
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from fsnet.shared.messages.frame import Frame, decode_frame
from fsnet.shared.messages.keys import FRAMES_ALL, POSES_ALL
from fsnet.shared.messages.pose import PoseEstimate, decode_pose_estimate
from fsnet.shared.pipeline.supervisor import group_alive
from fsnet.shared.transport import DecodingSubscriber, ZenohSettings, free_tcp_port, open_session

pytestmark = pytest.mark.slow


def wait_for(predicate, timeout_s: float, what: str, poll_s: float = 0.5):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(poll_s)
    raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")


def http_json(url: str, body: dict | None = None, timeout: float = 30.0) -> tuple[int, dict]:
    data = None if body is None else json.dumps(body).encode()
    request = urllib.request.Request(url, data=data, headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(request, timeout=timeout) as response:
            return response.status, json.loads(response.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read() or b"{}")
    except OSError:
        return 0, {}


def request_for(frame: Frame) -> dict:
    depth_mm = np.round(frame.depth_m * 1000.0).astype(np.uint16)
    png = io.BytesIO()
    Image.fromarray(depth_mm).save(png, format="PNG")
    detections = [{"category": o.category, "bbox_xyxy": o.bbox_xyxy} for o in frame.meta.objects if o.bbox_xyxy]
    return {"camera_id": "e2e", "intrinsics": frame.meta.intrinsics.model_dump(),
            "depth": {"png_base64": base64.b64encode(png.getvalue()).decode(), "scale_m": 0.001},
            "detections": detections}


class Up:
    """`fsnet up` in its own process group, with its output collected on a thread."""

    def __init__(self, args: list[str], cwd: Path):
        self.proc = subprocess.Popen([sys.executable, "-m", "fsnet.services", "up", *args], cwd=cwd, text=True,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True,
                                     env={**os.environ, "PYTHONPATH": os.getcwd(), "PYOPENGL_PLATFORM": "egl"})
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)

    def pid_of(self, child: str, after: int = 0) -> int | None:
        pids = [int(m.group(1)) for line in self.lines
                if (m := re.search(rf"started {re.escape(child)} \(pid (\d+)\)", line))]
        return pids[after] if len(pids) > after else None

    def output(self) -> str:
        return "".join(self.lines)


def test_the_whole_pipeline(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    port = free_tcp_port()
    run_dir = tmp_path / "runs" / "e2e"
    up = Up(["--zenoh-listen", endpoint, "--port", str(port), "--run-dir", str(run_dir), "--workers", "2",
             "--fps", "3", "--steps", "120", "--checkpoint-every", "6", "--batch-size", "8", "--width", "320",
             "--height", "240", "--from-scratch", "--gate-scenes", "0"], cwd=tmp_path)  # every checkpoint served
    frames: list[Frame] = []
    poses: list[PoseEstimate] = []
    try:
        wait_for(lambda: up.pid_of("serve"), 60, "all children to start")
        with open_session(ZenohSettings(zenoh_mode="client", zenoh_connect=[endpoint])) as session, \
                DecodingSubscriber(session, FRAMES_ALL, decode_frame, lambda f, s: frames.append(f)), \
                DecodingSubscriber(session, POSES_ALL, decode_pose_estimate, lambda p, s: poses.append(p)):
            # Frames flow from both workers.
            wait_for(lambda: {f.meta.source_id for f in frames} >= {"render-0", "render-1"}, 120, "frames")

            # kill -9 the trainer after its first checkpoint: it is restarted and resumes from it.
            wait_for(lambda: (run_dir / "checkpoints" / "LATEST").exists(), 300, "a checkpoint")
            os.kill(up.pid_of("train"), signal.SIGKILL)
            wait_for(lambda: up.pid_of("train", after=1), 60, "the trainer to restart")
            wait_for(lambda: "resumed" in (run_dir / "logs" / "train.log").read_text(), 120, "a resumed trainer")

            # The server loads an announced model.
            base = f"http://127.0.0.1:{port}"
            first = wait_for(lambda: http_json(f"{base}/v2/models/fsnet")[1].get("version"), 300, "a served model")

            # kill -9 one render worker: frames keep coming from the other.
            os.kill(up.pid_of("render-0"), signal.SIGKILL)
            seen = len([f for f in frames if f.meta.source_id == "render-1"])
            wait_for(lambda: len([f for f in frames if f.meta.source_id == "render-1"]) > seen + 2, 60,
                     "frames from the surviving worker")

            # The served model changes as training goes on; POST /estimate answers for a rendered frame.
            wait_for(lambda: http_json(f"{base}/v2/models/fsnet")[1].get("version") not in (None, first), 300,
                     "a hot reload")
            frame = next(f for f in reversed(frames) if any(o.bbox_xyxy for o in f.meta.objects))
            request = request_for(frame)
            status, body = http_json(f"{base}/estimate", request)
            assert status == 200, body
            assert len(body["objects"]) == len(request["detections"])
            assert any(o["error"] is None and len(o["corners_m"]) == 8 for o in body["objects"])
            # Streamed poses of rendered frames reach a separate subscriber.
            wait_for(lambda: any(p.source_seq is not None and p.objects for p in poses), 120, "streamed poses")
            wait_for(lambda: any(p.camera_id == "e2e" for p in poses), 30, "the HTTP estimate on fsnet/poses/e2e")
        assert up.proc.wait(timeout=600) == 0, up.output()[-3000:]
    finally:
        if up.proc.poll() is None:
            os.killpg(up.proc.pid, signal.SIGTERM)
            up.proc.wait(timeout=30)
    output = up.output()
    assert "training reached step 120" in output and "last checkpoint" in output
    children = [int(p) for p in re.findall(r"started \S+ \(pid (\d+)\)", output)]
    assert len(children) >= 7  # router, 2 renders, trainer, serve, and the two restarts
    assert not [pid for pid in children if group_alive(pid)], "a child outlived fsnet up"
    assert (run_dir / "checkpoints" / "step-000120").is_dir()
