"""fsnet.shared.files: a write lands whole or not at all, under a per-process temporary name, fsync'd."""

from __future__ import annotations

import json
import os
import re
import stat

import pytest

from fsnet.shared.files import write_atomic, write_json_atomic


def test_content_lands_whole_and_replaces_the_old_file(tmp_path):
    path = tmp_path / "a.bin"
    write_atomic(path, b"old")
    data = os.urandom(3 << 20)
    write_atomic(path, data)
    assert path.read_bytes() == data
    write_atomic(path, "café\n")
    assert path.read_bytes() == "café\n".encode()
    assert os.listdir(tmp_path) == ["a.bin"]


@pytest.mark.parametrize("failure", ["replace", "write"])
def test_a_failed_write_keeps_the_old_file_and_leaves_no_temp_file(tmp_path, monkeypatch, failure):
    path = tmp_path / "state.json"
    write_atomic(path, "old\n")
    if failure == "replace":
        def refuse(src, dst):
            raise OSError(28, "No space left on device")
        monkeypatch.setattr(os, "replace", refuse)
        data, error = "new\n", OSError
    else:
        data, error = "half \ud800 written", UnicodeEncodeError  # fails once the temp file exists
    with pytest.raises(error):
        write_atomic(path, data)
    assert path.read_text() == "old\n"
    assert os.listdir(tmp_path) == ["state.json"]


def test_the_temp_name_carries_the_pid_and_is_fresh_each_time(tmp_path, monkeypatch):
    sources = []
    real_replace = os.replace

    def record(src, dst):
        sources.append(os.fspath(src))
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", record)
    write_atomic(tmp_path / "LATEST", "step-000010\n")
    write_atomic(tmp_path / "LATEST", "step-000020\n")
    names = [os.path.basename(s) for s in sources]
    assert all(os.path.dirname(s) == str(tmp_path) for s in sources)
    assert all(re.fullmatch(rf"\.LATEST\.tmp-{os.getpid()}-[0-9a-f]{{8}}", n) for n in names), names
    assert names[0] != names[1]


@pytest.mark.parametrize("durable", [True, False])
def test_the_file_then_its_folder_are_fsynced(tmp_path, monkeypatch, durable):
    synced = []
    real_fsync = os.fsync

    def record(fd):
        synced.append("folder" if stat.S_ISDIR(os.fstat(fd).st_mode) else "file")
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", record)
    write_atomic(tmp_path / "model.json", "{}\n", durable=durable)
    assert synced == (["file", "folder"] if durable else [])


def test_json_is_indented_sorted_and_ends_with_a_newline(tmp_path):
    path = tmp_path / "timing.json"
    write_json_atomic(path, {"b": [1, 2], "a": {"z": 0.5}})
    text = path.read_text()
    assert text == json.dumps({"a": {"z": 0.5}, "b": [1, 2]}, indent=2) + "\n"
