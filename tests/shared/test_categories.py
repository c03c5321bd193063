"""The category registry: a toy category registered here, in the test only, gets procedural shapes,
renders in whole frames through the real sampler and EGL renderer with labels that agree with the
pixels, and is deformed by the box cage with exact labels; registering it (a spec, a shape family, a
cage rule) is the only step (docs/shapes.md, "Adding a category")."""

from __future__ import annotations

import numpy as np
import pytest

from fsnet.shared.augment import CageRule, DeformConfig
from fsnet.shared.augment.cage_rules import CAGE_RULES, register_cage_rule
from fsnet.shared.categories import (
    CATEGORIES,
    CATEGORY_SPECS,
    CategorySpec,
    UnknownCategoryError,
    category_index,
    check_category,
    is_symmetric,
    mean_size_m,
    register_category,
)
from fsnet.shared.messages import ObjectAnnotation
from fsnet.shared.render import FrameRenderer, FrameSeeds, PyrenderBackend, SceneConfig, SceneSampler
from fsnet.shared.shapes import SHAPE_FAMILIES, ShapeSource, make_procedural_shape, register_shape_family
from fsnet.shared.shapes.solids import extrude_convex, rectangle
from tests.shared.test_augment_cage import assert_tight_box, deform, posed_batch
from tests.shared.test_render_frames import INTR, check_labels_against_pixels

BOX_SIZE_M = (0.12, 0.08, 0.10)


@pytest.fixture
def box():
    """A toy category: cuboids around a mean size, no symmetry, every face of the cage free to move."""
    register_category(CategorySpec("box", symmetric_about_y=False, mean_size_m=BOX_SIZE_M))

    @register_shape_family("box")
    def cuboid(rng: np.random.Generator):
        x, y, z = np.asarray(BOX_SIZE_M) * rng.uniform(0.8, 1.2, size=3)
        return [extrude_convex(rectangle(z, x), -y / 2, y / 2, "y")], []

    register_cage_rule("box", CageRule(face_move=(0.05,) * 6))
    yield "box"
    for registry in (CAGE_RULES, SHAPE_FAMILIES, CATEGORY_SPECS):
        del registry["box"]


def test_a_registered_category_is_known_by_name_but_not_to_the_shipped_set(box):
    assert check_category(box) == box and category_index(box) == len(CATEGORIES)
    assert not is_symmetric(box, handle_visible=True) and not is_symmetric(box, handle_visible=False)
    np.testing.assert_array_equal(mean_size_m(box), BOX_SIZE_M)
    assert box not in CATEGORIES  # the message schemas' enum and the shipped model keep the six
    ObjectAnnotation(instance_id=1, category=box, mesh_id="procedural/box/000000", rotation=np.eye(3).tolist(),
                     translation_m=[0.0, 0.0, 0.8], size_m=list(BOX_SIZE_M), bbox_xyxy=None,
                     visible_fraction=0.0, visible_pixels=0)
    with pytest.raises(UnknownCategoryError, match="sphere"):
        check_category("sphere")


def test_its_procedural_shapes_are_deterministic_cuboids_in_the_canonical_frame(box):
    a, b = make_procedural_shape(box, 4), make_procedural_shape(box, 4)
    assert a.mesh_id == "procedural/box/000004" and a.category == box and a.handle_faces is None
    assert np.array_equal(a.mesh.vertices, b.mesh.vertices)
    assert a.mesh.is_watertight and a.mesh.volume > 0
    np.testing.assert_allclose(a.mesh.bounds, [-a.size_m / 2, a.size_m / 2], atol=1e-12)
    np.testing.assert_allclose(a.mesh.volume, np.prod(a.size_m), rtol=1e-9)
    assert not np.allclose(make_procedural_shape(box, 5).size_m, a.size_m)


def test_it_renders_in_whole_frames_with_labels_that_agree_with_the_pixels(box):
    shapes = ShapeSource([box], split="train", instances_per_category=20)
    sampler = SceneSampler(SceneConfig(objects=(2, 3), distractors=(0, 1)), [box], shapes.pick)
    backend = PyrenderBackend(INTR.width, INTR.height)
    try:
        renderer = FrameRenderer(sampler, INTR, FrameSeeds(0, 0), views_per_scene=2, backend=backend)
        frames = [renderer.render(scene, 0, stamp_ns=0).frame for scene in range(2)]
    finally:
        backend.close()
    objects = [o for frame in frames for o in frame.meta.objects]
    assert {o.category for o in objects} == {box}
    assert all(o.mesh_id.startswith("procedural/box/") and o.handle_visible is None for o in objects)
    for o in objects:
        np.testing.assert_allclose(o.size_m, make_procedural_shape(box, int(o.mesh_id[-6:])).size_m)
    for frame in frames:
        check_labels_against_pixels(frame)
    assert sum(o.visible_pixels > 0 for o in objects) >= 2, "the camera looks at the boxes"


def test_the_cage_deforms_its_points_with_exact_labels(box):
    shape = make_procedural_shape(box, 0)
    unit_points = np.asarray(shape.mesh.vertices) / shape.size_m  # tight box: the unit box
    batch = posed_batch(box, unit_points, 32, np.random.default_rng(0))
    assert bool((batch["category"] == category_index(box)).all())
    _, points, translation, size = deform(batch, seed=0, config=DeformConfig(probability=1.0))
    assert_tight_box(points, batch["seg"], batch["rotation"], translation, size)
    ratio = size / batch["size_m"]
    assert bool(((ratio - 1).abs().amax(1) > 1e-3).all())  # every box really changed
    assert bool(((ratio[:, 0] - ratio[:, 2]).abs() > 1e-3).any())  # x and z are not tied


def test_a_category_registered_alone_is_refused_where_its_shape_or_rule_is_missing():
    register_category(CategorySpec("half", symmetric_about_y=True, mean_size_m=BOX_SIZE_M))
    try:
        with pytest.raises(ValueError, match="'half' has no procedural shape family"):
            make_procedural_shape("half", 0)
        with pytest.raises(ValueError, match=r"lack categories \['half'\]"):
            DeformConfig()
    finally:
        del CATEGORY_SPECS["half"]
