"""Texture coordinates (UV maps) for the MANO mesh.

Two sources, in order of preference (:func:`mano_uv`):

1. the official "MANO UV mapping" file ``MANO_UV_right.obj`` / ``MANO_UV_left.obj`` (MANO website,
   licence required; HOGAN's own code reads it): 778 ``v``, 891 ``vt`` and 1538 faces
   ``f v/vt/vn`` whose vertex indices equal MANO's ``f``; the UVs have their own indices because
   of the seams (:func:`read_mano_uv_obj`);
2. otherwise a deterministic atlas computed with xatlas from the template mesh and cached on
   disk (:func:`compute_uv_atlas`).

Convention (both sources): ``uvs (T, 2)`` float32 in ``[0, 1]``, ``(u, v)`` as in OBJ ``vt``, the
origin at the *bottom*-left of the texture image, so texel row ``= (1 - v) * H``, column
``= u * W``; ``face_uvs (F, 3)`` int64 indexes ``uvs`` per face corner, in the order of the
mesh's faces (``faces[f, k]`` and ``face_uvs[f, k]`` describe the same corner).
"""
from __future__ import annotations

import hashlib
import io
import logging
import os
import warnings
from typing import Optional, Tuple, Union

import numpy as np
import torch

from hogan.hand.mano import MANO_ENV_VAR, MANO_SUBFOLDERS
from hogan.utils.io import atomic_write_bytes

__all__ = ["read_mano_uv_obj", "compute_uv_atlas", "mano_uv", "find_mano_uv_obj", "default_cache_dir"]

_LOG = logging.getLogger(__name__)
_ATLAS_FORMAT = 1  # bump when the atlas computation changes, to invalidate caches
_ATLAS_TEXELS = 1024  # packing resolution (texels across the atlas) ...
_ATLAS_GUTTER = 4  # ... and the gap kept around each chart at that resolution
ArrayLike = Union[np.ndarray, torch.Tensor]


def _as_numpy(x: ArrayLike, name: str) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().numpy()
    if isinstance(x, np.ndarray):
        return x
    raise TypeError(f"{name} must be a numpy array or a torch tensor, got {type(x).__name__}")


def _obj_index(token: str, count: int, what: str, path: str, lineno: int) -> int:
    try:
        i = int(token)
    except ValueError:
        raise ValueError(f"{path}:{lineno}: bad {what} index {token!r}") from None
    # OBJ indices are 1-based; negative ones count back from the last element read so far.
    i = i - 1 if i > 0 else count + i if i < 0 else -1
    if not 0 <= i < count:
        raise ValueError(f"{path}:{lineno}: {what} index {token} is out of range (1..{count} defined so far)")
    return i


def read_mano_uv_obj(
    path: Union[str, os.PathLike], faces: Optional[ArrayLike] = None
) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read the official ``MANO_UV_right.obj`` (or any triangle OBJ with ``vt`` per corner).

    Accepts ``v``, ``vt``, ``vn`` and ``f`` lines (faces ``v/vt`` or ``v/vt/vn``; 1-based or
    negative indices); comments, blank lines, ``o``, ``g``, ``s``, ``usemtl`` and ``mtllib`` are
    ignored.

    Args:
        path: the OBJ file.
        faces: optional ``(F, 3)`` integer vertex indices (e.g. ``MANOLayer.faces``); the
            file's face vertex indices must equal them.

    Returns:
        ``(uvs (T, 2) float32 in [0, 1], face_uvs (F, 3) int64 in [0, T), faces (F, 3) int64)``,
        0-based; for the official file ``T = 891``, ``F = 1538``. ``v`` is bottom-up (OBJ).

    Raises:
        FileNotFoundError; ValueError naming the file and line for malformed content, for UVs
        outside ``[0, 1]``, for a face without UV indices, or when ``faces`` differs.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(
            f"MANO UV file not found: {path!r}. The official 'MANO_UV_right.obj' comes with the MANO "
            "downloads (https://mano.is.tue.mpg.de, 'MANO UV mapping'); without it use "
            "hogan.hand.uv.compute_uv_atlas."
        )
    n_v = 0
    uvs, vfaces, tfaces = [], [], []
    with open(path, "r", encoding="utf-8", errors="replace") as fh:
        for lineno, line in enumerate(fh, 1):
            parts = line.split()
            if not parts or parts[0].startswith("#"):
                continue
            tag = parts[0]
            if tag == "v":
                n_v += 1
            elif tag == "vt":
                try:
                    uvs.append((float(parts[1]), float(parts[2])))
                except (IndexError, ValueError):
                    raise ValueError(f"{path}:{lineno}: a 'vt' line needs two numbers u v, "
                                     f"got {line.strip()!r}") from None
            elif tag == "f":
                corners = parts[1:]
                if len(corners) != 3:
                    raise ValueError(f"{path}:{lineno}: only triangles are supported, got {len(corners)} corners")
                vi, ti = [], []
                for corner in corners:
                    fields = corner.split("/")
                    if len(fields) < 2 or not fields[1]:
                        raise ValueError(f"{path}:{lineno}: face corner {corner!r} has no UV index "
                                         "(need v/vt or v/vt/vn)")
                    vi.append(_obj_index(fields[0], n_v, "vertex", path, lineno))
                    ti.append(_obj_index(fields[1], len(uvs), "vt", path, lineno))
                vfaces.append(vi)
                tfaces.append(ti)
            elif tag in ("vn", "vp", "o", "g", "s", "usemtl", "mtllib", "l"):
                continue
            else:
                raise ValueError(f"{path}:{lineno}: unsupported OBJ statement {tag!r}")
    if not vfaces:
        raise ValueError(f"{path}: no faces")
    uv = np.asarray(uvs, dtype=np.float32).reshape(-1, 2)
    if uv.size and (uv.min() < -1e-6 or uv.max() > 1 + 1e-6):
        raise ValueError(f"{path}: UVs must lie in [0, 1], got [{uv.min()}, {uv.max()}]")
    face_uvs = np.asarray(tfaces, dtype=np.int64)
    obj_faces = np.asarray(vfaces, dtype=np.int64)
    if faces is not None:
        want = _as_numpy(faces, "faces").astype(np.int64)
        if want.shape != obj_faces.shape or not np.array_equal(want, obj_faces):
            raise ValueError(
                f"{path}: the face vertex indices ({obj_faces.shape}) differ from the given faces "
                f"({want.shape}); this UV file does not belong to this mesh (for the left hand use "
                "MANO_UV_left.obj)"
            )
    return np.clip(uv, 0.0, 1.0), face_uvs, obj_faces


def default_cache_dir() -> str:
    """``$HOGAN_CACHE_DIR/uv_atlas``, or ``~/.cache/hogan/uv_atlas`` when the variable is unset."""
    root = os.environ.get("HOGAN_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "hogan")
    return os.path.join(root, "uv_atlas")


def _atlas_key(verts: np.ndarray, faces: np.ndarray, padding: float, xatlas_version: str) -> str:
    h = hashlib.sha256()
    h.update(f"hogan-uv-atlas/{_ATLAS_FORMAT}/xatlas-{xatlas_version}/{padding!r}/"
             f"{_ATLAS_TEXELS}/{_ATLAS_GUTTER}/{verts.shape}/{faces.shape}".encode())
    h.update(np.ascontiguousarray(verts, dtype="<f4").tobytes())
    h.update(np.ascontiguousarray(faces, dtype="<i8").tobytes())
    return h.hexdigest()[:32]


def _import_xatlas():
    try:
        import xatlas
    except ImportError as exc:
        raise ImportError(
            "compute_uv_atlas needs the 'xatlas' package (pip install xatlas), or pass the official "
            "MANO_UV_right.obj to mano_uv / read_mano_uv_obj"
        ) from exc
    return xatlas


def _run_xatlas(verts: np.ndarray, faces: np.ndarray, padding: float) -> Tuple[np.ndarray, np.ndarray]:
    xatlas = _import_xatlas()
    tri = verts[faces].astype(np.float64)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    if not area > 0:
        raise ValueError("compute_uv_atlas: the mesh has zero surface area")
    atlas = xatlas.Atlas()
    atlas.add_mesh(np.ascontiguousarray(verts, dtype=np.float32), np.ascontiguousarray(faces, dtype=np.uint32))
    pack = xatlas.PackOptions()
    pack.padding = _ATLAS_GUTTER
    pack.bilinear = True
    pack.resolution = 0  # one atlas whose size follows texels_per_unit
    # Half of the target square's texels are covered at this scale, the rest is packing slack.
    pack.texels_per_unit = float(np.sqrt(0.5 * _ATLAS_TEXELS ** 2 / area))
    atlas.generate(xatlas.ChartOptions(), pack)
    if atlas.atlas_count != 1:
        raise RuntimeError(f"xatlas produced {atlas.atlas_count} atlases; expected one")
    vmapping, indices, uv = atlas[0]
    indices = np.asarray(indices, dtype=np.int64)
    if indices.shape != faces.shape or not np.array_equal(np.asarray(vmapping, np.int64)[indices], faces):
        raise RuntimeError("xatlas changed the face order or dropped faces; cannot map its UVs to the mesh")
    # xatlas normalises u and v by the atlas width and height separately; undo that so that a
    # single scale keeps the charts' aspect (no texture stretch), then fit into [pad, 1 - pad].
    px = np.asarray(uv, dtype=np.float64) * np.array([atlas.width, atlas.height], dtype=np.float64)
    lo = px.min(axis=0)
    extent = float((px.max(axis=0) - lo).max())
    uvs = padding + (1.0 - 2.0 * padding) * (px - lo) / extent
    return np.clip(uvs, 0.0, 1.0).astype(np.float32), indices


def compute_uv_atlas(
    verts: ArrayLike,
    faces: ArrayLike,
    cache_dir: Optional[Union[str, os.PathLike]] = None,
    padding: float = 0.01,
    use_cache: bool = True,
) -> Tuple[np.ndarray, np.ndarray]:
    """Unwrap a triangle mesh into a UV atlas with xatlas (deterministic, cached on disk).

    Charts are cut and packed by xatlas without overlap, with a gutter of about 4 texels of a
    1024-texel texture around each chart; one uniform scale maps the packed atlas into
    ``[padding, 1 - padding]`` (so charts keep their aspect).

    Args:
        verts: ``(V, 3)`` float vertex positions (any unit; the template / rest pose is best).
        faces: ``(F, 3)`` integer vertex indices in ``[0, V)``.
        cache_dir: folder of the ``.npz`` cache, keyed by a hash of ``verts`` (as float32),
            ``faces``, ``padding`` and the xatlas version; default :func:`default_cache_dir`.
        padding: margin in ``[0, 0.25)`` kept free on each side of the unit square.
        use_cache: False computes without reading or writing the cache.

    Returns:
        ``(uvs (T, 2) float32 in [0, 1], face_uvs (F, 3) int64 in [0, T))``, ``face_uvs`` in the
        order of ``faces``; ``T >= V`` because seam vertices are split. Same convention as
        :func:`read_mano_uv_obj`. Identical arrays for identical inputs (cache or not).
    """
    v = _as_numpy(verts, "verts").astype(np.float32)
    f = _as_numpy(faces, "faces")
    if v.ndim != 2 or v.shape[1] != 3 or not np.all(np.isfinite(v)):
        raise ValueError(f"verts must be a finite (V, 3) array, got shape {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or f.dtype.kind not in "iu" or f.shape[0] == 0:
        raise ValueError(f"faces must be a non-empty integer (F, 3) array, got {f.shape} {f.dtype}")
    f = f.astype(np.int64)
    if f.min() < 0 or f.max() >= v.shape[0]:
        raise ValueError(f"faces index vertices in [{f.min()}, {f.max()}] but verts has {v.shape[0]}")
    if not 0.0 <= padding < 0.25:
        raise ValueError(f"padding must be in [0, 0.25), got {padding}")
    if not use_cache:
        return _run_xatlas(v, f, padding)
    version = getattr(_import_xatlas(), "__version__", "?")
    folder = os.fspath(cache_dir) if cache_dir is not None else default_cache_dir()
    file = os.path.join(folder, f"atlas_{_atlas_key(v, f, padding, version)}.npz")
    if os.path.isfile(file):
        try:
            with np.load(file, allow_pickle=False) as z:
                uvs, face_uvs = z["uvs"], z["face_uvs"]
            if face_uvs.shape == f.shape and uvs.ndim == 2 and uvs.shape[1] == 2:
                return uvs.astype(np.float32), face_uvs.astype(np.int64)
            warnings.warn(f"ignoring the malformed UV atlas cache {file}; recomputing")
        except (OSError, ValueError, KeyError) as exc:
            warnings.warn(f"ignoring the unreadable UV atlas cache {file} ({exc}); recomputing")
    uvs, face_uvs = _run_xatlas(v, f, padding)
    buf = io.BytesIO()
    np.savez(buf, uvs=uvs, face_uvs=face_uvs)
    atomic_write_bytes(file, buf.getvalue())
    return uvs, face_uvs


def find_mano_uv_obj(side: str = "right") -> Optional[str]:
    """``MANO_UV_{side}.obj`` under ``$HOGAN_MANO_DIR`` (itself and the sub-folders of
    :data:`hogan.hand.mano.MANO_SUBFOLDERS`), or ``None`` if the variable is unset or no such
    file exists."""
    root = os.environ.get(MANO_ENV_VAR)
    if not root or not os.path.isdir(root):
        return None
    name = f"MANO_UV_{side}.obj"
    for sub in MANO_SUBFOLDERS:
        cand = os.path.join(root, *sub, name)
        if os.path.isfile(cand):
            return cand
    return None


def mano_uv(
    layer_or_faces: Union[torch.nn.Module, ArrayLike],
    uv_obj_path: Optional[Union[str, os.PathLike]] = None,
    verts: Optional[ArrayLike] = None,
    side: str = "right",
    cache_dir: Optional[Union[str, os.PathLike]] = None,
) -> Tuple[np.ndarray, np.ndarray]:
    """UVs for the MANO mesh: the official UV file when available, else a computed atlas.

    Args:
        layer_or_faces: a :class:`hogan.hand.mano.MANOLayer` (or any module with ``faces``,
            ``v_template`` and ``side``), or ``(F, 3)`` integer faces.
        uv_obj_path: the official ``MANO_UV_{side}.obj``; it must exist when given. ``None``
            looks for it under ``$HOGAN_MANO_DIR`` (:func:`find_mano_uv_obj`) and falls back
            to :func:`compute_uv_atlas` when it is not there.
        verts: ``(V, 3)`` rest-pose vertices for the fallback atlas (taken from the layer's
            ``v_template`` when a layer is given).
        side: ``"right"`` or ``"left"`` (taken from the layer when it has ``side``).
        cache_dir: cache folder for the fallback atlas.

    Returns:
        ``(uvs (T, 2) float32 in [0, 1], face_uvs (F, 3) int64)`` aligned with the faces (see
        the module docstring for the convention).
    """
    if isinstance(layer_or_faces, torch.nn.Module):
        faces = _as_numpy(layer_or_faces.faces, "layer.faces")
        if verts is None:
            verts = getattr(layer_or_faces, "v_template", None)
        side = getattr(layer_or_faces, "side", side)
    else:
        faces = _as_numpy(layer_or_faces, "faces")
    if side not in ("right", "left"):
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    path = os.fspath(uv_obj_path) if uv_obj_path is not None else find_mano_uv_obj(side)
    if path is not None:
        uvs, face_uvs, _ = read_mano_uv_obj(path, faces=faces)
        return uvs, face_uvs
    if verts is None:
        raise ValueError(
            f"no MANO_UV_{side}.obj was given or found under $HOGAN_MANO_DIR, and the fallback atlas "
            "needs the rest-pose vertices: pass verts= (or a MANOLayer instead of faces)"
        )
    _LOG.info("MANO_UV_%s.obj not found; using a computed xatlas UV atlas", side)
    return compute_uv_atlas(verts, faces, cache_dir=cache_dir)
