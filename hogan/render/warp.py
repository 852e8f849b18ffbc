"""Sampling images at pixel positions: the one ``grid_sample`` convention of the project.

Positions are continuous pixel coordinates ``(x, y)`` of the *sampled* image, x right, y down,
the centre of pixel ``(i, j)`` at ``(j + 0.5, i + 0.5)`` (the rasterizer's convention). They
map to ``grid_sample``'s normalised grid with ``align_corners=False``:
``g = 2 * x / W - 1``, so ``x = 0`` is the left border of the image and ``x = W`` the right one.

Flows are stored as ``(B, 2, H, W)`` tensors of *pixel* displacements ``(dx, dy)`` (channel 0 is
x): ``flow_a<-b`` at pixel ``p`` of image ``b`` says that the same surface point is at
``p + flow`` in image ``a``, so ``warp_by_flow(image_a, flow)`` resamples ``a`` onto ``b``'s grid.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from hogan.utils.checks import check_tensor

__all__ = ["pixel_grid", "pixel_to_grid", "grid_to_pixel", "sample_at", "warp_by_flow", "resize_flow"]


def pixel_grid(height: int, width: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """Pixel-centre coordinates ``(H, W, 2)``: ``[i, j] = (j + 0.5, i + 0.5)``."""
    ys = torch.arange(height, device=device, dtype=dtype) + 0.5
    xs = torch.arange(width, device=device, dtype=dtype) + 0.5
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    return torch.stack([gx, gy], -1)


def pixel_to_grid(xy: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Pixel coordinates ``(..., 2)`` of an ``H x W`` image -> ``grid_sample`` units (align_corners=False)."""
    scale = xy.new_tensor([2.0 / width, 2.0 / height])
    return xy * scale - 1.0


def grid_to_pixel(grid: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Inverse of :func:`pixel_to_grid`."""
    scale = grid.new_tensor([width / 2.0, height / 2.0])
    return (grid + 1.0) * scale


def sample_at(image: torch.Tensor, xy: torch.Tensor, mode: str = "bilinear",
              padding_mode: str = "zeros") -> torch.Tensor:
    """Sample ``image`` at pixel positions.

    Args:
        image: ``(B, C, H, W)`` float.
        xy: ``(B, Ho, Wo, 2)`` float, pixel coordinates ``(x, y)`` in ``image`` (pixel-centre
            convention above).
        mode, padding_mode: passed to ``grid_sample`` (``align_corners=False``).

    Returns:
        ``(B, C, Ho, Wo)``. Differentiable with respect to ``image`` and ``xy``.
    """
    check_tensor(image, "image", ("B", None, None, None), "float")
    check_tensor(xy, "xy", (image.shape[0], None, None, 2), "float")
    grid = pixel_to_grid(xy.to(image.dtype), image.shape[2], image.shape[3])
    return F.grid_sample(image, grid, mode=mode, padding_mode=padding_mode, align_corners=False)


def warp_by_flow(image: torch.Tensor, flow: torch.Tensor, mode: str = "bilinear",
                 padding_mode: str = "zeros") -> torch.Tensor:
    """Resample ``image`` (``(B, C, H, W)``) along a pixel flow ``(B, 2, H, W)``.

    Output pixel ``p`` takes ``image`` at ``p + flow[:, :, p]`` (pixel units; see module docs).
    The flow must be at the resolution of the output; ``image`` may have another size only if
    the flow is expressed in ``image``'s pixels.
    """
    check_tensor(flow, "flow", (image.shape[0], 2, None, None), "float")
    h, w = flow.shape[2], flow.shape[3]
    base = pixel_grid(h, w, device=flow.device, dtype=flow.dtype)
    xy = base[None] + flow.permute(0, 2, 3, 1)
    return sample_at(image, xy, mode=mode, padding_mode=padding_mode)


def resize_flow(flow: torch.Tensor, size) -> torch.Tensor:
    """Resize a pixel flow ``(B, 2, H, W)`` to ``size = (h, w)``, rescaling its values to the new pixels.

    Values are multiplied by ``w / W`` (x) and ``h / H`` (y): a displacement of ``d`` pixels at
    full resolution is ``d * w / W`` pixels at the new one. Resampling uses area averaging when
    shrinking by an integer factor and bilinear (align_corners=False) otherwise.
    """
    check_tensor(flow, "flow", (None, 2, None, None), "float")
    h0, w0 = flow.shape[2], flow.shape[3]
    h, w = int(size[0]), int(size[1])
    if (h0, w0) == (h, w):
        return flow
    if h0 % h == 0 and w0 % w == 0:
        out = F.avg_pool2d(flow, kernel_size=(h0 // h, w0 // w))
    else:
        out = F.interpolate(flow, size=(h, w), mode="bilinear", align_corners=False)
    scale = flow.new_tensor([w / w0, h / h0]).view(1, 2, 1, 1)
    return out * scale
