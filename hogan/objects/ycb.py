"""YCB-Video object models: loading ``models/<name>/textured_simple.obj`` + ``texture_map.png``.

Layout (the YCB models part of ``docs/data_formats.md``)::

    <YCB_ROOT>/models/<NNN_name>/textured_simple.obj        v, vn (same count as v), vt, f v/vt/vn
    <YCB_ROOT>/models/<NNN_name>/textured_simple.obj.mtl    map_Kd texture_map.png
    <YCB_ROOT>/models/<NNN_name>/texture_map.png
    <YCB_ROOT>/models/<NNN_name>/points.xyz                 "x y z" per line, metres

Units are metres (the datasets apply their ``R, t`` to these vertices directly). trimesh splits
vertices wherever a vertex has several UVs; the loader merges them back by position so the face
list is watertight where the surface is, and keeps the UVs as a separate ``face_uvs`` index.
The models are not bundled (licence); pass ``root`` or set ``HOGAN_YCB_ROOT``.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Dict, List, Optional, Tuple, Union

import cv2
import numpy as np
import torch
import trimesh
from PIL import Image

from hogan.objects.mesh import ObjectMesh, merge_vertices
from hogan.utils.errors import DataError, MissingFileError

__all__ = [
    "YCB_ROOT_ENV", "DEXYCB_YCB_CLASSES", "DEXYCB_OBJECTS", "HO3D_OBJECTS", "HOGAN_HO3D_OBJECTS",
    "resolve_ycb_folder", "list_ycb_models", "load_ycb_object", "load_ycb_points", "save_ycb_object",
]

YCB_ROOT_ENV = "HOGAN_YCB_ROOT"

#: DexYCB's label ids (``seg`` values, ``ycb_ids``) -> YCB-Video model folder (dex_ycb.py ``_YCB_CLASSES``).
DEXYCB_YCB_CLASSES: Dict[int, str] = {
    1: "002_master_chef_can", 2: "003_cracker_box", 3: "004_sugar_box", 4: "005_tomato_soup_can",
    5: "006_mustard_bottle", 6: "007_tuna_fish_can", 7: "008_pudding_box", 8: "009_gelatin_box",
    9: "010_potted_meat_can", 10: "011_banana", 11: "019_pitcher_base", 12: "021_bleach_cleanser",
    13: "024_bowl", 14: "025_mug", 15: "035_power_drill", 16: "036_wood_block", 17: "037_scissors",
    18: "040_large_marker", 19: "051_large_clamp", 20: "052_extra_large_clamp", 21: "061_foam_brick",
}
#: The 20 objects DexYCB's sequences use: the id map minus 051_large_clamp, which never appears.
DEXYCB_OBJECTS: Tuple[str, ...] = tuple(v for k, v in sorted(DEXYCB_YCB_CLASSES.items()) if k != 19)
#: HO-3D v3's 10 objects.
HO3D_OBJECTS: Tuple[str, ...] = (
    "003_cracker_box", "004_sugar_box", "006_mustard_bottle", "010_potted_meat_can", "011_banana",
    "019_pitcher_base", "021_bleach_cleanser", "025_mug", "035_power_drill", "037_scissors",
)
#: The 9 HO-3D objects HOGAN's official HO-3D code uses (no pitcher).
HOGAN_HO3D_OBJECTS: Tuple[str, ...] = tuple(o for o in HO3D_OBJECTS if o != "019_pitcher_base")

OBJ_NAME = "textured_simple.obj"
MTL_NAME = "textured_simple.obj.mtl"
TEXTURE_NAME = "texture_map.png"
POINTS_NAME = "points.xyz"

_WHERE_FROM = (
    "YCB-Video object models are not shipped with hogan (licence). They are the models/ folder of the "
    "YCB-Video dataset (PoseCNN, YCB_Video_Models), the same folder DexYCB ships as models/ and HO-3D "
    "uses as YCB_ROOT/models. Pass root=<folder containing models/> or set "
    f"{YCB_ROOT_ENV}; procedural stand-ins are listed by hogan.objects.list_procedural_objects()."
)

PathLike = Union[str, os.PathLike]


def list_ycb_models(root: PathLike) -> List[str]:
    """Names of the model folders under a YCB root: the sub-folders of ``<root>/models`` and of
    ``<root>`` that hold ``textured_simple.obj``, sorted (empty when ``root`` is not a folder)."""
    r = Path(root)
    found = set()
    for base in (r / "models", r):
        if base.is_dir():
            try:
                found.update(c.name for c in base.iterdir() if (c / OBJ_NAME).is_file())
            except OSError:
                continue
    return sorted(found)


def _known_models(root: Path) -> str:
    names = list_ycb_models(root)
    if not names:
        return f"no model folder (one holding {OBJ_NAME}) was found under {root} or {root / 'models'}"
    shown = ", ".join(names[:40]) + (f", ... ({len(names) - 40} more)" if len(names) > 40 else "")
    return f"models found under {root}: {shown}"


def resolve_ycb_folder(name_or_folder: PathLike, root: Optional[PathLike] = None) -> Path:
    """The object folder that holds ``textured_simple.obj``.

    Args:
        name_or_folder: an object folder (a path to an existing directory) or a YCB name such as
            ``"006_mustard_bottle"``.
        root: for a name, the YCB root that contains ``models/`` (``<root>/models/<name>``), or
            the ``models/`` folder itself (``<root>/<name>``). Default: ``$HOGAN_YCB_ROOT``.

    Raises:
        MissingFileError (a ``FileNotFoundError``): no root, a root that is not a folder, or no
            folder for the name; the message names every folder tried, where the root came from,
            the models that *are* under it (:func:`list_ycb_models`) and where the models come from.
    """
    p = Path(name_or_folder)
    if p.is_dir():
        return p
    looks_like_path = os.sep in str(name_or_folder) or (os.altsep is not None and os.altsep in str(name_or_folder))
    if looks_like_path:
        raise MissingFileError(f"YCB object folder {p} does not exist. {_WHERE_FROM}")
    source = "the root argument"
    if root is None:
        root = os.environ.get(YCB_ROOT_ENV)
        source = f"${YCB_ROOT_ENV}"
        if not root:
            raise MissingFileError(
                f"cannot locate YCB object '{name_or_folder}': no root given and {YCB_ROOT_ENV} is not set. {_WHERE_FROM}")
    r = Path(root)
    if not r.is_dir():
        raise MissingFileError(f"cannot locate YCB object '{name_or_folder}': the YCB root {r} (from {source}) "
                               f"is not a folder. {_WHERE_FROM}")
    tried = [r / "models" / str(name_or_folder), r / str(name_or_folder)]
    for cand in tried:
        if cand.is_dir():
            return cand
    raise MissingFileError(
        f"YCB object folder for '{name_or_folder}' not found: tried {tried[0]} and {tried[1]} (YCB root from "
        f"{source}); {_known_models(r)}. {_WHERE_FROM}")


def _require_file(path: Path) -> Path:
    if not path.is_file():
        raise MissingFileError(f"missing YCB model file {path}. {_WHERE_FROM}")
    return path


def load_ycb_object(name_or_folder: PathLike, root: Optional[PathLike] = None, max_faces: Optional[int] = None,
                    texture_size: Optional[int] = None, merge_tol: float = 1e-7) -> ObjectMesh:
    """Load a YCB-Video model as an :class:`ObjectMesh` (CPU).

    Args:
        name_or_folder, root: see :func:`resolve_ycb_folder`.
        max_faces: if given (>= 4), decimate to at most this many faces
            (:meth:`ObjectMesh.decimate`, seams kept).
        texture_size: if given, resize the texture to ``texture_size x texture_size`` (area
            averaging when shrinking, as HOGAN does with 256); default keeps the PNG's size.
        merge_tol: vertices closer than this (metres) are merged.

    Returns:
        ``ObjectMesh`` named after the folder: ``verts (V, 3)`` float32 metres in the model frame,
        ``faces (F, 3)`` int64 as wound in the file, ``uvs (T, 2)`` in ``[0, 1]`` (OBJ convention,
        ``v`` up), ``face_uvs (F, 3)``, ``texture (3, Ht, Wt)`` float32 in ``[0, 1]``, row 0 on top.

    Raises:
        MissingFileError (a ``FileNotFoundError``): the folder, ``textured_simple.obj`` or
            ``texture_map.png`` is missing (the message names the exact path; for an unknown
            name it lists the models found under the root).
        DataError (a ``ValueError``) naming the file: an OBJ trimesh cannot parse, one with no
            texture coordinates, UVs far outside ``[0, 1]`` or a size that is not plausible in
            metres (e.g. BOP ``ycbv`` models in millimetres), or an unreadable texture image.
    """
    folder = resolve_ycb_folder(name_or_folder, root)
    obj_path = _require_file(folder / OBJ_NAME)
    tex_path = _require_file(folder / TEXTURE_NAME)
    # process=False keeps the file's faces and winding; trimesh still splits vertices per (v, vt).
    try:
        tm = trimesh.load(str(obj_path), process=False, force="mesh", skip_materials=True)
    except (ValueError, IndexError, KeyError, TypeError, AttributeError, UnicodeDecodeError) as e:
        raise DataError(f"{obj_path}: not a readable OBJ mesh ({type(e).__name__}: {e})") from e
    uv = getattr(getattr(tm, "visual", None), "uv", None)
    if uv is None or len(uv) != len(tm.vertices) or len(tm.faces) == 0:
        raise DataError(f"{obj_path} has no faces with texture coordinates (vt)")
    uv = np.asarray(uv, dtype=np.float64)
    lo, hi = float(uv.min()), float(uv.max())
    if lo < -1e-3 or hi > 1.0 + 1e-3:
        raise DataError(f"{obj_path}: texture coordinates span [{lo:.4g}, {hi:.4g}]; expected [0, 1] (no tiling)")
    split_faces = np.asarray(tm.faces, dtype=np.int64)
    verts, faces, kept = merge_vertices(np.asarray(tm.vertices, dtype=np.float64), split_faces, tol=merge_tol)
    extent = float((verts.max(0) - verts.min(0)).max())
    if extent > 1.0:
        raise DataError(f"{obj_path} is {extent:.4g} units across; YCB-Video models are in metres "
                         "(BOP 'ycbv' models are in millimetres and use another frame: do not mix them)")
    uv_unique, uv_index = np.unique(uv, axis=0, return_inverse=True)
    face_uvs = uv_index.reshape(-1)[split_faces[kept]]
    tex = _read_texture(tex_path, texture_size)
    mesh = ObjectMesh(folder.name, torch.from_numpy(verts.astype(np.float32)), torch.from_numpy(faces),
                      torch.from_numpy(np.clip(uv_unique, 0.0, 1.0).astype(np.float32)),
                      torch.from_numpy(face_uvs.astype(np.int64)), tex)
    if max_faces is not None:
        mesh = mesh.decimate(max_faces)
    return mesh


def _read_texture(path: Path, texture_size: Optional[int]) -> torch.Tensor:
    try:
        with Image.open(path) as im:
            img = np.asarray(im.convert("RGB"))
    except (OSError, SyntaxError, ValueError) as e:  # PIL: truncated (OSError), malformed PNG (SyntaxError)
        raise DataError(f"{path}: not a readable texture image ({type(e).__name__}: {e})") from e
    if texture_size is not None:
        if not isinstance(texture_size, (int, np.integer)) or texture_size < 1:
            raise ValueError(f"texture_size must be None or a positive int, got {texture_size!r}")
        shrink = texture_size <= min(img.shape[:2])
        img = cv2.resize(img, (int(texture_size), int(texture_size)),
                         interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    return torch.from_numpy(img.astype(np.float32) / 255.0).permute(2, 0, 1).contiguous()


def load_ycb_points(name_or_folder: PathLike, root: Optional[PathLike] = None) -> torch.Tensor:
    """``points.xyz`` of a YCB model: ``(N, 3)`` float32 metres, model frame (a surface sample).

    Raises MissingFileError for a missing folder / file and DataError naming the file when it is
    not ``x y z`` numbers per line (or holds non-finite ones)."""
    folder = resolve_ycb_folder(name_or_folder, root)
    path = _require_file(folder / POINTS_NAME)
    try:
        pts = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except ValueError as e:
        raise DataError(f"{path}: not a list of 'x y z' numbers ({e})") from e
    if pts.shape[1] != 3:
        raise DataError(f"{path} must hold 'x y z' per line, got {pts.shape[1]} columns")
    if not np.isfinite(pts).all():
        raise DataError(f"{path} has non-finite coordinates")
    return torch.from_numpy(pts.astype(np.float32))


def save_ycb_object(mesh: ObjectMesh, folder: PathLike, num_points: int = 0, seed: int = 0) -> Path:
    """Write ``mesh`` in the YCB-Video model layout (so :func:`load_ycb_object` can read it).

    Writes ``textured_simple.obj`` (``v``; ``vn`` with one area-weighted normal per vertex;
    ``vt``; ``f v/vt/vn``), ``textured_simple.obj.mtl`` and ``texture_map.png`` into ``folder``;
    with ``num_points > 0`` also ``points.xyz`` (area-uniform surface samples, seeded).
    Returns the folder.
    """
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    v = mesh.verts.detach().cpu().double().numpy()
    f = mesh.faces.cpu().numpy()
    uv = mesh.uvs.detach().cpu().double().numpy()
    fu = mesh.face_uvs.cpu().numpy()
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    vn = np.zeros_like(v)
    for k in range(3):
        np.add.at(vn, f[:, k], fn)
    vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)
    lines = [f"# {mesh.name}: written by hogan.objects.save_ycb_object", f"mtllib ./{MTL_NAME}"]
    lines += [f"v {a:.9g} {b:.9g} {c:.9g}" for a, b, c in v]
    lines += [f"vn {a:.6f} {b:.6f} {c:.6f}" for a, b, c in vn]
    lines += [f"vt {a:.9g} {b:.9g}" for a, b in uv]
    lines.append("usemtl material_0")
    lines += [f"f {a + 1}/{ta + 1}/{a + 1} {b + 1}/{tb + 1}/{b + 1} {c + 1}/{tc + 1}/{c + 1}"
              for (a, b, c), (ta, tb, tc) in zip(f.tolist(), fu.tolist())]
    (out / OBJ_NAME).write_text("\n".join(lines) + "\n")
    (out / MTL_NAME).write_text(
        "newmtl material_0\nKa 0.2 0.2 0.2\nKd 1.0 1.0 1.0\nKs 0.0 0.0 0.0\nd 1.0\n"
        f"map_Kd {TEXTURE_NAME}\n")
    tex = np.clip(np.round(mesh.texture.detach().cpu().permute(1, 2, 0).numpy() * 255.0), 0, 255).astype(np.uint8)
    Image.fromarray(tex).save(out / TEXTURE_NAME)
    if num_points > 0:
        rng = np.random.default_rng(seed)
        area = 0.5 * np.linalg.norm(fn, axis=1)
        pick = rng.choice(len(f), size=num_points, p=area / area.sum())
        r1, r2 = np.sqrt(rng.random(num_points)), rng.random(num_points)
        tri = v[f[pick]]
        pts = (1 - r1)[:, None] * tri[:, 0] + (r1 * (1 - r2))[:, None] * tri[:, 1] + (r1 * r2)[:, None] * tri[:, 2]
        np.savetxt(out / POINTS_NAME, pts, fmt="%.6f")
    return out
