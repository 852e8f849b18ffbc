"""Where the datasets and model files live: explicit arguments first, then environment variables.

Every root is resolved the same way: an explicit ``root=...`` argument wins; otherwise the
environment variable in :data:`ENV_VARS` is read. When neither is set, or when a required file or
folder is missing, a :class:`DataPathError` names the variable, the expected layout and the exact
path that was not found, so the fix is obvious from the message alone.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Optional, Sequence, Union

__all__ = [
    "DataPathError",
    "ENV_VARS",
    "LAYOUTS",
    "resolve_root",
    "require_path",
    "mano_model_path",
    "ycb_model_folder",
]

PathLike = Union[str, os.PathLike]

#: Environment variable read for each kind of root when no explicit argument is given.
ENV_VARS = {
    "ho3d": "HOGAN_HO3D_DIR",
    "dexycb": "HOGAN_DEXYCB_DIR",
    "ycb": "HOGAN_YCB_ROOT",
    "mano": "HOGAN_MANO_DIR",
}

#: The layout each root must have (the parts the loaders read), quoted in every error.
LAYOUTS = {
    "ho3d": (
        "<HO3D_ROOT>/train.txt, <HO3D_ROOT>/evaluation.txt ('SEQ/FID' lines, e.g. 'ABF10/0000'),\n"
        "<HO3D_ROOT>/{train,evaluation}/<SEQ>/rgb/<FID>.jpg (or .png) and\n"
        "<HO3D_ROOT>/{train,evaluation}/<SEQ>/meta/<FID>.pkl"
    ),
    "dexycb": (
        "<DEXYCB_ROOT>/<YYYYMMDD>-subject-NN/<YYYYMMDD_HHMMSS>/meta.yml,\n"
        "<DEXYCB_ROOT>/<subject>/<sequence>/<serial>/{color_%06d.jpg, labels_%06d.npz},\n"
        "<DEXYCB_ROOT>/calibration/intrinsics/<serial>_640x480.yml and\n"
        "<DEXYCB_ROOT>/calibration/mano_<calib>/mano.yml"
    ),
    "ycb": "<YCB_ROOT>/models/<NNN_name>/textured_simple.obj (+ .mtl, texture_map.png), or <YCB_ROOT> "
    "being the models/ folder itself",
    "mano": (
        "<MANO_DIR>/MANO_RIGHT.pkl (and MANO_LEFT.pkl), or the same files under "
        "<MANO_DIR>/models/, <MANO_DIR>/mano/ or <MANO_DIR>/mano/models/ (mano_v1_2 archive, smplx, manopth)"
    ),
}


class DataPathError(FileNotFoundError):
    """A dataset or model root is unset, or a file or folder it must contain is missing."""


def _describe(kind: str) -> str:
    return f"Expected layout for {kind} (set {ENV_VARS[kind]} or pass the root explicitly):\n{LAYOUTS[kind]}"


def resolve_root(kind: str, root: Optional[PathLike] = None) -> Path:
    """The root folder for ``kind`` (one of ``"ho3d"``, ``"dexycb"``, ``"ycb"``, ``"mano"``).

    Args:
        kind: which root; selects the environment variable in :data:`ENV_VARS`.
        root: an explicit folder; when ``None`` the environment variable is read.

    Returns:
        The folder as an absolute :class:`pathlib.Path`, which exists.

    Raises:
        KeyError: unknown ``kind`` (the message lists the valid ones).
        DataPathError: neither ``root`` nor the variable is set, or the folder does not exist.
    """
    if kind not in ENV_VARS:
        raise KeyError(f"unknown root kind {kind!r}; valid kinds: {sorted(ENV_VARS)}")
    var = ENV_VARS[kind]
    if root is None:
        value = os.environ.get(var, "")
        if not value:
            raise DataPathError(
                f"no {kind} root given: pass it explicitly or set the environment variable {var}.\n"
                + _describe(kind)
            )
        source = f"environment variable {var}"
        path = Path(value)
    else:
        source = "the explicit argument"
        path = Path(root)
    path = path.expanduser().absolute()
    if not path.is_dir():
        raise DataPathError(f"{kind} root {str(path)!r} (from {source}) is not a folder.\n" + _describe(kind))
    return path


def require_path(path: PathLike, kind: str, what: str, is_dir: bool = False) -> Path:
    """Return ``path`` if it exists (as a folder when ``is_dir``), else raise a layout error.

    Args:
        path: the file or folder that must exist.
        kind: the root kind it belongs to (for the layout shown in the message).
        what: a short description, e.g. ``"split list"``.
        is_dir: require a folder instead of a file.
    """
    p = Path(path)
    ok = p.is_dir() if is_dir else p.is_file()
    if not ok:
        noun = "folder" if is_dir else "file"
        raise DataPathError(f"missing {what} {noun}: {str(p)!r}.\n" + _describe(kind))
    return p


def mano_model_path(side: str = "right", mano_dir: Optional[PathLike] = None) -> Path:
    """The path of ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl``.

    Args:
        side: ``"right"`` or ``"left"``.
        mano_dir: folder holding the file directly or in ``models/``, ``mano/`` or
            ``mano/models/`` (the layouts of the official archive, of manopth and of smplx);
            ``None`` reads ``HOGAN_MANO_DIR``.

    Raises:
        ValueError: bad ``side``.
        DataPathError: the folder is unset or missing, or none of the candidate files exists
            (the message lists every candidate tried).
    """
    if side not in ("right", "left"):
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    root = resolve_root("mano", mano_dir)
    name = f"MANO_{side.upper()}.pkl"
    candidates: Sequence[Path] = (root / name, root / "models" / name, root / "mano" / name, root / "mano" / "models" / name)
    for c in candidates:
        if c.is_file():
            return c
    tried = "\n".join(f"  {str(c)!r}" for c in candidates)
    raise DataPathError(f"missing MANO model file {name}; tried:\n{tried}\n" + _describe("mano"))


def ycb_model_folder(name: str, ycb_root: Path) -> Path:
    """The folder of YCB object ``name``: ``<ycb_root>/models/<name>`` or ``<ycb_root>/<name>``.

    The same two layouts as :func:`hogan.objects.ycb.resolve_ycb_folder` (a YCB root holding
    ``models/``, or the ``models/`` folder itself), checked here with a :class:`DataPathError`
    that names both candidates and the ``textured_simple.obj`` they must hold.
    """
    root = Path(ycb_root)
    candidates = (root / "models" / name, root / name)
    for c in candidates:
        if (c / "textured_simple.obj").is_file():
            return c
    tried = " or ".join(repr(str(c / "textured_simple.obj")) for c in candidates)
    raise DataPathError(f"missing YCB model for {name!r}: neither {tried} exists.\n" + _describe("ycb"))
