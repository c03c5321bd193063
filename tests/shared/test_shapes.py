"""Procedural shapes, user meshes and the train/test instance split (shared/shapes)."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest
import trimesh

from fsnet.shared.categories import CATEGORIES, category_index, mean_size_m
from fsnet.shared.shapes import (
    ShapeSource,
    UserMeshError,
    instance_seed,
    load_user_shapes,
    make_procedural_shape,
    seed_split,
)
from fsnet.shared.shapes.bottle import bottle_profile, sample_bottle_params
from fsnet.shared.shapes.bowl import sample_bowl_params
from fsnet.shared.shapes.camera import MAX_LENS_REACH_M, named_camera_parts, sample_camera_params
from fsnet.shared.shapes.camera import STYLES as CAMERA_STYLES
from fsnet.shared.shapes.can import can_profile, sample_can_params
from fsnet.shared.shapes.laptop import named_laptop_parts, sample_laptop_params
from fsnet.shared.shapes.mug import BODY_STYLES as MUG_BODY_STYLES
from fsnet.shared.shapes.mug import HANDLE_STYLES as MUG_HANDLE_STYLES
from fsnet.shared.shapes.mug import sample_mug_params
from fsnet.shared.shapes.vessel import vessel_profile

SEEDS = range(40)

#: Extents (x, y, z) of real objects of each category, metres: a wide band around what shops sell
#: (docs/shapes.md gives the products): a closed laptop is 1-4 cm tall, one opened to 150 deg nearly
#: twice its depth long; an espresso cup is 5-6.5 cm across and tall.
REALISTIC_SIZE_M = {
    "bottle": ((0.04, 0.12, 0.04), (0.13, 0.36, 0.13)),
    "bowl": ((0.08, 0.025, 0.08), (0.27, 0.17, 0.27)),
    "camera": ((0.07, 0.045, 0.035), (0.18, 0.16, 0.26)),
    "can": ((0.045, 0.045, 0.045), (0.115, 0.22, 0.115)),
    "laptop": ((0.25, 0.01, 0.15), (0.42, 0.36, 0.58)),
    "mug": ((0.065, 0.045, 0.05), (0.19, 0.14, 0.125)),
}


@functools.cache
def shape(category: str, seed: int):
    return make_procedural_shape(category, seed)


def shapes_of(category: str):
    return [shape(category, s) for s in SEEDS]


# --- every family: frame, box, validity -------------------------------------------------------


@pytest.mark.parametrize("category", CATEGORIES)
def test_box_is_centred_and_size_is_the_tight_extent(category: str) -> None:
    for s in shapes_of(category):
        v = s.mesh.vertices
        assert v.dtype == np.float64 and s.size_m.dtype == np.float64
        lo, hi = v.min(axis=0), v.max(axis=0)
        np.testing.assert_allclose((lo + hi) / 2.0, 0.0, atol=1e-12, err_msg=s.mesh_id)
        np.testing.assert_allclose(s.size_m, hi - lo, rtol=0, atol=1e-15, err_msg=s.mesh_id)
        low, high = REALISTIC_SIZE_M[category]
        assert np.all(s.size_m >= low) and np.all(s.size_m <= high), (s.mesh_id, s.size_m)


@pytest.mark.parametrize("category", CATEGORIES)
def test_sizes_vary_around_the_category_mean(category: str) -> None:
    sizes = np.array([s.size_m for s in shapes_of(category)])
    mean = mean_size_m(category)
    diag_ratio = np.linalg.norm(sizes.mean(axis=0)) / np.linalg.norm(mean)
    assert 0.8 < diag_ratio < 1.25, diag_ratio
    assert np.all(sizes.mean(axis=0) / mean > 1 / 1.6) and np.all(sizes.mean(axis=0) / mean < 1.6)
    # Real variety: every extent spreads over at least a fifth of its mean.
    assert np.all(np.ptp(sizes, axis=0) > 0.2 * sizes.mean(axis=0)), np.ptp(sizes, axis=0)


@pytest.mark.parametrize("category", CATEGORIES)
def test_every_part_is_closed_and_wound_outward(category: str) -> None:
    for s in shapes_of(category):
        mesh = s.mesh
        assert mesh.is_winding_consistent and mesh.is_watertight, s.mesh_id
        for part in mesh.split(only_watertight=False):
            assert part.is_watertight and part.is_winding_consistent, s.mesh_id
            # Consistent winding plus positive signed volume: the normals point out of the part.
            assert part.volume > 0.0, (s.mesh_id, part.volume)


@pytest.mark.parametrize("category", CATEGORIES)
def test_faces_are_not_degenerate_and_counts_stay_moderate(category: str) -> None:
    for s in shapes_of(category):
        tri = s.mesh.triangles
        edges = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2)
        assert edges.min() > 1e-6, s.mesh_id
        # Triangle height over the longest edge: no needle or collapsed triangles.
        assert (2 * s.mesh.area_faces / edges.max(axis=1)).min() > 1e-7, s.mesh_id
        assert len(s.mesh.faces) <= 5000, (s.mesh_id, len(s.mesh.faces))


@pytest.mark.parametrize("category", CATEGORIES)
def test_generation_is_deterministic_and_seeds_differ(category: str) -> None:
    a, b = make_procedural_shape(category, 7), make_procedural_shape(category, 7)
    assert a.mesh.vertices.tobytes() == b.mesh.vertices.tobytes()
    assert a.mesh.faces.tobytes() == b.mesh.faces.tobytes()
    assert a.mesh_id == b.mesh_id == f"procedural/{category}/000007"
    c = make_procedural_shape(category, 8)
    assert not np.array_equal(a.size_m, c.size_m)


@pytest.mark.parametrize("category, style_of", [
    ("camera", lambda rng: sample_camera_params(rng).style),
    ("laptop", lambda rng: int(np.degrees(sample_laptop_params(rng).opening_rad) // 45)),
    ("mug", lambda rng: (sample_mug_params(rng).style, sample_mug_params(rng).handle_style)),
], ids=["camera", "laptop", "mug"])
def test_every_style_is_deterministic_and_within_the_face_budget(category: str, style_of) -> None:
    first: dict = {}
    faces = []
    for seed in range(300):
        faces.append(len(shape(category, seed).mesh.faces) if seed < 120 else 0)
        first.setdefault(style_of(np.random.default_rng([category_index(category), seed])), seed)
    assert max(faces) <= 4000, max(faces)
    for seed in first.values():
        a, b = make_procedural_shape(category, seed), make_procedural_shape(category, seed)
        assert a.mesh.vertices.tobytes() == b.mesh.vertices.tobytes()
        assert a.mesh.faces.tobytes() == b.mesh.faces.tobytes()
        assert len(a.mesh.faces) <= 4000


def test_categories_draw_from_distinct_streams() -> None:
    # Same seed, different family: the bowl's and the mug's rim radii must not coincide.
    bowl, mug = sample_bowl_params(np.random.default_rng([1, 3])), sample_mug_params(np.random.default_rng([5, 3]))
    assert bowl.rim_radius_m != mug.body.rim_radius_m
    assert make_procedural_shape("bowl", 3).mesh_id != make_procedural_shape("mug", 3).mesh_id


def test_bad_procedural_input_is_named() -> None:
    with pytest.raises(ValueError, match="spoon"):
        make_procedural_shape("spoon", 0)
    with pytest.raises(ValueError, match="-1"):
        make_procedural_shape("mug", -1)


# --- revolution families ----------------------------------------------------------------------


def _cross2(u: np.ndarray, w: np.ndarray) -> float:
    return float(u[0] * w[1] - u[1] * w[0])


def _segments_cross(profile: np.ndarray) -> bool:
    """Whether any two non-adjacent segments of an open polyline cross (naive O(P^2) reference)."""
    p, q = profile[:-1], profile[1:]
    n = len(p)
    for i in range(n):
        for j in range(i + 2, n):
            a, b, c, d = p[i], q[i], p[j], q[j]
            if (_cross2(b - a, c - a) * _cross2(b - a, d - a) < 0
                    and _cross2(d - c, a - c) * _cross2(d - c, b - c) < 0):
                return True
    return False


@pytest.mark.parametrize("profile_of", [
    lambda rng: bottle_profile(sample_bottle_params(rng)),
    lambda rng: can_profile(sample_can_params(rng)),
    lambda rng: vessel_profile(sample_bowl_params(rng)).profile_ry,
    lambda rng: vessel_profile(sample_mug_params(rng).body).profile_ry,
], ids=["bottle", "can", "bowl", "mug"])
def test_revolution_profiles_never_cross_themselves(profile_of) -> None:
    for k in range(30):
        profile = profile_of(np.random.default_rng(1000 + k))
        assert profile[0, 0] == 0.0 and profile[-1, 0] == 0.0
        assert not _segments_cross(profile), k


def _axis_poles(mesh: trimesh.Trimesh, axis_x: float) -> np.ndarray:
    """Heights of the vertices that lie on a vertical axis at x = axis_x, z = 0."""
    v = mesh.vertices
    on_axis = np.hypot(v[:, 0] - axis_x, v[:, 2]) < 1e-9
    return np.sort(v[on_axis, 1])


@pytest.mark.parametrize("category", ["bottle", "bowl", "can"])
def test_symmetric_families_are_round_about_y(category: str) -> None:
    for s in shapes_of(category):
        v = s.mesh.vertices
        assert s.size_m[0] == pytest.approx(s.size_m[2], abs=1e-12)
        # A quarter turn about Y maps the vertex set onto itself (a surface of revolution).
        turned = np.column_stack([v[:, 2], v[:, 1], -v[:, 0]])
        key = lambda a: np.unique(np.round(a, 9) + 0.0, axis=0)  # noqa: E731  (+0.0 folds -0 into 0)
        np.testing.assert_array_equal(key(turned), key(v), err_msg=s.mesh_id)


@pytest.mark.parametrize("category", ["bowl", "mug"])
def test_open_vessels_have_a_deep_cavity_under_the_rim(category: str) -> None:
    for s in shapes_of(category):
        body = _body_vertices(s)
        axis_x = (body[:, 0].min() + body[:, 0].max()) / 2.0
        poles = _axis_poles(s.mesh, axis_x)
        top = s.mesh.vertices[:, 1].max()
        # Two poles: under the foot and the inner bottom; the inner bottom is far below the rim.
        assert len(poles) == 2, s.mesh_id
        assert top - poles[1] > 0.5 * s.size_m[1], s.mesh_id


@pytest.mark.parametrize("category", ["bottle", "can"])
def test_closed_vessels_are_closed_at_the_top(category: str) -> None:
    for s in shapes_of(category):
        poles = _axis_poles(s.mesh, 0.0)
        top = s.mesh.vertices[:, 1].max()
        assert len(poles) == 2 and top - poles[1] < 0.008, s.mesh_id


# --- mug handle --------------------------------------------------------------------------------


def _body_vertices(s) -> np.ndarray:
    if s.handle_faces is None:
        return s.mesh.vertices
    return s.mesh.vertices[np.unique(s.mesh.faces[~s.handle_faces])]


def _body_profile(s) -> tuple[float, np.ndarray]:
    """The mug body's axis x and its revolution profile read back from the mesh (the theta = 0 column)."""
    body = _body_vertices(s)
    axis_x = (body[:, 0].min() + body[:, 0].max()) / 2.0
    used = np.unique(s.mesh.faces[~s.handle_faces])
    column = used[(np.abs(s.mesh.vertices[used, 2]) < 1e-12) & (s.mesh.vertices[used, 0] > axis_x + 1e-9)]
    return axis_x, np.column_stack([s.mesh.vertices[column, 0] - axis_x, s.mesh.vertices[column, 1]])


def test_mug_handle_faces_mark_a_handle_on_the_plus_x_side() -> None:
    for s in shapes_of("mug"):
        hf = s.handle_faces
        assert hf is not None and hf.dtype == bool and hf.shape == (len(s.mesh.faces),)
        assert 0 < hf.sum() < len(hf)
        handle = s.mesh.vertices[np.unique(s.mesh.faces[hf])]
        body = _body_vertices(s)
        axis_x = (body[:, 0].min() + body[:, 0].max()) / 2.0
        assert axis_x < 0.0, s.mesh_id  # the box includes the handle, so the body sits toward -X
        assert handle[:, 0].max() == s.mesh.vertices[:, 0].max()
        assert handle[:, 0].max() > body[:, 0].max() + 0.015
        assert handle[:, 0].min() > axis_x + 0.5 * (body[:, 0].max() - axis_x)
        # The handle lies in the X-Y plane: symmetric about z = 0.
        assert handle[:, 2].max() == pytest.approx(-handle[:, 2].min(), abs=1e-12)
        assert handle[:, 1].min() > body[:, 1].min() and handle[:, 1].max() < body[:, 1].max()


def test_mug_handle_never_pokes_into_the_cavity() -> None:
    for s in shapes_of("mug"):
        axis_x, profile = _body_profile(s)
        rim = int(np.argmax(profile[:, 1]))
        inner = profile[rim:][::-1]  # inner wall, bottom to top
        handle = s.mesh.vertices[np.unique(s.mesh.faces[s.handle_faces])]
        rho = np.hypot(handle[:, 0] - axis_x, handle[:, 2])
        in_height = (handle[:, 1] > inner[0, 1]) & (handle[:, 1] < inner[-1, 1])
        r_in = np.interp(handle[:, 1], inner[:, 1], inner[:, 0])
        assert np.all(rho[in_height] > r_in[in_height]), s.mesh_id
        # Both ends are sunk into the wall: some handle vertices lie inside the outer wall.
        outer = profile[: rim + 1]
        r_out = np.interp(handle[:, 1], outer[:, 1], outer[:, 0])
        assert np.sum(rho < r_out) >= 2 * 12, s.mesh_id


def _mug_seeds_by_style(count: int = 4) -> dict[str, list[int]]:
    """The first ``count`` seeds of each body and handle style."""
    found: dict[str, list[int]] = {}
    for seed in range(600):
        p = sample_mug_params(np.random.default_rng([category_index("mug"), seed]))
        for name in (p.style, "handle:" + p.handle_style):
            if len(found.setdefault(name, [])) < count:
                found[name].append(seed)
    return found


def test_mug_styles_keep_the_handle_on_plus_x_and_the_body_shapes_they_name() -> None:
    by_style = _mug_seeds_by_style()
    assert set(by_style) == set(MUG_BODY_STYLES) | {"handle:" + h for h in MUG_HANDLE_STYLES}, set(by_style)
    for seeds in by_style.values():
        for seed in seeds:
            p, s = sample_mug_params(np.random.default_rng([category_index("mug"), seed])), shape("mug", seed)
            assert s.mesh.is_watertight and all(part.volume > 0 for part in s.mesh.split(only_watertight=False))
            hf = s.handle_faces
            handle = s.mesh.vertices[np.unique(s.mesh.faces[hf])]
            body = _body_vertices(s)
            axis_x = (body[:, 0].min() + body[:, 0].max()) / 2.0
            # The handle is the +X extreme, standing out of the wall by about its style's reach.
            assert handle[:, 0].max() == s.mesh.vertices[:, 0].max() and axis_x < 0.0, s.mesh_id
            reach = handle[:, 0].max() - body[:, 0].max()
            low, high = MUG_HANDLE_STYLES[p.handle_style]["reach"]
            assert low - 0.003 < reach < high + 2 * p.handle.half_width_m + 0.006, (s.mesh_id, reach)
            _, profile = _body_profile(s)
            rim = int(np.argmax(profile[:, 1]))
            outer = profile[: rim + 1]
            level = (outer[:, 1] - outer[:, 1].min()) / np.ptp(outer[:, 1])
            top_r, bottom_r = outer[level >= 0.8, 0].max(), outer[level <= 0.35, 0].max()
            style = MUG_BODY_STYLES[p.style]
            # (A body narrowing upward from its rounded bottom corner peaks a little below its radius.)
            assert 0.95 * style["radius"][0] <= outer[:, 0].max() <= style["radius"][1] + 1e-9, s.mesh_id
            height = np.ptp(profile[:, 1]) - p.body.foot_height_m
            # The rim bead may stand a half wall over the wall height.
            assert style["height"][0] - 1e-9 <= height <= style["height"][1] + p.body.wall_m, s.mesh_id
            if p.style == "tapered":
                assert top_r > 1.06 * bottom_r, s.mesh_id  # wider at the top
            if p.style == "belly":
                assert top_r < 0.95 * bottom_r, s.mesh_id  # wider at the bottom
            if p.style == "espresso":
                assert p.handle_style == "finger" and reach < 0.025 and s.size_m[1] < 0.07, s.mesh_id


def test_a_foot_ring_lifts_the_mug_bottom_off_the_table() -> None:
    feet = 0
    for seed in range(80):
        p, s = sample_mug_params(np.random.default_rng([category_index("mug"), seed])), shape("mug", seed)
        body = _body_vertices(s)
        axis_x = (body[:, 0].min() + body[:, 0].max()) / 2.0
        poles = _axis_poles(s.mesh, axis_x)
        low = s.mesh.vertices[:, 1].min()
        if p.body.foot_height_m > 0.0:
            feet += 1
            # The underside's centre is raised by the foot's height; the lowest ring is the foot.
            assert poles[0] - low == pytest.approx(p.body.foot_height_m, abs=1e-9), s.mesh_id
            lowest = body[body[:, 1] < low + 1e-9]
            rho = np.hypot(lowest[:, 0] - axis_x, lowest[:, 2])
            assert rho.min() > 0.3 * p.body.foot_outer_radius_m, s.mesh_id
        else:
            assert poles[0] == pytest.approx(low, abs=1e-12), s.mesh_id
    assert 10 < feet < 50, feet


def test_other_categories_have_no_handle_faces() -> None:
    for category in ("bottle", "bowl", "camera", "can", "laptop"):
        assert shape(category, 0).handle_faces is None


# --- laptop ------------------------------------------------------------------------------------


def _family_parts(category: str, seed: int, sample, build) -> dict[str, np.ndarray]:
    """The named parts' vertices of procedural instance ``seed``, moved as make_procedural_shape moves them.

    Also checks that the shape really is those parts concatenated (the same vertices, re-centred).
    """
    parts = build(sample(np.random.default_rng([category_index(category), seed])))
    stacked = np.concatenate([q.vertices for q in parts.values()])
    centre = (stacked.min(axis=0) + stacked.max(axis=0)) / 2.0
    mesh_vertices = shape(category, seed).mesh.vertices
    np.testing.assert_allclose(mesh_vertices[: len(stacked)], stacked - centre, atol=1e-12)
    return {name: q.vertices - centre for name, q in parts.items()}


LAPTOP_SEEDS = range(0, 120, 2)
LID = ("lid_shell", "bezel", "display")


def _laptop(seed: int):
    p = sample_laptop_params(np.random.default_rng([category_index("laptop"), seed]))
    return p, _family_parts("laptop", seed, sample_laptop_params, named_laptop_parts)


def test_laptop_base_at_the_bottom_hinge_at_the_back_and_lid_at_its_angle() -> None:
    for seed in LAPTOP_SEEDS:
        p, parts = _laptop(seed)
        s = shape("laptop", seed)
        v, base = s.mesh.vertices, parts["base"]
        lo, hi = v.min(axis=0), v.max(axis=0)
        # The base's underside is the bottom of the box and spans (nearly) its whole width and depth.
        assert base[:, 1].min() == lo[1], s.mesh_id
        bottom = base[base[:, 1] < lo[1] + 1e-9]
        assert np.ptp(bottom[:, 0]) > 0.98 * p.width_m and np.ptp(bottom[:, 2]) > 0.97 * p.depth_m, s.mesh_id
        # The +Z extreme is the base's front edge, for every angle (a closed lid ends flush or behind it).
        assert base[:, 2].max() == pytest.approx(hi[2], abs=1e-12), s.mesh_id
        lid = np.concatenate([parts[n] for n in LID])
        assert lid[:, 1].min() > lo[1] + 0.001, s.mesh_id  # the lid never reaches under the base
        # The hinge: the lid's nearest point to the base's back top edge (parallel to X) is at the lid's root.
        back_z, back_y = base[:, 2].min(), base[:, 1].max()
        dist = np.hypot(lid[:, 2] - back_z, lid[:, 1] - back_y)
        assert dist.min() < p.lid_thickness_m + 0.003, s.mesh_id
        assert dist.max() > 0.95 * p.lid_length_m, s.mesh_id
        # The lid's long direction, from the hinge toward the far edge, gives the opening angle.
        zy = lid[:, [2, 1]] - lid[:, [2, 1]].mean(axis=0)
        u = np.linalg.svd(zy, full_matrices=False)[2][0]
        far = lid[np.argmax(dist)][[2, 1]] - lid[np.argmin(dist)][[2, 1]]
        u *= np.sign(u @ far)
        angle = np.degrees(np.arctan2(u[1], u[0]) + p.slope_rad)
        assert angle == pytest.approx(np.degrees(p.opening_rad), abs=1.5), s.mesh_id
        # The display faces away from the shell (toward the user), recessed behind the bezel's face.
        n = np.array([u[1], -u[0]])  # (z, y) normal of the inner face
        toward = {name: parts[name][:, [2, 1]] @ n for name in LID}
        assert toward["display"].mean() > toward["lid_shell"].mean(), s.mesh_id
        assert toward["display"].max() < toward["bezel"].max() - 1e-4, s.mesh_id
        if np.degrees(p.opening_rad) >= 70.0:
            assert lid[:, 2].max() < (lo[2] + hi[2]) / 2.0, s.mesh_id  # rises from the back (-Z) half


def test_laptop_angles_thicknesses_and_rounded_plan() -> None:
    params = [sample_laptop_params(np.random.default_rng([category_index("laptop"), instance_seed("train", i)]))
              for i in range(500)]
    angles = np.degrees([p.opening_rad for p in params])
    assert angles.min() == 0.0 and angles.max() <= 150.0
    closed, ajar, wide = np.mean(angles == 0.0), np.mean((angles > 0) & (angles < 45)), np.mean(angles > 135)
    normal = np.mean((angles >= 70) & (angles <= 135))
    assert 0.06 < closed < 0.2 and 0.06 < ajar < 0.2 and 0.04 < wide < 0.17 and 0.5 < normal < 0.7
    for p in params:
        assert 0.008 <= p.back_thickness_m <= 0.025 and p.front_thickness_m <= p.back_thickness_m
        assert 0.004 <= p.lid_thickness_m <= 0.01 and 0.28 <= p.width_m <= 0.40
    for seed in LAPTOP_SEEDS[:20]:
        p, parts = _laptop(seed)
        base = np.concatenate([parts["base"], parts["deck"]])
        # Thickness measured on the mesh: the base's (with its deck) at the back, within 8-25 mm.
        assert 0.008 - 1e-9 <= np.ptp(base[:, 1]) <= 0.025 + 1e-9
        lid_t = p.lid_thickness_m
        lid = np.concatenate([parts[n] for n in LID])
        if p.opening_rad == 0.0:
            # Lying on the deck, which slopes down to the front: t(z) in the base's own frame.
            z_b = lid[:, 2] - (base[:, 2].min() + base[:, 2].max()) / 2.0
            y_b = lid[:, 1] - base[:, 1].min()
            top = p.front_thickness_m + (p.back_thickness_m - p.front_thickness_m) * (p.depth_m / 2 - z_b) / p.depth_m
            assert np.all(y_b > top + 2e-4) and np.all(y_b < top + lid_t + 0.001)
        # Rounded corners in plan: no base vertex near the corners of its footprint.
        corners = np.array([[x, z] for x in (base[:, 0].min(), base[:, 0].max())
                            for z in (base[:, 2].min(), base[:, 2].max())])
        gap = np.linalg.norm(base[None, :, [0, 2]] - corners[:, None], axis=2).min()
        assert gap > 0.3 * p.corner_radius_m
        # The keys lie below the deck round them: a recessed keyboard.
        keys, deck = parts["keys"], parts["deck"]
        in_well = (np.abs(deck[:, 0]) < p.keyboard_m[0] / 2 + 1e-9)
        assert keys[:, 1].max() < deck[in_well, 1].max() - 1e-4


# --- camera ------------------------------------------------------------------------------------


def test_camera_lens_points_to_plus_z() -> None:
    for s in shapes_of("camera"):
        v = s.mesh.vertices
        front = v[v[:, 2] > v[:, 2].max() - 1e-9]
        centre = front.mean(axis=0)
        radius = np.hypot(front[:, 0] - centre[0], front[:, 1] - centre[1])
        # The most +Z vertices are one ring of a round barrel, facing +Z.
        assert len(front) >= 24, s.mesh_id
        assert np.ptp(radius) < 1e-9 and 0.012 < radius.mean() < 0.075, s.mesh_id  # a flared hood's rim
        assert v[:, 1].min() < centre[1] - radius.mean() and centre[1] + radius.mean() < v[:, 1].max()
        # The body is behind the lens: most of the mesh's depth lies behind the front ring.
        assert np.mean(v[:, 2] < centre[2] - 0.01) > 0.3


def _camera(seed: int):
    p = sample_camera_params(np.random.default_rng([category_index("camera"), seed]))
    return p, _family_parts("camera", seed, sample_camera_params, named_camera_parts)


CAMERA_SEEDS = range(0, 200, 2)


def test_camera_grip_on_minus_x_hump_on_top_and_lens_rim_furthest_forward() -> None:
    seen = set()
    for seed in CAMERA_SEEDS:
        p, parts = _camera(seed)
        seen.add(p.style)
        body, lens = parts["body"], parts["lens"]
        body_lo, body_hi = body.min(axis=0), body.max(axis=0)
        np.testing.assert_allclose(body_hi - body_lo, [p.width_m, p.height_m, p.depth_m], atol=1e-12)
        body_x = (body_lo[0] + body_hi[0]) / 2.0
        # The lens rim is the +Z extreme by a margin: no other part reaches as far forward.
        rim_z = lens[:, 2].max()
        for name, q in parts.items():
            if name != "lens":
                assert q[:, 2].max() < rim_z - 1e-3, (seed, name)
        # The rim ring is round about an axis parallel to Z, at the lens position, inside the body's height.
        rim = lens[lens[:, 2] > rim_z - 1e-9]
        axis = np.array([body_x + p.lens_x_m, (body_lo[1] + body_hi[1]) / 2.0 + p.lens_y_m])
        np.testing.assert_allclose(rim[:, :2].mean(axis=0), axis, atol=1e-9)
        assert np.ptp(np.hypot(*(rim[:, :2] - axis).T)) < 1e-9
        assert body_lo[1] < lens[:, 1].min() and lens[:, 1].max() < body_hi[1], seed
        if "grip" in parts:  # on the right-hand (-X) end, standing out of the front
            grip = parts["grip"]
            assert grip[:, 0].max() < body_x - 0.2 * p.width_m and grip[:, 0].min() == pytest.approx(body_lo[0])
            assert grip[:, 2].min() > body_hi[2] - 0.0021 and grip[:, 2].max() > body_hi[2] + 0.002
        if "hump" in parts:  # on the top plate, over the lens, the highest part but the hot shoe
            hump = parts["hump"]
            assert hump[:, 1].min() > body_hi[1] - 0.0021 and hump[:, 1].max() > body_hi[1] + 0.009
            assert (hump[:, 0].min() + hump[:, 0].max()) / 2.0 == pytest.approx(axis[0], abs=1e-9)
            others = [q[:, 1].max() for n, q in parts.items() if n not in ("hump", "hot_shoe")]
            assert hump[:, 1].max() > max(others), seed
        if "hot_shoe" in parts:
            shoe = parts["hot_shoe"]
            top = parts["hump"][:, 1].max() if "hump" in parts else body_hi[1]
            assert shoe[:, 1].min() == pytest.approx(top - 0.002) and shoe[:, 1].max() > top
            assert (shoe[:, 0].min() + shoe[:, 0].max()) / 2.0 == pytest.approx(axis[0], abs=1e-9)
        dials = [q for n, q in parts.items() if n.startswith("dial_")]
        assert dials, seed  # at least the shutter button
        for dial in dials:  # on the top plate (or the grip's top, 2 % lower)
            assert dial[:, 1].min() > body_hi[1] - 0.02 * p.height_m - 0.0021 and dial[:, 1].max() > body_lo[1]
        assert dials[0][:, 0].mean() < body_x, seed  # the shutter button is on the grip's (-X) side
        if p.style in ("dslr", "film_slr"):
            assert "hump" in parts, seed
        if p.style in ("compact", "rangefinder"):
            assert "hump" not in parts, seed
        if p.style == "rangefinder":
            assert axis[0] < body_x, seed  # the lens beside the viewfinder window, which is at the +X end
            if "window" in parts:
                assert parts["window"][:, 0].min() > axis[0] + p.lens.barrel_radius_m
        if p.style == "film_slr":
            assert "crank" in parts and parts["crank"][:, 0].mean() > body_x, seed  # rewind crank on +X
    assert seen == set(CAMERA_STYLES), seen


def test_camera_styles_sizes_lenses_and_hoods_follow_their_ranges() -> None:
    params = [sample_camera_params(np.random.default_rng([category_index("camera"), instance_seed("train", i)]))
              for i in range(500)]
    shares = {style: np.mean([p.style == style for p in params]) for style in CAMERA_STYLES}
    for style, share in shares.items():
        assert abs(share - CAMERA_STYLES[style]["share"]) < 0.07, shares
    for p in params:
        r = CAMERA_STYLES[p.style]
        for key, value in (("width", p.width_m), ("height", p.height_m), ("depth", p.depth_m)):
            assert r[key][0] <= value <= r[key][1], (p.style, key, value)
        assert p.lens.reach_m <= MAX_LENS_REACH_M + 1e-12 and p.lens.outer_radius_m <= p.height_m / 2.0
    reach = np.array([p.lens.reach_m for p in params])
    # From pancakes to long zooms, with and without hoods of both kinds.
    assert np.mean(reach < 0.03) > 0.15 and np.mean(reach > 0.1) > 0.08, reach
    hoods = [p.lens.hood for p in params]
    assert hoods.count("round") > 10 and hoods.count("flared") > 15 and hoods.count("none") > 300
    sizes = np.array([shape("camera", s).size_m for s in CAMERA_SEEDS])
    assert sizes[:, 2].min() < 0.06 and sizes[:, 2].max() > 0.19, sizes[:, 2]


def test_lens_hoods_are_hollow_and_flared_hoods_widen_forward() -> None:
    found = set()
    for seed in CAMERA_SEEDS:
        p, parts = _camera(seed)
        if p.lens.hood == "none" or p.lens.hood in found:
            continue
        found.add(p.lens.hood)
        lens = parts["lens"]
        rim_z = lens[:, 2].max()
        axis = lens[lens[:, 2] > rim_z - 1e-9][:, :2].mean(axis=0)
        rho = np.hypot(*(lens[:, :2] - axis).T)
        # The glass (on the axis, in front) lies a hood's length behind the rim: the hood is hollow.
        glass = lens[rho < 1e-9][:, 2].max()
        assert rim_z - glass > p.lens.hood_length_m, seed
        rim_r, base_r = rho[lens[:, 2] > rim_z - 1e-9].mean(), p.lens.front_radius_m + 0.0015 + p.lens.hood_wall_m
        assert rim_r == pytest.approx(base_r + p.lens.hood_flare_m, abs=1e-9)
        if p.lens.hood == "flared":
            assert rim_r > base_r + 0.005
    assert found == {"round", "flared"}


def test_camera_family_has_varied_bodies() -> None:
    sizes = np.array([s.size_m for s in shapes_of("camera")])
    # Compacts (thin, short lens) and DSLRs (deep, long lens) both appear.
    assert sizes[:, 2].min() < 0.09 and sizes[:, 2].max() > 0.14, sizes[:, 2]


# --- split rule and shape source --------------------------------------------------------------


def test_train_and_test_seeds_never_overlap() -> None:
    train = {instance_seed("train", i) for i in range(20000)}
    test = {instance_seed("test", i) for i in range(20000)}
    assert len(train) == len(test) == 20000 and not train & test
    assert all(seed_split(s) == "train" for s in train) and all(seed_split(s) == "test" for s in test)


@pytest.mark.parametrize("split, index", [("val", 0), ("train", -1), ("test", 1.5), ("train", True)])
def test_instance_seed_rejects_bad_input(split, index) -> None:
    with pytest.raises(ValueError):
        instance_seed(split, index)


def test_shape_source_draws_only_from_its_split_and_caches() -> None:
    rng = np.random.default_rng(0)
    for split in ("train", "test"):
        source = ShapeSource(["mug", "can"], split, instances_per_category=5)
        picked = [source.pick(c, rng) for c in ("mug", "can") * 10]
        seeds = {int(s.mesh_id.rsplit("/", 1)[1]) for s in picked}
        assert {seed_split(seed) for seed in seeds} == {split}
        assert seeds <= {instance_seed(split, i) for i in range(5)}
        again = source.pick("mug", np.random.default_rng(1))
        assert source.pick("mug", np.random.default_rng(1)) is again
    with pytest.raises(ValueError, match="laptop"):
        ShapeSource(["mug"]).pick("laptop", rng)


def test_shape_source_with_user_meshes(tmp_path: Path) -> None:
    (tmp_path / "can").mkdir()
    for name in ("a", "b"):
        trimesh.creation.box((66.0, 120.0, 66.0)).export(tmp_path / "can" / f"{name}.stl")
    source = ShapeSource(["can"], "test", user_dir=tmp_path, units="mm")
    ids = {source.pick("can", np.random.default_rng(k)).mesh_id for k in range(20)}
    assert ids == {"user/can/a", "user/can/b"}


# --- user meshes -------------------------------------------------------------------------------


def _mug_like_mm() -> trimesh.Trimesh:
    """A 90 mm mug-sized box, off-centre, in millimetres."""
    return trimesh.creation.box((120.0, 90.0, 90.0)).apply_translation((40.0, 45.0, -7.0))


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".stl", ".glb"])
@pytest.mark.parametrize("units", ["mm", "auto"])
def test_user_mesh_in_mm_is_loaded_in_metres_and_centred(tmp_path: Path, suffix: str, units: str) -> None:
    (tmp_path / "mug").mkdir()
    _mug_like_mm().export(tmp_path / "mug" / f"my_mug{suffix}")
    shapes = load_user_shapes(tmp_path, units, ["mug"])
    (s,) = shapes["mug"]
    assert s.mesh_id == "user/mug/my_mug" and s.category == "mug"
    np.testing.assert_allclose(s.size_m, [0.12, 0.09, 0.09], atol=1e-9)
    np.testing.assert_allclose(s.mesh.bounds.mean(axis=0), 0.0, atol=1e-12)
    assert s.mesh.volume > 0.0


def test_user_units_scale_and_auto_picks_metres(tmp_path: Path) -> None:
    (tmp_path / "bowl").mkdir()
    trimesh.creation.box((16.0, 8.0, 16.0)).export(tmp_path / "bowl" / "cm_bowl.obj")
    (cm,) = load_user_shapes(tmp_path, "cm", ["bowl"])["bowl"]
    np.testing.assert_allclose(cm.size_m, [0.16, 0.08, 0.16], atol=1e-9)
    (auto,) = load_user_shapes(tmp_path, "auto", ["bowl"])["bowl"]
    np.testing.assert_allclose(auto.size_m, cm.size_m, atol=1e-9)
    (tmp_path / "bowl" / "cm_bowl.obj").unlink()
    trimesh.creation.box((0.16, 0.08, 0.16)).export(tmp_path / "bowl" / "m_bowl.ply")
    (m,) = load_user_shapes(tmp_path, "auto", ["bowl"])["bowl"]
    np.testing.assert_allclose(m.size_m, [0.16, 0.08, 0.16], atol=1e-9)


def test_user_scene_is_concatenated_and_inside_out_mesh_is_flipped(tmp_path: Path) -> None:
    (tmp_path / "camera").mkdir()
    body = trimesh.creation.box((100.0, 70.0, 50.0))
    lens = trimesh.creation.cylinder(radius=25.0, height=60.0).apply_translation((0.0, 0.0, 50.0))
    trimesh.Scene([body, lens]).export(tmp_path / "camera" / "cam.glb")
    inside_out = trimesh.creation.box((100.0, 70.0, 90.0))
    inside_out.invert()
    inside_out.export(tmp_path / "camera" / "flipped.stl")
    shapes = load_user_shapes(tmp_path, "mm", ["camera"])["camera"]
    cam, flipped = shapes
    assert cam.mesh_id == "user/camera/cam"
    assert len(cam.mesh.faces) == len(body.faces) + len(lens.faces)
    np.testing.assert_allclose(cam.size_m, [0.1, 0.07, 0.105], atol=1e-9)
    assert flipped.mesh.volume > 0.0


def test_user_folders_of_unrequested_categories_are_skipped(tmp_path: Path) -> None:
    for category in ("mug", "bottle"):
        (tmp_path / category).mkdir()
        _mug_like_mm().export(tmp_path / category / "x.obj")
    assert set(load_user_shapes(tmp_path, "mm", ["mug"])) == {"mug"}


def _expect_error(directory: Path, named: Path | str, units: str = "mm", categories=("mug",)) -> None:
    with pytest.raises(UserMeshError) as err:
        load_user_shapes(directory, units, categories)
    assert str(named) in str(err.value), err.value


def test_user_mesh_errors_name_the_input(tmp_path: Path) -> None:
    _expect_error(tmp_path / "nowhere", tmp_path / "nowhere")
    _expect_error(tmp_path, tmp_path / "mug")  # requested category without a folder

    (tmp_path / "mug").mkdir()
    _expect_error(tmp_path, tmp_path / "mug")  # empty folder
    (tmp_path / "mugs").mkdir()
    _expect_error(tmp_path, tmp_path / "mugs")  # unknown category folder
    (tmp_path / "mugs").rmdir()

    notes = tmp_path / "mug" / "notes.txt"
    notes.write_text("not a mesh")
    _expect_error(tmp_path, notes)
    notes.unlink()

    broken = tmp_path / "mug" / "broken.ply"
    broken.write_text("this is not a ply file")
    _expect_error(tmp_path, broken)
    broken.unlink()

    empty = tmp_path / "mug" / "empty.obj"
    empty.write_text("# an obj file with no faces\nv 0 0 0\n")
    _expect_error(tmp_path, empty)
    empty.unlink()

    _mug_like_mm().export(tmp_path / "mug" / "a.obj")
    _mug_like_mm().export(tmp_path / "mug" / "a.stl")
    _expect_error(tmp_path, tmp_path / "mug" / "a.stl")
    (tmp_path / "mug" / "a.stl").unlink()

    huge = tmp_path / "mug" / "a.obj"
    trimesh.creation.box((5e5, 5e5, 5e5)).export(huge)
    _expect_error(tmp_path, huge, units="auto")
    _expect_error(tmp_path, "furlong", units="furlong")
    _expect_error(tmp_path, "spoon", categories=("spoon",))
