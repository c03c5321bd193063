"""3D IoU: exact oriented boxes on closed-form cases and against naive references, symmetric sweep, legacy NOCS bug."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection

from fsnet.shared.evaluation.box_iou import BOX_EDGES, box_intersection_volume_m3, box_iou_3d
from fsnet.shared.evaluation.legacy_iou import camera_aabb_iou, nocs_legacy_iou
from fsnet.shared.evaluation.symmetric_iou import REFINE_TOP_K, SWEEP_STEP_DEG, symmetric_box_iou_3d, y_rotation
from fsnet.shared.geometry import axis_angle_to_matrix, box_corners_obj, random_rotations
from tests.common import assert_close

I3 = np.eye(3)
ZERO = np.zeros(3)
UNIT = np.ones(3)


def rot_x_deg(deg: float) -> np.ndarray:
    return axis_angle_to_matrix(np.array([np.radians(deg), 0.0, 0.0]))


def rot_y_deg(deg: float) -> np.ndarray:
    return axis_angle_to_matrix(np.array([0.0, np.radians(deg), 0.0]))


# --- naive references ---------------------------------------------------------------------------------------------

def halfspaces(R: np.ndarray, t: np.ndarray, size: np.ndarray) -> np.ndarray:
    """The 6 half-spaces ``n . x - d <= 0`` of a box, as rows (n, -d) for scipy."""
    rows = []
    for axis in range(3):
        n = R[:, axis]
        for sign in (-1.0, 1.0):
            rows.append(np.r_[sign * n, -(sign * n @ t + size[axis] / 2)])
    return np.array(rows)


def reference_volume_m3(a: tuple, b: tuple) -> float:
    """Independent exact volume: qhull's half-space intersection, with its interior point from an LP."""
    hs = np.vstack([halfspaces(*a), halfspaces(*b)])
    # Chebyshev centre: the point deepest inside both boxes, and its depth r (maximised).
    norm = np.linalg.norm(hs[:, :3], axis=1)
    res = linprog(np.r_[0, 0, 0, -1.0], A_ub=np.c_[hs[:, :3], norm], b_ub=-hs[:, 3],
                  bounds=[(None, None)] * 3 + [(0, None)])
    if res.x[3] < 1e-9:
        return 0.0
    pts = HalfspaceIntersection(hs, res.x[:3]).intersections
    return ConvexHull(pts).volume


def _crossings(corners: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Where the 12 edges of a box (corners (8, 3)) cross the faces of ``|x_i| <= half_i``."""
    p, q = corners[BOX_EDGES[:, 0]], corners[BOX_EDGES[:, 1]]
    out = []
    for axis in range(3):
        for plane in (-half[axis], half[axis]):
            with np.errstate(divide="ignore", invalid="ignore"):
                s = (plane - p[:, axis]) / (q - p)[:, axis]
            hit = np.isfinite(s) & (s >= 0.0) & (s <= 1.0)
            x = p[hit] + s[hit, None] * (q - p)[hit]
            x[:, axis] = plane
            out.append(x)
    return np.concatenate(out)


def hull_volume_m3(a: tuple, b: tuple) -> float:
    """The previous implementation (before the clipping kernel), an independent exact volume: the convex
    hull of the intersection's candidate vertices, i.e. the corners of each box inside the other and
    the points where an edge of one crosses a face of the other, all in a's frame."""
    (Ra, ta, sa), (Rb, tb, sb) = a, b
    half_a, half_b = np.asarray(sa) / 2, np.asarray(sb) / 2
    rot, centre = Ra.T @ Rb, Ra.T @ (np.asarray(tb) - ta)  # b in a's frame: x_a = rot @ x_b + centre
    scale = max(half_a.max(), half_b.max())
    tol = 1e-12 * scale
    corners_a, corners_b = box_corners_obj(sa), box_corners_obj(sb) @ rot.T + centre
    corners_a_in_b = (corners_a - centre) @ rot
    crossings_a_in_b = _crossings(corners_a_in_b, half_b)
    crossings_b = _crossings(corners_b, half_a)
    candidates = np.concatenate([
        corners_b[np.all(np.abs(corners_b) <= half_a + tol, axis=1)],
        corners_a[np.all(np.abs(corners_a_in_b) <= half_b + tol, axis=1)],
        crossings_b[np.all(np.abs(crossings_b) <= half_a + tol, axis=1)],
        crossings_a_in_b[np.all(np.abs(crossings_a_in_b) <= half_b + tol, axis=1)] @ rot.T + centre])
    centred = candidates - candidates.mean(axis=0) if len(candidates) >= 4 else np.zeros((1, 3))
    if np.linalg.svd(centred, compute_uv=False)[-1] <= 1e-9 * scale:
        return 0.0  # flat: touching boxes
    return ConvexHull(centred).volume


def hull_iou(a: tuple, b: tuple) -> float:
    inter = hull_volume_m3(a, b)
    return inter / (np.prod(a[2]) + np.prod(b[2]) - inter)


def monte_carlo_iou(a: tuple, b: tuple, n: int, rng: np.random.Generator) -> tuple[float, float]:
    """IoU estimated from uniform samples in a: returns (estimate, its standard error)."""
    Ra, ta, sa = a
    Rb, tb, sb = b
    p_a = (rng.uniform(-0.5, 0.5, size=(n, 3)) * sa) @ Ra.T + ta
    p_b = (p_a - tb) @ Rb  # in b's frame
    frac = np.mean(np.all(np.abs(p_b) <= sb / 2, axis=1))
    inter = frac * np.prod(sa)
    iou = inter / (np.prod(sa) + np.prod(sb) - inter)
    # d(iou)/d(frac) scales the binomial standard error of frac.
    va, vb = np.prod(sa), np.prod(sb)
    dfrac = va * (va + vb) / (va + vb - inter) ** 2
    return float(iou), float(dfrac * np.sqrt(frac * (1 - frac) / n))


# --- closed-form cases --------------------------------------------------------------------------------------------

def test_identity_is_one():
    R = random_rotations(1, np.random.default_rng(3))[0]
    size = np.array([0.1, 0.2, 0.05])
    assert box_iou_3d(R, [0.1, -0.2, 0.8], size, R, [0.1, -0.2, 0.8], size) == pytest.approx(1.0, abs=1e-12)


def test_unit_boxes_shifted_by_half_along_x_give_one_third():
    # Overlap 0.5 x 1 x 1, union 1 + 1 - 0.5: IoU = 0.5 / 1.5.
    assert box_iou_3d(I3, ZERO, UNIT, I3, [0.5, 0, 0], UNIT) == pytest.approx(1 / 3, abs=1e-12)


@pytest.mark.parametrize("shift", [[0.3, 0.0, 0.0], [0.0, -0.25, 0.0], [0.1, 0.2, -0.3]])
def test_axis_aligned_shift_is_product_of_overlaps(shift):
    size_a, size_b = np.array([1.0, 0.8, 0.6]), np.array([0.7, 0.9, 0.5])
    lo = np.maximum(-size_a / 2, np.array(shift) - size_b / 2)
    hi = np.minimum(size_a / 2, np.array(shift) + size_b / 2)
    inter = np.prod(np.clip(hi - lo, 0, None))
    assert box_intersection_volume_m3(I3, ZERO, size_a, I3, shift, size_b) == pytest.approx(inter, abs=1e-12)


def test_rotated_45_about_y_is_octagon_area_times_height():
    # Two unit squares at 45 degrees overlap in a regular octagon of area 2 (sqrt 2 - 1); height 0.5.
    inter = 2 * (np.sqrt(2) - 1) * 0.5
    size = np.array([1.0, 0.5, 1.0])
    assert box_intersection_volume_m3(I3, ZERO, size, rot_y_deg(45), ZERO, size) == pytest.approx(inter, abs=1e-12)
    assert box_iou_3d(I3, ZERO, size, rot_y_deg(45), ZERO, size) == pytest.approx(inter / (1.0 - inter), abs=1e-12)


def test_nested_box_is_volume_ratio():
    assert box_iou_3d(I3, ZERO, UNIT, rot_x_deg(30), [0.05, 0, 0], [0.2, 0.3, 0.4]) == pytest.approx(0.024, abs=1e-12)


@pytest.mark.parametrize("shift", [[1.0, 0, 0], [1.0, 1.0, 0], [1.0, 1.0, 1.0], [1.5, 0, 0], [0, 0, 7.0]])
def test_disjoint_and_touching_give_zero(shift):
    # Shared face, edge and corner (touching), then apart.
    assert box_iou_3d(I3, ZERO, UNIT, I3, shift, UNIT) == 0.0


def test_touching_along_a_tilted_edge_gives_zero():
    # A cube turned 45 degrees about Y touches the unit cube's face x = 0.5 with one edge.
    t = [0.5 + np.sqrt(0.5), 0.0, 0.0]
    assert box_iou_3d(I3, ZERO, UNIT, rot_y_deg(45), t, UNIT) == pytest.approx(0.0, abs=1e-12)


def test_degenerate_boxes_give_zero():
    assert box_iou_3d(I3, ZERO, [1.0, 0.0, 1.0], I3, ZERO, UNIT) == 0.0
    assert box_iou_3d(I3, ZERO, [1.0, 0.0, 1.0], I3, ZERO, [1.0, 0.0, 1.0]) == 0.0


def test_iou_is_symmetric_in_its_arguments_and_invariant_to_a_common_rigid_motion():
    rng = np.random.default_rng(5)
    Ra, Rb, G = random_rotations(3, rng)
    a = (Ra, np.array([0.0, 0.02, 0.7]), np.array([0.1, 0.2, 0.08]))
    b = (Rb, np.array([0.03, 0.0, 0.72]), np.array([0.12, 0.15, 0.1]))
    moved = [(G @ R, G @ t + [1, 2, 3], s) for R, t, s in (a, b)]
    iou = box_iou_3d(*a, *b)
    assert 0.05 < iou < 0.95
    assert box_iou_3d(*b, *a) == pytest.approx(iou, abs=1e-12)
    assert box_iou_3d(*moved[0], *moved[1]) == pytest.approx(iou, abs=1e-12)


# --- against the naive references ---------------------------------------------------------------------------------

def random_box_pairs(n: int, rng: np.random.Generator) -> list[tuple[tuple, tuple]]:
    Rs = random_rotations(2 * n, rng)
    pairs = []
    for i in range(n):
        a = (Rs[2 * i], rng.normal(scale=0.02, size=3), rng.uniform(0.03, 0.2, size=3))
        b = (Rs[2 * i + 1], rng.normal(scale=0.02, size=3), rng.uniform(0.03, 0.2, size=3))
        pairs.append((a, b))
    return pairs


def test_exact_volume_matches_halfspace_intersection_on_random_boxes():
    pairs = random_box_pairs(200, np.random.default_rng(11))
    ours = np.array([box_intersection_volume_m3(*a, *b) for a, b in pairs])
    ref = np.array([reference_volume_m3(a, b) for a, b in pairs])
    assert np.count_nonzero(ref) > 150  # the test must exercise real overlaps
    assert_close(ours, ref, atol=1e-15, rtol=1e-9, what="intersection volume")


def coplanar_box_pairs(n: int, rng: np.random.Generator) -> list[tuple[tuple, tuple]]:
    """Pairs whose faces are parallel or coplanar: b is a turned by quarter turns (or not at all, or by
    1e-9 rad), sizes and offsets on a grid of 2.5 cm, so that faces, edges and corners meet exactly."""
    quarter = [axis_angle_to_matrix(np.array(v) * np.pi / 2) for v in ([1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 2, 0])]
    pairs = []
    for i, Ra in enumerate(random_rotations(n, rng)):
        turn = [quarter[rng.integers(4)], I3, axis_angle_to_matrix(rng.normal(size=3) * 1e-9)][i % 3]
        ta = rng.normal(scale=0.3, size=3)
        sa, sb = rng.choice([0.05, 0.1, 0.2], size=3), rng.choice([0.05, 0.1, 0.2], size=3)
        pairs.append(((Ra, ta, sa), (Ra @ turn, ta + Ra @ rng.choice(np.arange(-4, 5) * 0.025, size=3), sb)))
    return pairs


def test_exact_iou_matches_the_previous_hull_method():
    # The clipping kernel replaced the candidate-vertex hull (commit history, docs/evaluation.md "Speed"):
    # same result to 1e-12 on random boxes and on boxes whose faces meet exactly. Where the hull called a
    # sliver up to 1e-9 thick flat (0), the clipping keeps its true, tiny volume.
    rng = np.random.default_rng(13)
    pairs = random_box_pairs(1000, rng) + coplanar_box_pairs(600, rng)
    ours = np.array([box_iou_3d(*a, *b) for a, b in pairs])
    swapped = np.array([box_iou_3d(*b, *a) for a, b in pairs])
    ref = np.array([hull_iou(a, b) for a, b in pairs])
    assert np.count_nonzero(ref) > 1000 and np.count_nonzero(ref[1000:] == 0) > 100  # overlaps and touching
    flat = ref == 0
    assert_close(ours[~flat], ref[~flat], atol=1e-12, what="IoU against the hull method")
    assert_close(swapped[~flat], ref[~flat], atol=1e-12, what="IoU of (b, a) against the hull method")
    assert np.all(ours[flat] <= 1e-9) and np.all(swapped[flat] <= 1e-9)


def test_exact_iou_matches_monte_carlo_on_random_boxes():
    # Stated tolerance: 5 standard errors of the estimate (2e5 samples), plus 1e-4 for the error of the error.
    rng = np.random.default_rng(12)
    for a, b in random_box_pairs(20, rng):
        estimate, stderr = monte_carlo_iou(a, b, 200_000, rng)
        assert abs(box_iou_3d(*a, *b) - estimate) <= 5 * stderr + 1e-4


# --- symmetric objects --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("spin_deg", [9.0, 37.0, 123.4, 260.0])
def test_symmetric_max_recovers_a_spun_prediction(spin_deg):
    R = random_rotations(1, np.random.default_rng(7))[0]
    t, size = np.array([0.01, 0.02, 0.7]), np.array([0.08, 0.2, 0.06])
    R_pred = R @ y_rotation(np.radians(spin_deg))
    assert box_iou_3d(R_pred, t, size, R, t, size) < 0.99
    iou, theta_deg = symmetric_box_iou_3d(R_pred, t, size, R, t, size)
    assert iou == pytest.approx(1.0, abs=1e-6)
    # The spin that undoes it, modulo the half turn that maps a box onto itself.
    residual_deg = (theta_deg + spin_deg) % 180.0
    assert min(residual_deg, 180.0 - residual_deg) < 1e-4


def test_symmetric_max_beats_the_nocs_20_step_sweep_between_its_steps():
    # Spun by 9 degrees, halfway between two of NOCS's 18-degree steps.
    t, size = np.array([0.0, 0.0, 0.7]), np.array([0.1, 0.1, 0.02])
    R_pred = y_rotation(np.radians(9.0))
    nocs_like = max(box_iou_3d(R_pred @ y_rotation(2 * np.pi * i / 20), t, size, I3, t, size) for i in range(20))
    assert nocs_like < 0.9
    assert symmetric_box_iou_3d(R_pred, t, size, I3, t, size)[0] == pytest.approx(1.0, abs=1e-6)


def test_compiled_sweep_matches_the_previous_sweep_over_the_hull_method():
    # The previous symmetric_box_iou_3d called the hull IoU once per angle from Python; the same grid and
    # the same bounded Brent refinement on it give the compiled sweep's IoU to 1e-12.
    from scipy.optimize import minimize_scalar

    for a, b in random_box_pairs(3, np.random.default_rng(9)):
        def iou_at(theta: float, a: tuple = a, b: tuple = b) -> float:
            return hull_iou((a[0] @ y_rotation(theta), a[1], a[2]), b)

        n = int(180 / SWEEP_STEP_DEG)  # over the half turn: these sizes have sx != sz
        grid = np.arange(n) * (np.pi / n)
        values = np.array([iou_at(t) for t in grid])
        best = values.max()
        for k in np.argsort(-values, kind="stable")[:REFINE_TOP_K]:
            res = minimize_scalar(lambda t: -iou_at(t), bounds=(grid[k] - np.pi / n, grid[k] + np.pi / n),
                                  method="bounded", options={"xatol": 1e-7})
            best = max(best, -res.fun)
        assert symmetric_box_iou_3d(*a, *b)[0] == pytest.approx(best, abs=1e-12)


def test_symmetric_max_is_not_above_one_and_not_below_plain_iou():
    rng = np.random.default_rng(8)
    for a, b in random_box_pairs(5, rng):
        plain = box_iou_3d(*a, *b)
        best, _ = symmetric_box_iou_3d(*a, *b)
        assert plain - 1e-12 <= best <= 1.0


# --- the legacy NOCS IoU and its bug ------------------------------------------------------------------------------

# An object left of the image centre, 1 m away: every corner has x < y < z, so the buggy per-corner
# max is z and min is x (docs/evaluation.md).
LEFT_T = np.array([-0.5, 0.0, 1.0])
CUBE = np.full(3, 0.1)


def test_legacy_iou_is_one_for_identical_boxes():
    assert nocs_legacy_iou(I3, LEFT_T, CUBE, I3, LEFT_T, CUBE, symmetric=False) == pytest.approx(1.0)


def test_legacy_iou_ignores_a_shift_along_camera_y():
    shifted = LEFT_T + [0.0, 0.02, 0.0]
    assert box_iou_3d(I3, shifted, CUBE, I3, LEFT_T, CUBE) == pytest.approx(0.08 / 0.12, abs=1e-12)
    assert nocs_legacy_iou(I3, shifted, CUBE, I3, LEFT_T, CUBE, symmetric=False) == pytest.approx(1.0, abs=1e-12)
    assert camera_aabb_iou(I3, shifted, CUBE, I3, LEFT_T, CUBE, symmetric=False) == pytest.approx(2 / 3, abs=1e-12)


def test_legacy_iou_of_a_shift_along_camera_x_is_a_product_over_corners():
    # Shift by d along x: every corner's range z_k - x_k shrinks by d, so the legacy value is
    # prod_k (1 - d / (z_k - x_k)); the ranges are 1.5, 1.6, 1.4, 1.5, each for 2 corners.
    d = 0.02
    expected = ((1 - d / 1.5) ** 2 * (1 - d / 1.6) * (1 - d / 1.4)) ** 2
    value = nocs_legacy_iou(I3, LEFT_T + [d, 0, 0], CUBE, I3, LEFT_T, CUBE, symmetric=False)
    assert value == pytest.approx(expected, abs=1e-12)
    assert value > 0.85 > box_iou_3d(I3, LEFT_T + [d, 0, 0], CUBE, I3, LEFT_T, CUBE)


def test_legacy_iou_of_a_zero_size_prediction_is_far_from_zero():
    # A point at the centre still has per-corner ranges hi - lo = 1 - (-0.5) = 1.5; the ground-truth
    # corners have 1.5, 1.6, 1.4, 1.5 and overlap it by 1.45, 1.5, 1.4, 1.45 (each for 2 corners).
    inter = (1.45 * 1.5 * 1.4 * 1.45) ** 2
    expected = inter / (1.5**8 + (1.5 * 1.6 * 1.4 * 1.5) ** 2 - inter)
    assert nocs_legacy_iou(I3, LEFT_T, ZERO, I3, LEFT_T, CUBE, symmetric=False) == pytest.approx(expected, abs=1e-12)
    assert expected > 0.5
    assert box_iou_3d(I3, LEFT_T, ZERO, I3, LEFT_T, CUBE) == 0.0


def test_legacy_iou_depends_on_where_the_pair_is_in_the_camera_frame():
    # The same relative pose (2 cm along y) at two places: exact IoU unchanged, legacy IoU not.
    values = []
    for t in (LEFT_T, np.array([0.3, -0.2, 0.6])):
        assert box_iou_3d(I3, t + [0, 0.02, 0], CUBE, I3, t, CUBE) == pytest.approx(2 / 3, abs=1e-12)
        values.append(nocs_legacy_iou(I3, t + [0, 0.02, 0], CUBE, I3, t, CUBE, symmetric=False))
    assert values[0] == pytest.approx(1.0) and values[1] < 0.99


def test_aabb_fix_of_a_cube_spun_45_degrees_is_one_half():
    # The spun cube's camera-aligned hull has twice its volume and contains the other cube; the exact
    # IoU is the octagon case, 2 (sqrt 2 - 1) / (2 - 2 (sqrt 2 - 1)) = 1 / sqrt 2.
    spun = y_rotation(np.radians(45.0))
    assert camera_aabb_iou(spun, LEFT_T, CUBE, I3, LEFT_T, CUBE, symmetric=False) == pytest.approx(0.5, abs=1e-12)
    assert box_iou_3d(spun, LEFT_T, CUBE, I3, LEFT_T, CUBE) == pytest.approx(1 / np.sqrt(2), abs=1e-12)


def test_legacy_symmetric_sweep_is_20_steps_of_the_prediction():
    # Spun by 18 degrees (one NOCS step) a square-section box is recovered exactly; by 9 it is not.
    size = np.array([0.1, 0.1, 0.02])
    on_step = nocs_legacy_iou(y_rotation(np.radians(18)), LEFT_T, size, I3, LEFT_T, size, symmetric=True)
    off_step = nocs_legacy_iou(y_rotation(np.radians(9)), LEFT_T, size, I3, LEFT_T, size, symmetric=True)
    assert on_step == pytest.approx(1.0, abs=1e-9)
    assert off_step < 1.0 - 1e-6
