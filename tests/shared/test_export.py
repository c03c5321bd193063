"""Exported models (shared/export) against eager torch on real rendered objects: PT2 and ONNX, sidecar, bad input.

The shipped model (models/default) poses every object of a small rendered test-split dataset, cropped from its
ground-truth boxes as the server crops them; each export must give the same poses within 0.1 deg and 1 mm.
Rendered crops at this resolution repeat points (objects of fewer pixels than the crop's points), so their
neighbour lists have exact ties: the case where torch's and ONNX Runtime's orders used to part.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from fsnet.shared.bop.reader import BopReader
from fsnet.shared.categories import CATEGORIES
from fsnet.shared.data import crop_object
from fsnet.shared.data.crop import ObjectPoints
from fsnet.shared.default_model import DEFAULT_MODEL_DIR
from fsnet.shared.export import (
    TOLERANCE_DEG,
    TOLERANCE_MM,
    ExportError,
    ExportFileError,
    export_checkpoint,
    load_export,
    parity,
)
from fsnet.shared.export.graph import INPUT_NAMES, OUTPUT_NAMES
from fsnet.shared.inference.checkpoints import recorded_crop
from fsnet.shared.model import load_model
from tests.datasets import write_tiny_dataset

ORT_MISSING = "onnxruntime is not installed (the optional export extra: pip install -e '.[export]')"

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def eager():
    return load_model(DEFAULT_MODEL_DIR)


@pytest.fixture(scope="module")
def crops(tmp_path_factory, eager):
    """(points (B, N, 3) float32, category (B,) int64) of every object of 4 rendered test-split frames."""
    root = write_tiny_dataset(tmp_path_factory.mktemp("export") / "test", "test", scenes=2, views=2, seed=17)
    crop = recorded_crop(json.loads((DEFAULT_MODEL_DIR / "model.json").read_text()))
    rng = np.random.default_rng(0)
    points, category = [], []
    for frame in BopReader(root, "test"):
        for annotation in frame.meta.objects:
            if annotation.bbox_xyxy is None:
                continue
            result = crop_object(frame.depth_m, frame.meta.intrinsics.matrix(), annotation.bbox_xyxy,
                                 annotation.category, crop, rng)
            if isinstance(result, ObjectPoints):
                points.append(result.points_cam_m)
                category.append(CATEGORIES.index(annotation.category))
    assert len(points) >= 8
    points = torch.from_numpy(np.stack(points))
    repeated = sum(len(p) - len(torch.unique(p, dim=0)) for p in points)
    assert repeated > 0, "no crop repeats a point: the ties this test is about would not be exercised"
    return points, torch.tensor(category)


def _export(tmp_path_factory, export_format):
    out = tmp_path_factory.mktemp(export_format) / "export"
    report = export_checkpoint(DEFAULT_MODEL_DIR, export_format, out)
    assert report.parity.within_tolerance
    return out


@pytest.fixture(scope="module")
def pt2_export(tmp_path_factory):
    return _export(tmp_path_factory, "pt2")


@pytest.fixture(scope="module")
def onnx_export(tmp_path_factory):
    pytest.importorskip("onnxruntime", reason=ORT_MISSING)
    return _export(tmp_path_factory, "onnx")


def _assert_parity(eager, exported, crops):
    points, category = crops
    with torch.no_grad():
        expected = eager(points, category)
    found = parity(expected, exported(points, category))
    assert found.rotation_deg_max <= TOLERANCE_DEG, found.describe()
    assert found.translation_mm_max <= TOLERANCE_MM and found.size_mm_max <= TOLERANCE_MM, found.describe()
    assert found.object_index_equal, "the export took other head points than eager torch"
    averaged_eager = eager.estimate(points, category, draws_per_object=2)
    averaged = exported.estimate(points, category, draws_per_object=2)
    angle = torch.rad2deg(torch.arccos(((torch.einsum("bij,bij->b", averaged.rotation, averaged_eager.rotation)
                                         - 1) / 2).clamp(-1, 1)))
    assert angle.max() <= TOLERANCE_DEG
    assert 1e3 * (averaged.translation_m - averaged_eager.translation_m).norm(dim=-1).max() <= TOLERANCE_MM
    return found


def test_pt2_reproduces_eager_poses_on_rendered_objects(eager, pt2_export, crops):
    found = _assert_parity(eager, load_export(pt2_export), crops)
    assert found.seg_logits_max_abs == 0.0  # the same ops on the same kernels: bit for bit


def test_pt2_runs_on_the_torch_kernels_where_the_native_ones_are_unavailable(eager, pt2_export, crops, monkeypatch):
    # FSNET_NATIVE=0 is a machine without a compiler: the program names the native kernels, its ops run the
    # torch ones, and since both pick the same neighbours (ties included) the poses stay within tolerance.
    from fsnet.shared.model.gcn_ops import native_available

    if not native_available():
        pytest.skip("the native kernels did not build here: there is nothing to fall back from")
    points, category = crops
    with torch.no_grad():
        expected = eager(points, category)  # the native kernels
    exported = load_export(pt2_export)
    monkeypatch.setenv("FSNET_NATIVE", "0")
    assert not native_available()
    found = parity(expected, exported(points, category))
    assert found.rotation_deg_max <= TOLERANCE_DEG, found.describe()
    assert found.translation_mm_max <= TOLERANCE_MM and found.size_mm_max <= TOLERANCE_MM, found.describe()
    assert found.object_index_equal
    assert 0 < found.seg_logits_max_abs < 1e-3  # other kernels, other rounding: not bit for bit any more


def test_onnx_reproduces_eager_poses_on_rendered_objects(eager, onnx_export, crops):
    found = _assert_parity(eager, load_export(onnx_export), crops)
    # Float rounding of other kernels only: before, different neighbours on ties moved logits by up to 1.8.
    assert found.seg_logits_max_abs < 1e-3, found.describe()


def test_sidecar_describes_the_graph(pt2_export, onnx_export):
    import onnxruntime as ort

    checkpoint_json = json.loads((DEFAULT_MODEL_DIR / "model.json").read_text())
    for folder, export_format in ((pt2_export, "pt2"), (onnx_export, "onnx")):
        sidecar = json.loads((folder / "export.json").read_text())
        assert sidecar["export_format"] == export_format and (folder / sidecar["file"]).is_file()
        assert sidecar["preset"] == checkpoint_json["preset"] and sidecar["categories"] == list(CATEGORIES)
        assert sidecar["representation"] == checkpoint_json["config"]["rotation"]
        assert sidecar["crop"]["n_points"] == sidecar["n_points"] == 512
        assert [s["name"] for s in sidecar["inputs"]] == list(INPUT_NAMES)
        assert [s["name"] for s in sidecar["outputs"]] == list(OUTPUT_NAMES)
        assert sidecar["inputs"][0] == {"name": "points", "shape": ["batch", 512, 3], "dtype": "float32"}
        assert sidecar["model"] == checkpoint_json
    session = ort.InferenceSession(str(onnx_export / "model.onnx"), providers=["CPUExecutionProvider"])
    onnx_types = {"tensor(float)": "float32", "tensor(int64)": "int64", "tensor(bool)": "bool"}
    declared = {s["name"]: s for s in json.loads((onnx_export / "export.json").read_text())["inputs"]
                + json.loads((onnx_export / "export.json").read_text())["outputs"]}
    for value in (*session.get_inputs(), *session.get_outputs()):
        assert value.shape == declared[value.name]["shape"], value.name
        assert onnx_types[value.type] == declared[value.name]["dtype"], value.name


def test_a_replaced_model_file_is_refused(pt2_export, tmp_path):
    copy = tmp_path / "copy"
    copy.mkdir()
    (copy / "export.json").write_bytes((pt2_export / "export.json").read_bytes())
    (copy / "model.pt2").write_bytes((pt2_export / "model.pt2").read_bytes()[:-10])
    with pytest.raises(ExportFileError, match="SHA-256"):
        load_export(copy)
    (copy / "model.pt2").unlink()
    with pytest.raises(ExportFileError, match="model.pt2 is missing"):
        load_export(copy)
    with pytest.raises(ExportFileError, match="not an exported model"):
        load_export(tmp_path)


def test_bad_checkpoint_or_folder_is_refused_before_anything_is_written(tmp_path):
    with pytest.raises(ExportError, match="is not a checkpoint"):
        export_checkpoint(tmp_path, "pt2", tmp_path / "out")
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("keep me")
    with pytest.raises(ExportError, match="holds other files"):
        export_checkpoint(DEFAULT_MODEL_DIR, "pt2", busy)
    assert sorted(p.name for p in busy.iterdir()) == ["notes.txt"]
    assert not (tmp_path / "out").exists()


def test_onnx_without_the_export_extra_is_refused_before_anything_is_written(tmp_path, monkeypatch):
    import importlib.util

    from fsnet.shared.export.onnx import MissingExtraError

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "onnxruntime" else real(name, *a))
    with pytest.raises(MissingExtraError, match=r"onnxruntime is not installed.*\[export\]"):
        export_checkpoint(DEFAULT_MODEL_DIR, "onnx", tmp_path / "out")
    assert not (tmp_path / "out").exists()
