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

from hogan.utils.errors import MissingFileError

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
        "<MANO_DIR>/MANO_RIGHT.pkl (and MANO_LEFT.pkl), or the same files under <MANO_DIR>/models/, "
        "<MANO_DIR>/mano/, <MANO_DIR>/mano/models/ or <MANO_DIR>/models/mano/ (mano_v1_2 archive, smplx, "
        "manopth); or the path of the .pkl itself"
    ),
}


class DataPathError(MissingFileError):
    """A dataset or model root is unset, or a file or folder it must contain is missing.

    A :class:`~hogan.utils.errors.MissingFileError` (so also a ``FileNotFoundError``).
    """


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
    """The path of ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl``, from a folder or from the ``.pkl`` itself.

    Accepts what ``data.hand_model`` and :func:`hogan.hand.mano.find_mano_file` accept:

    - a folder holding the file directly or in ``models/``, ``mano/``, ``mano/models/`` or
      ``models/mano/`` (the layouts of the official archive, of manopth and of smplx; the
      search order of :data:`hogan.hand.mano.MANO_SUBFOLDERS`);
    - a ``.pkl`` file. ``MANO_RIGHT.pkl`` given while ``side="left"`` is asked for (or the
      reverse) means its sibling ``MANO_LEFT.pkl`` in the same folder, which must exist; a file
      with any other name is returned for either side, as ``find_mano_file`` does.

    Args:
        side: ``"right"`` or ``"left"``.
        mano_dir: the folder or file; ``None`` reads ``HOGAN_MANO_DIR`` (a folder or file too).

    Raises:
        ValueError: bad ``side``.
        DataPathError: the path is unset or missing, a ``.pkl`` path that does not exist, the
            other side's sibling file missing, or a folder in which none of the candidate files
            exists (the message lists every candidate tried).
    """
    if side not in ("right", "left"):
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    var = ENV_VARS["mano"]
    given = mano_dir if mano_dir is not None else (os.environ.get(var) or None)
    source = "the explicit argument" if mano_dir is not None else f"environment variable {var}"
    name = f"MANO_{side.upper()}.pkl"
    if given is not None:
        path = Path(given).expanduser().absolute()
        if path.is_file():
            named = {"mano_right.pkl": "right", "mano_left.pkl": "left"}.get(path.name.lower())
            if named is None or named == side:
                return path
            sibling = path.parent / name
            if sibling.is_file():
                return sibling
            raise DataPathError(f"the MANO file {str(path)!r} (from {source}) is the {named} hand, and the "
                                f"{side} hand's {name} is not next to it: {str(sibling)!r} does not exist.\n"
                                + _describe("mano"))
        if path.suffix.lower() == ".pkl" and not path.exists():
            raise DataPathError(f"MANO model file {str(path)!r} (from {source}) does not exist.\n" + _describe("mano"))
    root = resolve_root("mano", mano_dir)
    from hogan.hand.mano import MANO_SUBFOLDERS

    candidates: Sequence[Path] = [root.joinpath(*sub, name) for sub in MANO_SUBFOLDERS]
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
