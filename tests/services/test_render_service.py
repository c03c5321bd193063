"""``fsnet render``, ``fsnet dataset`` and ``fsnet bench render`` as a user runs them.

The stream test runs ``fsnet render`` as its own process against a real zenoh subscriber on
loopback; the others call the CLI in-process. Images are 160 x 120.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import trimesh
import zenoh
from typer.testing import CliRunner

from fsnet.services.cli import app
from fsnet.shared.bop import BopReader, layout
from fsnet.shared.messages import Frame, decode_frame
from fsnet.shared.messages.keys import alive_key, frames_key
from fsnet.shared.transport import DecodingSubscriber, ZenohSettings, open_session

SMALL = ["--width", "160", "--height", "120"]


def run_cli(args: list[str]):
    return CliRunner().invoke(app, args)


def test_fsnet_render_streams_frames_to_a_subscriber(free_port, clean_fsnet_env):
    endpoint = f"tcp/127.0.0.1:{free_port}"
    received: list[Frame] = []
    alive: list[str] = []
    done = threading.Event()

    def on_frame(frame: Frame, _sample: zenoh.Sample) -> None:
        received.append(frame)
        if len(received) == 4:
            done.set()

    with open_session(ZenohSettings(zenoh_listen=[endpoint])) as session, \
            DecodingSubscriber(session, frames_key("cam-test"), decode_frame, on_frame) as sub:
        tokens = session.liveliness().declare_subscriber(
            "fsnet/alive/render/**", lambda s: alive.append(f"{s.kind} {s.key_expr}"))
        proc = subprocess.run(
            [sys.executable, "-m", "fsnet.services", "render", "--source", "cam-test", "--frames", "4",
             "--seed", "5", "--max-objects", "3", "--zenoh-mode", "peer", "--zenoh-connect", endpoint,
             *SMALL],
            capture_output=True, text=True, timeout=180)
        assert proc.returncode == 0, proc.stderr
        assert done.wait(10), f"received {len(received)} of 4 frames; stderr: {proc.stderr[-2000:]}"
        tokens.undeclare()
    assert sub.stats.rejected_total == 0
    assert [f.meta.seq for f in received] == [0, 1, 2, 3]
    for frame in received:
        assert frame.meta.source_id == "cam-test"
        assert frame.rgb.shape == (120, 160, 3) and frame.depth.dtype == np.float32
        assert 1 <= len(frame.meta.objects) <= 3
        for obj in frame.meta.objects:
            assert obj.visible_pixels == np.count_nonzero(frame.mask == obj.instance_id)
    assert f"SampleKind.PUT {alive_key('render', 'cam-test')}" in alive
    assert "frames/s" in proc.stderr + proc.stdout


def test_fsnet_dataset_writes_resumes_and_draws_a_contact_sheet(tmp_path, clean_fsnet_env):
    args = ["dataset", "--out", str(tmp_path), "--split", "test", "--scenes", "2", "--frames-per-scene", "2",
            "--seed", "3", "--categories", "mug,can", "--contact-sheet", *SMALL]
    first = run_cli(args)
    assert first.exit_code == 0, first.output
    assert "2 scenes written (4 frames)" in first.output
    frames = list(BopReader(tmp_path, "test"))
    assert len(frames) == 4 and {o.category for f in frames for o in f.meta.objects} <= {"mug", "can"}
    sheet = tmp_path / "contact_sheet_test.png"
    assert sheet.is_file() and sheet.stat().st_size > 1000
    again = run_cli([*args[:6], "3", *args[7:]])  # --scenes 3
    assert again.exit_code == 0, again.output
    assert "1 scenes written (2 frames), 2 already complete" in again.output
    other = run_cli([*args[:10], "4", *args[11:]])  # --seed 4 into the same split
    assert other.exit_code == 2 and "seed" in other.output


def test_bad_inputs_exit_non_zero_naming_the_input(tmp_path, clean_fsnet_env):
    cases = []
    cases.append((["render", "--categories", "bottle,spoon"], "spoon"))
    cases.append((["render", "--fx", "3", "--frames", "1"], "fx"))
    cases.append((["render", "--cx", "5000"], "principal point"))
    cases.append((["dataset", "--out", str(tmp_path / "d1"), "--meshes", str(tmp_path / "missing")],
                  "missing"))
    empty = tmp_path / "empty"
    (empty / "mug").mkdir(parents=True)
    cases.append((["dataset", "--out", str(tmp_path / "d2"), "--meshes", str(empty), "--categories", "mug"],
                  str(empty / "mug")))
    junk = tmp_path / "junk"
    (junk / "can").mkdir(parents=True)
    (junk / "can" / "notes.obj").write_text("this is not a mesh\n")
    cases.append((["dataset", "--out", str(tmp_path / "d3"), "--meshes", str(junk), "--categories", "can"],
                  "notes.obj"))
    huge = tmp_path / "huge"
    (huge / "bowl").mkdir(parents=True)
    trimesh.creation.box([300.0, 90.0, 300.0]).export(huge / "bowl" / "basin.stl")
    cases.append((["dataset", "--out", str(tmp_path / "d4"), "--meshes", str(huge), "--mesh-units", "m",
                   "--categories", "bowl"], "user/bowl/basin"))
    for args, needle in cases:
        result = run_cli([*args, *SMALL])
        assert result.exit_code == 2, (args, result.output)
        assert needle in result.output, (args, result.output)
    # Nothing that looks complete was left behind.
    assert not list(tmp_path.rglob(layout.SCENE_GT_JSON))


def test_bench_render_writes_the_issue_keys(tmp_path, clean_fsnet_env):
    out = tmp_path / "bench.json"
    start = time.monotonic()
    result = run_cli(["bench", "render", "--frames", "6", "--views-per-scene", "3", *SMALL,
                      "--json", str(out)])
    assert result.exit_code == 0, result.output
    figures = json.loads(out.read_text())
    for key in ("service_fps", "bare_fps", "ratio", "service_fps_no_visibility", "ratio_no_visibility"):
        assert figures[key] > 0, key
    assert figures["ratio"] == pytest.approx(figures["service_fps"] / figures["bare_fps"])
    assert 3 <= figures["objects_per_frame"] <= 5
    assert time.monotonic() - start < 120
