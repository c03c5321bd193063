"""``fsnet serve`` as a real process with the real FS-Net; settings errors; the other commands' help."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys

import httpx
import pytest
from typer.testing import CliRunner

from fsnet.services.cli import app
from fsnet.shared.default_model import DEFAULT_MODEL_DIR
from fsnet.shared.transport import free_tcp_port
from fsnet.tools.bench.serve import estimate_body, wait_ready


@pytest.mark.parametrize("args, message", [
    (["--max-batch", "0"], "invalid setting max_batch (FSNET_MAX_BATCH) = 0"),
    (["--checkpoint", "/no/such/dir"], "checkpoint '/no/such/dir' does not exist"),
    (["--subscribe", "poses/**"], "is not a frames key expression"),
    (["--zenoh-connect", "nonsense"], "invalid setting zenoh_connect"),
])
def test_bad_settings_are_one_line_and_exit_2(args, message, clean_fsnet_env):
    result = CliRunner().invoke(app, ["serve", *args])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0]


@pytest.mark.parametrize("args", [["serve"], ["watch"], ["bench", "serve"]], ids=" ".join)
def test_help(args):
    result = CliRunner().invoke(app, [*args, "--help"])
    assert result.exit_code == 0 and "Usage" in result.output


def test_fsnet_serve_runs_the_shipped_model_from_any_folder_and_stops_cleanly(tmp_path):
    weights_sha256 = hashlib.sha256((DEFAULT_MODEL_DIR / "model.safetensors").read_bytes()).hexdigest()
    port = free_tcp_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("FSNET_")}
    server = subprocess.Popen(
        [sys.executable, "-m", "fsnet.services", "serve", "--port", str(port), "--zenoh-listen",
         f"tcp/127.0.0.1:{free_tcp_port()}", "--no-watch", "--torch-threads", "1"],
        cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60) as client:
            version = wait_ready(client, 120, server)
            assert version == f"default-{weights_sha256[:8]}"  # found from the installation, not the empty cwd
            r = client.post("/estimate", content=estimate_body(2), headers={"content-type": "application/json"})
            assert r.status_code == 200, r.text
            body = r.json()
            assert body["model_version"] == version and len(body["objects"]) == 2
            assert all(o["error"] is None and len(o["corners_m"]) == 8 for o in body["objects"])
            assert client.get("/v2/models/fsnet").json()["preset"] == "cpu"
            assert client.get("/v2/models/fsnet").json()["origin"] == str(DEFAULT_MODEL_DIR)
    finally:
        server.send_signal(signal.SIGINT)
        out = server.communicate(timeout=60)[0]
    assert server.returncode == 0, out[-3000:]
