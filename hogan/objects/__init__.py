"""Rigid objects: textured meshes (:class:`ObjectMesh`), YCB-Video loading and procedural stand-ins.

``load_object(name_or_path)`` is the one entry point: a registered procedural name
(:func:`list_procedural_objects`) gives the procedural object, anything else is looked up as a
YCB-Video model (``<root>/models/<name>/textured_simple.obj``, root from ``$HOGAN_YCB_ROOT``).
See :mod:`hogan.objects.mesh` for the mesh, UV and texture conventions and
:mod:`hogan.objects.decimate` for the seam-preserving decimation.
"""
from __future__ import annotations

import os
from typing import Optional, Union

from hogan.objects.decimate import closest_points_on_faces, decimate_mesh
from hogan.objects.mesh import ObjectMesh, merge_vertices
from hogan.objects.procedural import (
    DEFAULT_TEXTURE_SIZE, PROCEDURAL_OBJECTS, ProceduralSpec, generate_procedural_object,
    list_procedural_objects, load_procedural_object, register_procedural,
)
from hogan.objects.ycb import (
    DEXYCB_OBJECTS, DEXYCB_YCB_CLASSES, HO3D_OBJECTS, HOGAN_HO3D_OBJECTS, YCB_ROOT_ENV, load_ycb_object,
    load_ycb_points, resolve_ycb_folder, save_ycb_object,
)

__all__ = [
    "ObjectMesh", "merge_vertices", "closest_points_on_faces", "decimate_mesh",
    "PROCEDURAL_OBJECTS", "ProceduralSpec", "register_procedural", "list_procedural_objects",
    "generate_procedural_object", "load_procedural_object",
    "DEXYCB_YCB_CLASSES", "DEXYCB_OBJECTS", "HO3D_OBJECTS", "HOGAN_HO3D_OBJECTS", "YCB_ROOT_ENV",
    "resolve_ycb_folder", "load_ycb_object", "load_ycb_points", "save_ycb_object", "load_object",
]


def load_object(name_or_path: Union[str, os.PathLike], root: Optional[Union[str, os.PathLike]] = None,
                max_faces: Optional[int] = None, texture_size: Optional[int] = None) -> ObjectMesh:
    """Load a procedural object by name, or else a YCB-Video model.

    Args:
        name_or_path: a procedural name (e.g. ``"soup_can"``), a YCB name
            (``"005_tomato_soup_can"``) or a YCB object folder.
        root: YCB root (contains ``models/``), default ``$HOGAN_YCB_ROOT``; unused for procedural.
        max_faces: face budget (decimation / coarser tessellation), or None.
        texture_size: square texture side; None means 256 for procedural objects and the PNG's
            own size for YCB models.

    Returns:
        :class:`ObjectMesh` on the CPU.
    """
    if isinstance(name_or_path, str) and name_or_path in PROCEDURAL_OBJECTS:
        return load_procedural_object(name_or_path, max_faces=max_faces,
                                      texture_size=DEFAULT_TEXTURE_SIZE if texture_size is None else texture_size)
    return load_ycb_object(name_or_path, root=root, max_faces=max_faces, texture_size=texture_size)
