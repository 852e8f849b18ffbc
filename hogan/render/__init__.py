"""Geometry core: projection, rasterization, warping and the unified UV surface space.

Conventions shared by the whole package (details in each module):

* screen / image coordinates: continuous pixels, x right, y down, the centre of pixel
  ``(i, j)`` at ``(j + 0.5, i + 0.5)``; the image spans ``[0, W] x [0, H]``;
* camera frame: OpenCV (x right, y down, z forward), metres; ``K`` in the OpenCV convention;
* ``grid_sample`` is always called with ``align_corners=False`` through :mod:`hogan.render.warp`;
* flows are ``(B, 2, H, W)`` pixel displacements ``(dx, dy)``.

The unified surface space: :mod:`hogan.render.atlas` (the atlas layout, charts, per-face codes)
and :mod:`hogan.render.surface` (the per-batch maps, indexed by paper equation in its docstring).
"""
from hogan.render.camera import (
    OPENGL_TO_OPENCV,
    crop_affine,
    crop_intrinsics,
    opengl_to_opencv_points,
    opengl_to_opencv_pose,
    project,
    square_box,
)
from hogan.render.raster import Fragments, interpolate, interpolate_face_attrs, rasterize, rasterize_naive
from hogan.render.warp import grid_to_pixel, pixel_grid, pixel_to_grid, resize_flow, sample_at, warp_by_flow
from hogan.render.atlas import AtlasPart, SurfaceAtlas, hand_atlas_part, object_atlas_part, texture_to_chart
from hogan.render.surface import (
    SurfaceMaps,
    atlas_to_image,
    build_surface_maps,
    flow_maps,
    part_masks,
    source_to_atlas,
    topology_maps,
)

__all__ = [
    "Fragments", "rasterize", "rasterize_naive", "interpolate", "interpolate_face_attrs",
    "project", "OPENGL_TO_OPENCV", "opengl_to_opencv_points", "opengl_to_opencv_pose",
    "crop_intrinsics", "crop_affine", "square_box",
    "pixel_grid", "pixel_to_grid", "grid_to_pixel", "sample_at", "warp_by_flow", "resize_flow",
    "AtlasPart", "SurfaceAtlas", "hand_atlas_part", "object_atlas_part", "texture_to_chart",
    "SurfaceMaps", "build_surface_maps", "source_to_atlas", "atlas_to_image", "topology_maps", "flow_maps",
    "part_masks",
]
