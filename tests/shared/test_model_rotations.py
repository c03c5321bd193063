"""Torch rotation ops against the NumPy reference, every representation's round trip, noisy recovery,
symmetric handling, and FVR's parameters (R6D as its special case)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from fsnet.shared.geometry import rotations as npr
from fsnet.shared.model.config import RotationConfig
from fsnet.shared.model.representations import fvr_frame, make_representation, representation_forms
from fsnet.shared.model.rotation_ops import (
    axis_angle_to_matrix,
    euler_zyx_to_matrix,
    matrix_to_axis_angle,
    matrix_to_euler_zyx,
    matrix_to_quaternion_xyzw,
    matrix_to_rotation_6d,
    nearest_rotation,
    procrustes_rotation,
    quaternion_xyzw_to_matrix,
    rotation_aligning,
    rotation_from_y_axis,
    symmetric_canonical_rotation,
)
from tests.common import assert_close

SYMMETRIC = torch.tensor([True, True, False, True, False, False])  # bottle bowl camera can laptop mug
JOINT_AND_DECOUPLED = representation_forms()


def _rotations(n, seed=0):
    return torch.from_numpy(npr.random_rotations(n, np.random.default_rng(seed)))


def _geodesic_deg(a, b):
    return npr.geodesic_angle_deg(a.detach().numpy(), b.detach().numpy())


def _is_proper(R):
    return npr.is_rotation_matrix(R.detach().numpy(), atol=1e-9)


def test_conversions_match_numpy_reference():
    R = _rotations(200)
    Rn = R.numpy()
    assert_close(matrix_to_quaternion_xyzw(R), npr.matrix_to_quaternion_xyzw(Rn), atol=1e-12)
    q = torch.randn(50, 4, dtype=torch.float64)
    assert_close(quaternion_xyzw_to_matrix(q), npr.quaternion_xyzw_to_matrix(q.numpy()), atol=1e-12)
    assert_close(matrix_to_axis_angle(R), npr.matrix_to_axis_angle(Rn), atol=1e-9)
    aa = torch.randn(50, 3, dtype=torch.float64)
    assert_close(axis_angle_to_matrix(aa), npr.axis_angle_to_matrix(aa.numpy()), atol=1e-12)
    assert_close(torch.rad2deg(matrix_to_euler_zyx(R)), npr.yaw_pitch_roll_deg(Rn), atol=1e-9)
    assert_close(euler_zyx_to_matrix(matrix_to_euler_zyx(R)), Rn, atol=1e-12)
    assert_close(matrix_to_rotation_6d(R), npr.matrix_to_rotation_6d(Rn), atol=0)
    a, b = torch.randn(40, 3, dtype=torch.float64), torch.randn(40, 3, dtype=torch.float64)
    assert_close(rotation_aligning(a, b), npr.rotation_aligning(a.numpy(), b.numpy()), atol=1e-9)


def test_axis_angle_near_zero_is_smooth():
    tiny = torch.tensor([[1e-9, -2e-9, 5e-10]], dtype=torch.float64, requires_grad=True)
    R = axis_angle_to_matrix(tiny)
    assert_close(R.detach(), np.eye(3)[None], atol=1e-8)
    (grad,) = torch.autograd.grad(R[0, 0, 1], tiny)
    assert torch.isfinite(grad).all()


def test_procrustes_matches_numpy_and_never_assumes_orthogonality():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(30, 4, 3))
    b = rng.normal(size=(30, 4, 3))  # arbitrary, not a rotated copy
    w = rng.uniform(0.1, 2.0, size=(30, 4))
    got = procrustes_rotation(torch.from_numpy(a), torch.from_numpy(b), torch.from_numpy(w))
    assert_close(got, npr.rotation_from_vectors(a, b, w), atol=1e-9)
    assert _is_proper(got)
    reflection = torch.from_numpy(np.diag([1.0, 1.0, -1.0]))[None]  # det -1 input
    assert _is_proper(nearest_rotation(reflection))


def test_rotation_from_y_axis_and_symmetric_canonical():
    R = _rotations(100, seed=1)
    canon = symmetric_canonical_rotation(R)
    assert _is_proper(canon)
    assert_close(canon[..., :, 1], R[..., :, 1], atol=1e-9)  # same symmetry axis
    spin = torch.from_numpy(npr.axis_angle_to_matrix(np.array([0.0, 1.3, 0.0])))
    assert_close(symmetric_canonical_rotation(R @ spin), canon, atol=1e-9)  # invariant under Y spins
    up = torch.tensor([[0.0, -2.0, 0.0]], dtype=torch.float64)  # straight up in the image
    assert_close(rotation_from_y_axis(up), np.diag([1.0, -1.0, -1.0])[None], atol=1e-12)


@pytest.mark.parametrize("name,decoupled", JOINT_AND_DECOUPLED)
def test_round_trip_every_representation(name, decoupled):
    rep = make_representation(RotationConfig(name=name, decoupled=decoupled), SYMMETRIC)
    R = _rotations(120, seed=2)
    category = torch.tensor([2, 4, 5]).repeat(40)  # asymmetric categories
    target, mask = rep.encode(R, category, torch.zeros(120, dtype=torch.bool))
    assert target.shape == (120, rep.dim) and mask.all()
    assert sum(rep.groups) == rep.dim
    if not decoupled:
        assert len(rep.groups) == 1
    decoded = rep.decode(target, category)
    assert _is_proper(decoded)
    assert np.max(_geodesic_deg(decoded, R)) < 1e-5


@pytest.mark.parametrize("name,decoupled", JOINT_AND_DECOUPLED)
def test_recovery_from_noisy_predictions(name, decoupled):
    rep = make_representation(RotationConfig(name=name, decoupled=decoupled, length_g=2.0, length_r=2.0,
                                             theta_g_deg=30.0, theta_r_deg=60.0), SYMMETRIC)
    R = _rotations(300, seed=3)
    category = torch.full((300,), 2)
    target, _ = rep.encode(R, category, torch.zeros(300, dtype=torch.bool))
    g = torch.Generator().manual_seed(0)
    noisy = target + 0.02 * target.abs().mean() * torch.randn(target.shape, generator=g, dtype=target.dtype)
    decoded = rep.decode(noisy, category)
    assert _is_proper(decoded)  # whatever the noise: orthonormal, det +1
    assert np.median(_geodesic_deg(decoded, R)) < 5.0
    garbage = rep.decode(torch.randn(target.shape, generator=g, dtype=target.dtype), category)
    assert _is_proper(garbage)


def test_decoupled_groups_follow_the_paper():
    groups = {(n, d): make_representation(RotationConfig(name=n, decoupled=d), SYMMETRIC).groups
              for n, d in JOINT_AND_DECOUPLED}
    assert groups[("fvr", True)] == (6, 6)  # green (start, end), red (start, end)
    assert groups[("r6d", True)] == (3, 3)
    assert groups[("quaternion", True)] == (1, 1, 1, 1)
    assert groups[("euler", True)] == (1, 1, 1)
    assert groups[("axis_angle", True)] == (3, 1)  # vector part and length
    assert groups[("fvr", False)] == (12,) and groups[("matrix", False)] == (9,)
    assert groups[("corners", False)] == (24,)


@pytest.mark.parametrize("name", ["fvr", "r6d"])
def test_symmetric_categories_use_the_green_vector_only(name):
    rep = make_representation(RotationConfig(name=name), SYMMETRIC)
    R = _rotations(50, seed=4)
    bottle = torch.zeros(50, dtype=torch.long)
    target, mask = rep.encode(R, bottle, torch.ones(50, dtype=torch.bool))
    green_slice, red_slice = (slice(0, 6), slice(6, 12)) if name == "fvr" else (slice(3, 6), slice(0, 3))
    assert mask[:, green_slice].all() and not mask[:, red_slice].any()  # red carries no loss
    scrambled = target.clone()
    scrambled[:, red_slice] = torch.randn(50, red_slice.stop - red_slice.start, dtype=target.dtype)
    decoded = rep.decode(scrambled, bottle)
    assert _is_proper(decoded)
    # The Y axis comes from green alone, exactly, whatever red says.
    assert np.max(npr.y_axis_angle_deg(decoded.numpy(), R.numpy())) < 1e-5
    assert_close(decoded, rep.decode(target, bottle), atol=1e-9)


def test_hidden_handle_mug_masks_red_and_keeps_green():
    rep = make_representation(RotationConfig(name="fvr"), SYMMETRIC)
    R = _rotations(4, seed=5)
    mug = torch.full((4,), 5)
    hidden = torch.tensor([True, False, True, False])
    _, mask = rep.encode(R, mug, hidden)
    assert mask[:, :6].all()
    assert torch.equal(mask[:, 6:].all(dim=1), ~hidden)
    tilted = make_representation(RotationConfig(name="fvr", theta_r_deg=30.0), SYMMETRIC)
    _, mask = tilted.encode(R, mug, hidden)
    # A tilted green of a mug is not on its symmetry axis: undefined when the handle is hidden.
    assert torch.equal(mask.all(dim=1), ~hidden) and not mask[hidden].any()


@pytest.mark.parametrize("name", ["quaternion", "euler", "axis_angle", "matrix", "corners"])
def test_symmetric_targets_are_invariant_to_spins_about_y(name):
    rep = make_representation(RotationConfig(name=name, decoupled=False), SYMMETRIC)
    R = _rotations(30, seed=6)
    spin = torch.from_numpy(npr.axis_angle_to_matrix(np.array([0.0, 2.1, 0.0])))
    can = torch.full((30,), 3)
    sym = torch.ones(30, dtype=torch.bool)
    a, _ = rep.encode(R, can, sym)
    b, _ = rep.encode(R @ spin, can, sym)
    assert_close(a, b, atol=1e-9)
    assert np.max(npr.y_axis_angle_deg(rep.decode(a, can).numpy(), R.numpy())) < 1e-5


def test_fvr_canonical_vectors_orthogonal_for_every_parameter():
    for theta_r in range(0, 360, 30):
        for theta_g in range(0, 360, 30):
            Q = fvr_frame(theta_r, theta_g)
            assert npr.is_rotation_matrix(Q.numpy(), atol=1e-12)
            green, red = Q[:, 1], Q[:, 0]
            assert abs(float(green @ red)) < 1e-12
            # theta_r turns green about red (+X); theta_g then turns red about the tilted green.
            tr = math.radians(theta_r)
            assert_close(green, [0.0, math.cos(tr), math.sin(tr)], atol=1e-12)
            aa = green.numpy() * math.radians(theta_g)
            assert_close(red, npr.axis_angle_to_matrix(aa) @ np.array([1.0, 0.0, 0.0]), atol=1e-12)
    rep = make_representation(RotationConfig(name="fvr", theta_r_deg=40, theta_g_deg=110, length_g=50,
                                             length_r=200), SYMMETRIC)
    target, _ = rep.encode(_rotations(20, seed=7), torch.full((20,), 4), torch.zeros(20, dtype=torch.bool))
    green, red = rep.vectors(target)
    assert_close((green * red).sum(-1), np.zeros(20), atol=1e-9)
    assert_close(green.norm(dim=-1), np.full(20, 50.0), atol=1e-9)
    assert_close(red.norm(dim=-1), np.full(20, 200.0), atol=1e-9)


def test_fvr_with_zero_angles_and_unit_lengths_is_r6d():
    fvr = make_representation(RotationConfig(name="fvr"), SYMMETRIC)
    r6d = make_representation(RotationConfig(name="r6d"), SYMMETRIC)
    R = _rotations(40, seed=8)
    category = torch.arange(40) % 6
    sym = torch.rand(40, generator=torch.Generator().manual_seed(1)) < 0.3
    t_fvr, m_fvr = fvr.encode(R, category, sym)
    t_r6d, m_r6d = r6d.encode(R, category, sym)
    # FVR's end points are R6D's two columns (green = R e_y, red = R e_x); its start points are zero.
    assert_close(t_fvr[:, 3:6], t_r6d[:, 3:6], atol=0)
    assert_close(t_fvr[:, 9:12], t_r6d[:, 0:3], atol=0)
    assert (t_fvr[:, 0:3] == 0).all() and (t_fvr[:, 6:9] == 0).all()
    assert torch.equal(m_fvr[:, 3:6], m_r6d[:, 3:6]) and torch.equal(m_fvr[:, 9:12], m_r6d[:, 0:3])
    # The same end-point predictions with zero start points give the same rotation.
    ends = t_r6d + 0.1 * torch.randn(t_r6d.shape, generator=torch.Generator().manual_seed(2), dtype=t_r6d.dtype)
    as_fvr = torch.zeros_like(t_fvr)
    as_fvr[:, 3:6], as_fvr[:, 9:12] = ends[:, 3:6], ends[:, 0:3]
    assert_close(fvr.decode(as_fvr, category), r6d.decode(ends, category), atol=1e-12)


def test_fvr_start_points_are_used():
    """Robust vector-fashion estimation: a common offset of start and end does not move the rotation."""
    rep = make_representation(RotationConfig(name="fvr"), SYMMETRIC)
    R = _rotations(10, seed=9)
    category = torch.full((10,), 2)
    target, _ = rep.encode(R, category, torch.zeros(10, dtype=torch.bool))
    shifted = target + torch.tensor([0.3, -0.2, 0.5] * 4, dtype=target.dtype)
    assert np.max(_geodesic_deg(rep.decode(shifted, category), R)) < 1e-5


def test_invalid_representation_configs_are_refused():
    from fsnet.shared.model.config import FSNetConfig

    with pytest.raises(ValueError, match="joint"):
        FSNetConfig(rotation=RotationConfig(name="matrix", decoupled=True))
    with pytest.raises(ValueError, match="rotation.name: 'rodrigues' is not one of"):
        FSNetConfig(rotation=RotationConfig(name="rodrigues"))
