"""``fsnet replay`` as a process: bad folders and settings refused in one line, and a replayed dataset, without its
labels, driving a real ``fsnet serve --subscribe`` (its detector finds the objects, poses come back) and a real
``fsnet watch`` over real zenoh sessions, until Ctrl-C stops it with its summary."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from fsnet.services.cli import app
from fsnet.shared.bop.reader import BopReader
from fsnet.shared.detection.detector import Detector
from fsnet.shared.messages import decode_pose_estimate
from tests.datasets import write_tiny_dataset
from tests.services.test_infer_detector import eager_detector
from tests.services.test_infer_support import infer_settings, running_server
from tests.services.test_infer_zenoh import Collector, client_session
from tests.shared.test_inference_support import wait_for, write_checkpoint

SCENES, VIEWS = 2, 3


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_tiny_dataset(tmp_path_factory.mktemp("replay-cli") / "tiny", "test", SCENES, VIEWS, seed=9)


def fsnet(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "fsnet.services", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, "COLUMNS": "200"})


@pytest.mark.parametrize(("args", "message"), [
    (["{tmp}/missing"], "error: BOP dataset folder {tmp}/missing does not exist"),
    (["{tmp}"], "error: {tmp} holds no BOP split folder with scenes"),
    (["{data}", "--scene", "4"], "error: {data}/test has no scene 4 (it holds scenes 0, 1)"),
    (["{data}", "--fps", "-1"], "error: invalid setting fps (FSNET_FPS) = -1.0: Input should be greater than or equal"),
    (["{data}", "--source", "a/b"], "error: invalid setting source (FSNET_SOURCE) = 'a/b'"),
])
def test_bad_folders_and_settings_stop_it_with_one_line(args, message, dataset, tmp_path, clean_fsnet_env):
    result = CliRunner().invoke(app, ["replay", *(a.format(data=dataset, tmp=tmp_path) for a in args)])
    assert result.exit_code == 2, result.output
    assert message.format(data=dataset, tmp=tmp_path) in result.output


def test_unlabelled_frames_replayed_into_fsnet_serve_are_detected_posed_and_watched(dataset, tmp_path):
    write_checkpoint(tmp_path / "runs" / "r", 1, seed=0)
    eager_detector(tmp_path / "detector", seed=1)
    settings = infer_settings(tmp_path, subscribe="fsnet/frames/**", detector=str(tmp_path / "detector"),
                              stream_buffer=8)
    stored = list(BopReader(dataset, "test"))
    with running_server(settings) as server, client_session(server) as session:
        poses = Collector()
        session.declare_subscriber("fsnet/poses/shelf-cam", poses)
        replay = fsnet("replay", str(dataset), "--no-labels", "--loop", "--fps", "5", "--source", "shelf-cam",
                       "--zenoh-connect", server.zenoh_endpoint)
        try:
            wait_for(lambda: poses.samples, timeout_s=60, what="the first pose of a replayed frame")
            watch = fsnet("watch", "--duration", "3", "--zenoh-connect", server.zenoh_endpoint)
            watched, watch_err = watch.communicate(timeout=60)
            assert watch.returncode == 0, watch_err
        finally:
            replay.send_signal(signal.SIGINT)  # Ctrl-C
            out, err = replay.communicate(timeout=60)
        assert replay.returncode == 0, err[-2000:]
    assert "shelf-cam" in watched
    assert out.startswith("fsnet/frames/shelf-cam: ") and " frames sent at " in out and "target 5 frames/s" in out
    detector = Detector.load(tmp_path / "detector")
    found = [detector.detect(f.rgb, f.depth_m, min_score=0.5, max_objects=64) for f in stored]
    estimates = [decode_pose_estimate(p) for p in poses.payloads()]
    assert len(estimates) >= 2
    for estimate in estimates:
        want = found[estimate.source_seq % len(stored)]
        assert len(want) > 1 and [o.category for o in estimate.objects] == [d.category for d in want]
        assert [o.score for o in estimate.objects] == pytest.approx([d.score for d in want], abs=1e-6)
        assert all(o.instance_id is None for o in estimate.objects)  # not the labels': none were sent
        assert any(o.error is None and o.translation_m is not None for o in estimate.objects)
    seqs = [e.source_seq for e in estimates]
    assert seqs == sorted(seqs) and max(seqs) >= len(stored)  # in order, and the loop went round
