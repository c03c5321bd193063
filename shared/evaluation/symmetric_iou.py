"""3D IoU of an object symmetric about its Y axis: the best IoU over rotations of the prediction about Y.

CONVENTIONS
- Poses are ``R_cam_from_obj`` (3, 3) and ``t`` (3,) in metres, sizes (3,) in metres, as in
  shared/evaluation/box_iou.py. Angles are in radians inside, degrees in names ending ``_deg``.
- ``Ry(theta)`` is the right-handed rotation by ``theta`` about the object's own +Y axis; the
  prediction spun by ``theta`` is the pose ``(R_pred @ Ry(theta), t_pred)``.

Why a maximum: for a body of revolution (bottle, bowl, can, and a mug whose handle is hidden) the
ground-truth X and Z axes are a labelling choice that no image can reveal, so the ground-truth box
is itself only defined up to a rotation about Y. The fair score of a prediction is its IoU with the
best-aligned member of that family: ``max_theta IoU(box(R_pred Ry(theta), t_pred, s_pred), box_gt)``.
Spinning the prediction or the ground truth about its own Y axis gives the same family when the
two Y axes agree; we spin the prediction, as the NOCS evaluation code does.

How the maximum is found: a box is unchanged by a half turn about its Y axis, and by a quarter
turn when its X and Z extents are equal, so one period of ``theta`` (pi or pi/2) covers every
distinct box. ``IoU(theta)`` is continuous and piecewise smooth; it is sampled on a grid over that
period (default 2 degrees), and the best grid points are then refined by bounded Brent search on
their neighbouring interval to ``xatol`` (default 1e-7 rad). The result is never below the grid
maximum, and it recovers the exact optimum (IoU 1 for a spun copy of the ground truth) where the
NOCS code, with 20 steps of 18 degrees over the full turn, can miss it by up to 9 degrees.
The grid's IoUs come from one compiled call (numba, the kernel of shared/evaluation/box_iou.py).
"""

from __future__ import annotations

import numba
import numpy as np
from scipy.optimize import minimize_scalar

from fsnet.shared.evaluation.box_iou import checked, iou_kernel

#: Default grid step of the sweep, degrees.
SWEEP_STEP_DEG = 2.0
#: How many of the best grid points are refined.
REFINE_TOP_K = 3


def y_rotation(theta_rad: float) -> np.ndarray:
    """``Ry(theta)``: the (3, 3) rotation by ``theta_rad`` about +Y (right-handed)."""
    c, s = np.cos(theta_rad), np.sin(theta_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@numba.njit(cache=True, nogil=True)
def _spun_ious(rotation_pred, translation_pred_m, size_pred_m, rotation_gt, translation_gt_m, size_gt_m, thetas_rad
               ):  # pragma: no cover - compiled
    """(K,) exact IoUs of the prediction spun by each of ``thetas_rad`` (K,) with the ground truth."""
    out = np.empty(thetas_rad.shape[0])
    spun = np.empty((3, 3))
    for n in range(thetas_rad.shape[0]):
        c, s = np.cos(thetas_rad[n]), np.sin(thetas_rad[n])
        for i in range(3):  # R_pred @ y_rotation(theta)
            spun[i, 0] = rotation_pred[i, 0] * c - rotation_pred[i, 2] * s
            spun[i, 1] = rotation_pred[i, 1]
            spun[i, 2] = rotation_pred[i, 0] * s + rotation_pred[i, 2] * c
        out[n] = iou_kernel(spun, translation_pred_m, size_pred_m, rotation_gt, translation_gt_m, size_gt_m)
    return out


def symmetric_box_iou_3d(rotation_pred: np.ndarray, translation_pred_m: np.ndarray, size_pred_m: np.ndarray,
                         rotation_gt: np.ndarray, translation_gt_m: np.ndarray, size_gt_m: np.ndarray,
                         step_deg: float = SWEEP_STEP_DEG, xatol_rad: float = 1e-7) -> tuple[float, float]:
    """Best exact IoU over rotations of the predicted box about its own Y axis.

    Args:
        rotation_pred, rotation_gt: (3, 3) ``R_cam_from_obj``.
        translation_pred_m, translation_gt_m: (3,) box centres, camera frame, metres.
        size_pred_m, size_gt_m: (3,) box extents, metres.
        step_deg: grid step of the sweep, degrees.
        xatol_rad: absolute tolerance on the refined angle, radians.
    Returns:
        ``(iou, theta_deg)``: the best IoU in [0, 1] and the spin of the prediction that reaches it,
        in [0, 180) degrees.
    """
    boxes = tuple(np.ascontiguousarray(x, dtype=np.float64) for x in (
        rotation_pred, translation_pred_m, size_pred_m, rotation_gt, translation_gt_m, size_gt_m))
    size_pred = boxes[2]
    period = np.pi / 2 if np.isclose(size_pred[0], size_pred[2], rtol=1e-12, atol=0.0) else np.pi

    def iou_at(theta: float) -> float:
        return checked(_spun_ious(*boxes, np.array([theta]))[0])

    n = max(int(np.ceil(np.degrees(period) / step_deg)), 4)
    grid = np.arange(n) * (period / n)
    values = _spun_ious(*boxes, grid)
    checked(values.sum())  # a NaN anywhere is an overflow
    best_iou, best_theta = float(values.max()), float(grid[np.argmax(values)])
    h = period / n
    for k in np.argsort(-values, kind="stable")[:REFINE_TOP_K]:
        res = minimize_scalar(lambda t: -iou_at(t), bounds=(grid[k] - h, grid[k] + h), method="bounded",
                              options={"xatol": xatol_rad})
        if -res.fun > best_iou:
            best_iou, best_theta = float(-res.fun), float(res.x)
    return best_iou, float(np.degrees(best_theta % np.pi))
