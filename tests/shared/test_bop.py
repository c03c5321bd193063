"""BOP writer and reader: round trip of rendered scenes, resume, atomicity, public datasets, contact sheet."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from fsnet.shared.bop import BopReader, ObjectMapping, layout, load_category_map, read_bop_frames
from fsnet.shared.bop.dataset import write_dataset
from fsnet.shared.bop.files import write_bop_json, write_png_atomic
from fsnet.shared.bop.writer import DATASET_MARKER, BopWriter, DatasetFolderError, DatasetMismatchError
from fsnet.shared.categories import CATEGORIES
from fsnet.shared.geometry import box_corners_cam, quaternion_xyzw_to_matrix
from fsnet.shared.messages import REAL275_INTRINSICS
from fsnet.shared.render import (
    DepthNoiseConfig,
    FrameRenderer,
    FrameSeeds,
    PyrenderBackend,
    SceneConfig,
    SceneSampler,
    contact_sheet,
    scaled_intrinsics,
)
from fsnet.shared.shapes import ShapeSource

INTR = scaled_intrinsics(REAL275_INTRINSICS, 160, 120)
GENERATION = {"seed": 1, "note": "test"}


@pytest.fixture(scope="module")
def backend():
    b = PyrenderBackend(INTR.width, INTR.height)
    yield b
    b.close()


def make_renderer(backend, seed=1):
    shapes = ShapeSource(CATEGORIES, split="test", instances_per_category=30)
    sampler = SceneSampler(SceneConfig(objects=(2, 4)), CATEGORIES, shapes.pick)
    return FrameRenderer(sampler, INTR, FrameSeeds(seed), views_per_scene=2, noise=DepthNoiseConfig(),
                         backend=backend)


@pytest.fixture(scope="module")
def written(backend, tmp_path_factory):
    """A 2-scene x 2-frame dataset, and the frames as rendered (before the round trip)."""
    root = tmp_path_factory.mktemp("bop")
    renderer = make_renderer(backend)
    writer = BopWriter(root, "test", GENERATION, INTR)
    report = write_dataset(renderer, writer, scenes=2, frames_per_scene=2)
    rendered = [renderer.render(s, v, seq=2 * s + v) for s in range(2) for v in range(2)]
    return root, report, rendered


def test_round_trip_gives_back_the_rendered_frames(written):
    root, report, rendered = written
    assert (report.written, report.skipped, report.frames) == (2, 0, 4)
    reader = BopReader(root, "test")
    assert len(reader) == 4
    for got, view in zip(reader, rendered, strict=True):
        want = view.frame
        assert np.array_equal(got.rgb, want.rgb)
        assert np.array_equal(got.mask, want.mask)
        assert got.meta.depth_scale_m == pytest.approx(1e-4)
        assert np.abs(got.depth_m - want.depth_m).max() <= 0.5e-4 + 1e-7  # half a 0.1 mm step
        assert got.meta.intrinsics == want.meta.intrinsics
        assert len(got.meta.objects) == len(want.meta.objects)
        for a, b in zip(got.meta.objects, want.meta.objects, strict=True):
            fields = ("instance_id", "category", "mesh_id", "bbox_xyxy", "visible_pixels", "handle_visible")
            assert [getattr(a, k) for k in fields] == [getattr(b, k) for k in fields]
            np.testing.assert_allclose(a.rotation, b.rotation, atol=1e-12)
            np.testing.assert_allclose(a.translation_m, b.translation_m, atol=1e-9)
            np.testing.assert_allclose(a.size_m, b.size_m, atol=1e-12)
            assert a.visible_fraction == pytest.approx(b.visible_fraction, abs=1e-12)


def test_bop_files_follow_the_format(written):
    root, _, rendered = written
    info = json.loads((root / "models" / "models_info.json").read_text())
    ids = json.loads((root / "models" / "fsnet_models.json").read_text())
    scene = layout.scene_dir(root, "test", 0)
    gt = json.loads((scene / "scene_gt.json").read_text())
    gt_info = json.loads((scene / "scene_gt_info.json").read_text())
    camera = json.loads((scene / "scene_camera.json").read_text())
    frame, view = rendered[0].frame, rendered[0]
    assert camera["0"]["depth_scale"] == 0.1
    np.testing.assert_allclose(np.reshape(camera["0"]["cam_K"], (3, 3)), INTR.matrix())
    T_cam_from_world = np.eye(4)
    T_cam_from_world[:3, :3] = np.reshape(camera["0"]["cam_R_w2c"], (3, 3))
    T_cam_from_world[:3, 3] = np.asarray(camera["0"]["cam_t_w2c"]) / 1000
    np.testing.assert_allclose(T_cam_from_world @ view.T_world_from_cam, np.eye(4), atol=1e-9)
    for gt_id, (entry, meta, obj) in enumerate(zip(gt["0"], gt_info["0"], frame.meta.objects, strict=True)):
        model = info[str(entry["obj_id"])]
        assert ids[obj.mesh_id] == entry["obj_id"]
        np.testing.assert_allclose([model["size_x"], model["size_y"], model["size_z"]],
                                   np.multiply(obj.size_m, 1000), rtol=1e-9)
        assert model["diameter"] >= max(model["size_x"], model["size_y"], model["size_z"])
        assert ("symmetries_continuous" in model) == (obj.category in ("bottle", "bowl", "can"))
        np.testing.assert_allclose(entry["cam_t_m2c"], np.multiply(obj.translation_m, 1000))
        visib = np.asarray(Image.open(layout.mask_path(scene, 0, gt_id, visible=True))) > 0
        full = np.asarray(Image.open(layout.mask_path(scene, 0, gt_id, visible=False))) > 0
        assert not np.any(visib & ~full), "visible pixels are a subset of the object's silhouette"
        assert meta["px_count_visib"] == visib.sum() == obj.visible_pixels
        assert meta["px_count_all"] >= full.sum() >= visib.sum()
        if visib.any():
            x, y, w, h = meta["bbox_visib"]
            assert [x, y, x + w, y + h] == obj.bbox_xyxy
        all_px = meta["px_count_all"]
        assert meta["visib_fract"] == pytest.approx(visib.sum() / all_px if all_px else 0)
    depth = np.asarray(Image.open(layout.depth_path(scene, 0)))
    assert depth.dtype == np.uint16


def test_resume_skips_complete_scenes_and_redoes_an_interrupted_one(backend, tmp_path):
    renderer = make_renderer(backend)
    write_dataset(renderer, BopWriter(tmp_path, "test", GENERATION, INTR), scenes=2, frames_per_scene=1)
    scene0 = layout.scene_dir(tmp_path, "test", 0)
    stamp = (scene0 / "rgb" / "000000.png").stat().st_mtime_ns
    # Interrupt scene 2 after its first frame: it must not look complete.
    writer = BopWriter(tmp_path, "test", GENERATION, INTR)

    def interrupted():
        yield renderer.render(2, 0)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        writer.write_scene(2, renderer.scene(2), interrupted())
    assert not layout.is_complete(layout.scene_dir(tmp_path, "test", 2))
    assert len(BopReader(tmp_path, "test")) == 2, "the reader ignores the incomplete scene"
    writer = BopWriter(tmp_path, "test", GENERATION, INTR)
    report = write_dataset(renderer, writer, scenes=3, frames_per_scene=1)
    assert (report.skipped, report.written) == (2, 1)
    assert (scene0 / "rgb" / "000000.png").stat().st_mtime_ns == stamp, "finished scenes are not rewritten"
    assert len(BopReader(tmp_path, "test")) == 3
    assert not list(tmp_path.rglob(".*.tmp-*")), "no temporary files left behind"


def test_other_settings_into_the_same_split_are_refused(tmp_path):
    BopWriter(tmp_path, "train", {"seed": 1, "categories": ["mug"]}, INTR)
    with pytest.raises(DatasetMismatchError, match="seed"):
        BopWriter(tmp_path, "train", {"seed": 2, "categories": ["mug"]}, INTR)
    BopWriter(tmp_path, "test", {"seed": 2, "categories": ["mug"]}, INTR)  # another split is independent


def test_a_split_recorded_before_a_setting_existed_resumes_at_its_default(tmp_path):
    BopWriter(tmp_path, "train", {"seed": 1}, INTR)  # written by code without "lying"
    defaults = {"seed": 0, "lying": 0.0}
    BopWriter(tmp_path, "train", {"seed": 1, "lying": 0.0}, INTR, generation_defaults=defaults)
    with pytest.raises(DatasetMismatchError, match=r"\(lying differ\)"):
        BopWriter(tmp_path, "train", {"seed": 1, "lying": 0.5}, INTR, generation_defaults=defaults)
    with pytest.raises(DatasetMismatchError, match=r"\(seed differ\)"):  # a recorded setting still counts
        BopWriter(tmp_path, "train", {"seed": 0, "lying": 0.0}, INTR, generation_defaults=defaults)


def test_the_writer_works_only_in_a_folder_of_its_own(tmp_path):
    foreign = tmp_path / "foreign"
    (foreign / "test" / "000000").mkdir(parents=True)  # what a resume would delete as an incomplete scene
    with pytest.raises(DatasetFolderError, match="not a dataset written by fsnet"):
        BopWriter(foreign, "test", GENERATION, INTR)
    assert sorted(p.relative_to(foreign).as_posix() for p in foreign.rglob("*")) == ["test", "test/000000"]
    ours = tmp_path / "ours"
    BopWriter(ours, "test", GENERATION, INTR)
    assert (ours / DATASET_MARKER).is_file()
    BopWriter(ours, "train", GENERATION, INTR)  # its marker makes it ours: another split, or a resume


def test_reader_finds_splits_from_the_root_or_a_split_folder(written):
    root, _, _ = written
    assert len(list(read_bop_frames(root))) == 4
    assert len(list(read_bop_frames(root / "test"))) == 4
    with pytest.raises(FileNotFoundError, match="nope"):
        BopReader(root, "nope")


def write_public_dataset(root, R_m2c, t_m2c_mm, model_min_mm, model_size_mm):
    """A one-image BOP dataset as a public one would have it: no fsnet sidecar, Z-up model frame."""
    scene = layout.scene_dir(root, "test", 1)
    for sub in ("rgb", "depth", "mask_visib"):
        (scene / sub).mkdir(parents=True)
    (root / "models").mkdir(parents=True)
    write_bop_json(root / "models" / "models_info.json", {"7": {
        "diameter": 100.0, "min_x": model_min_mm[0], "min_y": model_min_mm[1], "min_z": model_min_mm[2],
        "size_x": model_size_mm[0], "size_y": model_size_mm[1], "size_z": model_size_mm[2]}})
    write_bop_json(scene / "scene_camera.json", {"0": {"cam_K": INTR.matrix().reshape(-1).tolist(),
                                                          "depth_scale": 1.0}})
    write_bop_json(scene / "scene_gt_info.json", {"0": [{"visib_fract": 0.75}, {"visib_fract": 1.0}]})
    write_bop_json(scene / "scene_gt.json", {"0": [
        {"obj_id": 7, "cam_R_m2c": R_m2c.reshape(-1).tolist(), "cam_t_m2c": list(t_m2c_mm)},
        {"obj_id": 9, "cam_R_m2c": np.eye(3).reshape(-1).tolist(), "cam_t_m2c": [0, 0, 800]}]})
    write_png_atomic(scene / "rgb" / "000000.png", np.full((INTR.height, INTR.width, 3), 90, np.uint8))
    write_png_atomic(scene / "depth" / "000000.png", np.full((INTR.height, INTR.width), 700, np.uint16))
    visible = np.zeros((INTR.height, INTR.width), np.uint8)
    visible[40:60, 70:95] = 255
    write_png_atomic(layout.mask_path(scene, 0, 0, visible=True), visible)
    write_png_atomic(layout.mask_path(scene, 0, 1, visible=True), np.zeros_like(visible))


def test_public_dataset_with_a_category_map(tmp_path):
    rng = np.random.default_rng(0)
    R_m2c = quaternion_xyzw_to_matrix(rng.normal(size=4))
    t_mm, model_min, model_size = np.array([20.0, -10.0, 700.0]), np.array([-30.0, -40.0, 0.0]), np.array(
        [60.0, 80.0, 120.0])
    write_public_dataset(tmp_path, R_m2c, t_mm, model_min, model_size)
    with pytest.raises(ValueError, match="category map"):
        BopReader(tmp_path, "test")
    # Z-up model: model +Z is canonical +Y, model +Y is canonical -Z, model +X stays +X.
    R_canonical_from_model = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])
    (frame,) = BopReader(tmp_path, "test", {7: ObjectMapping("can", R_canonical_from_model)})
    (obj,) = frame.meta.objects  # obj_id 9 is not in the map: left out
    assert obj.category == "can" and obj.mesh_id == "bop/obj_000007"
    np.testing.assert_allclose(obj.size_m, [0.06, 0.12, 0.08])
    # The canonical box, placed by our annotation, is the model's box placed by the BOP pose.
    corners_model_mm = model_min + model_size * np.array([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)])
    expected = (corners_model_mm @ R_m2c.T + t_mm) / 1000
    ours = box_corners_cam(obj.rotation_matrix(), np.asarray(obj.translation_m), np.asarray(obj.size_m))
    assert {tuple(np.round(c, 9)) for c in ours} == {tuple(np.round(c, 9)) for c in expected}
    assert obj.visible_fraction == 0.75 and obj.visible_pixels == 20 * 25
    assert obj.bbox_xyxy == [70, 40, 95, 60]
    assert frame.meta.depth_scale_m == 0.001 and frame.depth_m[0, 0] == pytest.approx(0.7)
    assert np.count_nonzero(frame.mask == 1) == 500 and frame.mask.max() == 1


def test_category_map_file_errors_name_the_entry(tmp_path):
    path = tmp_path / "map.json"
    path.write_text(json.dumps({"1": "mug",
                                "2": {"category": "can", "R_canonical_from_model": np.eye(3).tolist()}}))
    assert set(load_category_map(path)) == {1, 2}
    path.write_text(json.dumps({"3": "spoon"}))
    with pytest.raises(ValueError, match="'3'.*spoon"):
        load_category_map(path)
    path.write_text(json.dumps({"4": {"category": "can", "R_canonical_from_model": [[0.5, 0, 0], [0, 1, 0],
                                                                                    [0, 0, 1]]}}))
    with pytest.raises(ValueError, match="'4'.*permutation"):
        load_category_map(path)


def test_contact_sheet_draws_masks_and_boxes(written):
    root, _, rendered = written
    frames = list(BopReader(root, "test"))
    sheet = contact_sheet(frames, columns=2, tile_width=160)
    assert sheet.shape == (2 * INTR.height, 2 * INTR.width, 3) and sheet.dtype == np.uint8
    plain = np.concatenate([np.concatenate([f.rgb for f in frames[i:i + 2]], axis=1) for i in (0, 2)], axis=0)
    changed = np.any(sheet != plain, axis=-1)
    masks = np.concatenate([np.concatenate([f.mask for f in frames[i:i + 2]], axis=1) for i in (0, 2)],
                           axis=0)
    assert changed[masks > 0].mean() > 0.9, "visible masks are tinted"
    assert changed[masks == 0].mean() > 0.002, "box edges and labels are drawn"
