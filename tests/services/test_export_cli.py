"""``fsnet export``: the command on the shipped model, and its refusals of bad input (one line naming it)."""

from __future__ import annotations

import json
import subprocess
import sys
from typing import get_args

import pytest

from fsnet.services.export.settings import ExportSettings
from fsnet.shared.export import EXPORT_FORMATS


def _fsnet(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fsnet.services", "export", *args], capture_output=True, text=True,
                          timeout=600, env=env)


def test_the_flag_lists_the_formats_the_library_writes():
    assert get_args(ExportSettings.model_fields["format"].annotation) == EXPORT_FORMATS


@pytest.mark.slow
def test_export_of_the_default_model_writes_the_model_and_its_sidecar(tmp_path):
    result = _fsnet("--checkpoint", "default", "--format", "pt2", "--out", str(tmp_path / "pt2"))
    assert result.returncode == 0, result.stderr
    assert "against eager torch: 0 deg" in result.stdout
    sidecar = json.loads((tmp_path / "pt2" / "export.json").read_text())
    assert sidecar["export_format"] == "pt2" and (tmp_path / "pt2" / "model.pt2").is_file()
    assert sidecar["source"]["checkpoint"].endswith("models/default")
    assert sidecar["parity"]["rotation_deg_max"] == 0.0


def test_bad_input_is_named(tmp_path):
    missing = _fsnet("--checkpoint", str(tmp_path / "nope"), "--out", str(tmp_path / "out"))
    assert missing.returncode != 0 and "checkpoint" in missing.stderr and "does not exist" in missing.stderr
    not_a_checkpoint = _fsnet("--checkpoint", str(tmp_path), "--out", str(tmp_path / "out"))
    assert not_a_checkpoint.returncode != 0 and "is not a checkpoint" in not_a_checkpoint.stderr
    wrong_format = _fsnet("--format", "tflite", "--out", str(tmp_path / "out"))
    assert wrong_format.returncode != 0 and "tflite" in wrong_format.stderr
    assert not (tmp_path / "out").exists()
