"""``fsnet train-detector`` as a process: a run, its refusal to overwrite, resume, and its checkpoints
announced over real zenoh to a server that serves them as its detector."""

from __future__ import annotations

import json
import os
import subprocess

import pytest

from fsnet.shared.train.checkpoint import latest_checkpoint
from fsnet.shared.train.metrics import MetricsLog
from tests.services.test_infer_support import SIGNING_KEY, infer_settings, running_server
from tests.services.test_train_service import FSNET, SMALL_CAMERA, run
from tests.shared.test_inference_support import wait_for, write_checkpoint

SMALL = ["--batch-size", "2", "--max-side-px", "96", "--workers", "0", "--torch-threads", "1"]
#: The private key is a secret: environment only, never a flag (services/settings_cli.py).
SIGNED = {**os.environ, "PYOPENGL_PLATFORM": "egl", "FSNET_MODEL_SIGNING_KEY": SIGNING_KEY.to_base64()}


def run_signed(args: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(args, capture_output=True, text=True, timeout=300, env=SIGNED)


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    out = tmp_path_factory.mktemp("bop") / "train"
    result = run([*FSNET, "dataset", "--out", str(out), "--scenes", "2", "--frames-per-scene", "2", "--seed", "7",
                  *SMALL_CAMERA])
    assert result.returncode == 0, result.stderr[-2000:]
    return out


def test_help_names_the_detector_flags():
    result = run([*FSNET, "train-detector", "--help"])
    assert result.returncode == 0
    for flag in ("--data", "--input", "--backbone", "--max-side-px", "--resume", "--workers", "--model-name",
                 "--zenoh-connect", "--stage", "--first-stage"):
        assert flag in result.stdout


def test_a_run_refuses_to_overwrite_and_resumes(frames, tmp_path):
    out = tmp_path / "run"
    common = [*FSNET, "train-detector", "--data", str(frames), "--out", str(out), *SMALL]
    first = run([*common, "--steps", "2"])
    assert first.returncode == 0, first.stderr[-2000:]
    assert "step 2," in first.stdout and latest_checkpoint(out).name == "step-000002"
    again = run([*common, "--steps", "3"])
    assert again.returncode == 3 and "--resume" in again.stderr
    changed = run([*common, "--steps", "3", "--resume", "--input", "rgb"])
    assert changed.returncode == 3 and "another configuration" in changed.stderr
    resumed = run([*common, "--steps", "3", "--resume"])
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert latest_checkpoint(out).name == "step-000003"
    assert [int(r["step"]) for r in MetricsLog(out).read()] == [2, 3]
    missing = run([*FSNET, "train-detector", "--data", str(tmp_path / "nowhere")])
    assert missing.returncode != 0 and "does not exist" in missing.stderr

    # The second stage, over that first stage: its checkpoints are whole two-stage detector folders.
    second = [*FSNET, "train-detector", "--stage", "classifier", "--data", str(frames), "--out", str(tmp_path / "two"),
              "--batch-size", "2", "--workers", "0", "--torch-threads", "1", "--steps", "2"]
    alone = run(second)
    assert alone.returncode != 0 and "--first-stage" in alone.stderr
    trained = run([*second, "--first-stage", str(out)])
    assert trained.returncode == 0, trained.stderr[-2000:]
    assert "step 2," in trained.stdout and "crops/s" in trained.stdout
    description = json.loads((latest_checkpoint(tmp_path / "two") / "model.json").read_text())
    assert description["kind"] == "detector" and "classifier" in description
    over_two = run([*second, "--first-stage", str(tmp_path / "two"), "--out", str(tmp_path / "three")])
    assert over_two.returncode == 3 and "already has a second stage" in over_two.stderr


def test_announced_detector_checkpoints_are_served(frames, tmp_path):
    write_checkpoint(tmp_path / "runs" / "r", 1, seed=0)
    (tmp_path / "detector").mkdir()  # a server with a detector slot, empty until the trainer's arrives
    with running_server(infer_settings(tmp_path, detector=str(tmp_path / "detector"))) as server, \
            server.client() as client:
        assert not client.get("/v2/models/detector").json()["ready"]
        result = run_signed([*FSNET, "train-detector", "--data", str(frames), "--out", str(tmp_path / "det-run"),
                             *SMALL, "--steps", "2", "--checkpoint-every", "1", "--zenoh-connect",
                             server.zenoh_endpoint, "--announce-grace-s", "5"])
        assert result.returncode == 0, result.stderr[-2000:]
        wait_for(lambda: client.get("/v2/models/detector").json()["version"] == "det-run-step000002", timeout_s=30,
                 what="the announced detector")
        meta = client.get("/v2/models/detector").json()
        assert meta["ready"] and meta["max_side_px"] == 96 and meta["last_load"]["ok"]
        metrics = client.get("/metrics").text
        assert 'fsnet_model_announcements_total{result="accepted"} 2.0' in metrics


def test_a_server_without_a_detector_refuses_detector_announcements(frames, tmp_path):
    write_checkpoint(tmp_path / "runs" / "r", 1, seed=0)
    with running_server(infer_settings(tmp_path)) as server, server.client() as client:  # --detector none
        result = run_signed([*FSNET, "train-detector", "--data", str(frames), "--out", str(tmp_path / "det-run"),
                             *SMALL, "--steps", "1", "--zenoh-connect", server.zenoh_endpoint,
                             "--announce-grace-s", "1"])
        assert result.returncode == 0, result.stderr[-2000:]
        wait_for(lambda: 'fsnet_model_announcements_total{result="no_detector"} 1.0' in client.get("/metrics").text,
                 timeout_s=20, what="the refusal")
        assert server.service.registry.current.info.version == "r-step000001", "the pose model is untouched"
