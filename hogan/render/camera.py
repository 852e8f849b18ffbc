"""Cameras: projection to rasterizer coordinates, OpenGL -> OpenCV, intrinsics under crop + resize.

Camera frame: OpenCV (x right, y down, z forward), metres. Intrinsics ``K`` follow the OpenCV
convention in which the *centre* of pixel ``(i, j)`` has integer coordinates ``(j, i)``. The
rasterizer (and everything in :mod:`hogan.render`) instead puts that centre at
``(j + 0.5, i + 0.5)``; :func:`project` applies the half-pixel shift so that its output can go
straight to :func:`hogan.render.rasterize`.
"""
from __future__ import annotations

from typing import Sequence, Tuple, Union

import numpy as np
import torch

from hogan.utils.checks import check_tensor

__all__ = [
    "project",
    "OPENGL_TO_OPENCV",
    "opengl_to_opencv_points",
    "opengl_to_opencv_pose",
    "crop_intrinsics",
    "crop_affine",
    "square_box",
]

#: ``diag(1, -1, -1)``: flips y and z to go from the OpenGL camera frame (x right, y up, looking
#: down -z, used by HO3D) to the OpenCV frame. It is its own inverse.
OPENGL_TO_OPENCV = np.diag([1.0, -1.0, -1.0])


def project(points: torch.Tensor, K: torch.Tensor, min_depth: float = 1e-9) -> torch.Tensor:
    """Project camera-space points to rasterizer screen coordinates.

    Args:
        points: ``(B, N, 3)`` float, OpenCV camera frame (x right, y down, z forward).
        K: ``(B, 3, 3)`` (or ``(3, 3)``, shared) OpenCV intrinsics (pixel centres at integers).
        min_depth: depths below this are clamped for the division only (the returned ``z``
            keeps the true value, so the rasterizer skips faces behind the camera).

    Returns:
        ``(B, N, 3)``: pixel ``x, y`` in the rasterizer convention (centre of pixel ``(i, j)`` at
        ``(j + 0.5, i + 0.5)``) and the camera depth ``z``. Differentiable. Without autograd the
        same values are computed in place in the matmul's output (no temporaries).
    """
    dims = check_tensor(points, "points", ("B", None, 3), "float")
    if K.dim() == 2:
        K = K[None].expand(points.shape[0], 3, 3)
    check_tensor(K, "K", (dims["B"], 3, 3), "float")
    K = K.to(points.dtype)
    cam = torch.matmul(points, K.transpose(1, 2))  # (B, N, 3): (fx x + s y + cx z, fy y + cy z, z)
    if torch.is_grad_enabled() and (points.requires_grad or K.requires_grad):
        z = points[..., 2:3]
        denom = torch.where(z.abs() < min_depth, torch.full_like(z, min_depth), z)
        xy = cam[..., :2] / denom + 0.5
        return torch.cat([xy, z], dim=-1)
    # Same values without autograd, in place: x / denom + 0.5, y / denom + 0.5, then z itself.
    z = points[..., 2]
    zc = z.contiguous()
    denom = torch.where(zc.abs() < min_depth, torch.full((), min_depth, dtype=zc.dtype, device=zc.device), zc)
    cam.div_(denom[..., None]).add_(0.5)
    cam[..., 2] = z
    return cam


def opengl_to_opencv_points(points):
    """Points ``(..., 3)`` in the OpenGL camera frame -> OpenCV frame (negate y and z).

    Accepts numpy arrays or tensors and returns the same type.
    """
    if isinstance(points, torch.Tensor):
        return points * points.new_tensor([1.0, -1.0, -1.0])
    pts = np.asarray(points, dtype=np.float64)
    if pts.shape[-1] != 3:
        raise ValueError(f"points must have shape (..., 3), got {pts.shape}")
    return pts * np.array([1.0, -1.0, -1.0])


def opengl_to_opencv_pose(rot, trans) -> Tuple[np.ndarray, np.ndarray]:
    """A rigid pose ``x_cam = R x + t`` in the OpenGL camera frame -> the same pose in OpenCV.

    Args:
        rot: ``(3, 3)`` rotation matrix (numpy or tensor).
        trans: ``(3,)`` translation (metres).

    Returns:
        ``(R_cv, t_cv) = (D R, D t)`` with ``D = diag(1, -1, -1)``, as float64 numpy arrays.
    """
    r = np.asarray(rot, dtype=np.float64).reshape(3, 3)
    t = np.asarray(trans, dtype=np.float64).reshape(3)
    return OPENGL_TO_OPENCV @ r, OPENGL_TO_OPENCV @ t


def _as_np(x):
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().numpy()
    return np.asarray(x)


def crop_intrinsics(K, box: Sequence[float], out_size: Union[int, Sequence[int]]):
    """Intrinsics of a crop of the image resized to ``out_size``.

    Args:
        K: ``(3, 3)`` OpenCV intrinsics of the full image (numpy or tensor; ``(B, 3, 3)`` tensors
            are accepted with one box for all).
        box: ``(x0, y0, w, h)`` of the crop in continuous image coordinates where the image spans
            ``[0, W] x [0, H]`` (the rasterizer convention; the crop may extend past the image).
        out_size: output size ``S`` or ``(H_out, W_out)``.

    Returns:
        The new ``K`` (same type as the input). With ``s_x = W_out / w`` and ``s_y = H_out / h``:
        ``fx' = s_x fx``, ``skew' = s_x skew``, ``cx' = s_x (cx + 0.5 - x0) - 0.5`` (and the same
        for y): a point projecting to OpenCV pixel ``u`` lands at ``s_x (u + 0.5 - x0) - 0.5``.
    """
    x0, y0, w, h = (float(v) for v in box)
    if w <= 0 or h <= 0:
        raise ValueError(f"box width and height must be positive, got {box!r}")
    oh, ow = (out_size, out_size) if np.isscalar(out_size) else (int(out_size[0]), int(out_size[1]))
    A = crop_affine(box, (oh, ow))
    M = np.vstack([A, [0.0, 0.0, 1.0]])
    if isinstance(K, torch.Tensor):
        return torch.matmul(torch.as_tensor(M, dtype=K.dtype, device=K.device), K)
    return M @ np.asarray(K, dtype=np.float64)


def crop_affine(box: Sequence[float], out_size: Union[int, Sequence[int]]) -> np.ndarray:
    """The ``2 x 3`` affine for ``cv2.warpAffine`` that cuts ``box`` out and resizes it.

    Same box convention as :func:`crop_intrinsics` (``(x0, y0, w, h)``, continuous coordinates,
    the image spans ``[0, W] x [0, H]``). It maps OpenCV pixel coordinates (centres at integers)
    of the source to those of the output: ``u' = s_x (u + 0.5 - x0) - 0.5``. So
    ``cv2.warpAffine(img, crop_affine(box, S), (S, S))`` and :func:`crop_intrinsics` agree.
    """
    x0, y0, w, h = (float(v) for v in box)
    oh, ow = (out_size, out_size) if np.isscalar(out_size) else (int(out_size[0]), int(out_size[1]))
    sx, sy = ow / w, oh / h
    return np.array([[sx, 0.0, sx * (0.5 - x0) - 0.5], [0.0, sy, sy * (0.5 - y0) - 0.5]])


def square_box(points_xy, scale: float = 1.3, min_size: float = 8.0) -> Tuple[float, float, float, float]:
    """A square box ``(x0, y0, s, s)`` around 2D points (rasterizer convention), enlarged by ``scale``.

    Args:
        points_xy: ``(N, 2)`` pixel coordinates (numpy or tensor); non-finite rows are ignored.
        scale: side = ``scale * max(extent_x, extent_y)``.
        min_size: lower bound on the side in pixels.
    """
    p = _as_np(points_xy).reshape(-1, 2).astype(np.float64)
    p = p[np.isfinite(p).all(1)]
    if p.shape[0] == 0:
        raise ValueError("square_box needs at least one finite point")
    lo, hi = p.min(0), p.max(0)
    centre = (lo + hi) / 2
    side = max(float((hi - lo).max()) * scale, min_size)
    return (float(centre[0] - side / 2), float(centre[1] - side / 2), side, side)
