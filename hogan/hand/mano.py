"""The MANO hand model: a chumpy-free reader for the official pickles and a pure-torch layer.

The on-disk layout of the MANO pickles is described in ``docs/data_formats.md``.

Reading (:func:`read_mano_pkl`). ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl`` are Python-2 pickles
(protocol 2) whose ``shapedirs`` is a chumpy object and whose ``J_regressor`` is a SciPy CSC
matrix. Neither chumpy (broken on numpy >= 1.24) nor scipy is needed: a restricted unpickler
maps those classes to inert stand-ins that only keep their pickled state, evaluates them to
dense numpy arrays, and refuses every global that is not on a short allow-list (a pickle can
otherwise run arbitrary code): the one data-pickle allow-list of
:class:`hogan.utils.safe_pickle.SafeUnpickler` plus the chumpy and CSC stand-ins. Files already
"cleaned" to plain arrays load through the same path.

Layer (:class:`MANOLayer`, built by :func:`load_mano`): shape and pose blend shapes plus linear
blend skinning (:func:`hogan.hand.lbs.lbs`), the root rotation about the wrist joint
``J_0(beta)``, the translation added after skinning, everything in metres. It matches smplx's
``MANO`` layer (tested to float64 precision), with different defaults: ``use_pca=False`` and
``flat_hand_mean=True`` (the manotorch defaults), and ``num_pca_comps=45`` with ``use_pca=True``
really is a 45-component PCA (smplx silently switches to axis-angle there).

Left hand: the official ``MANO_LEFT.pkl`` ``shapedirs`` has a known bug, the same betas give a
differently shaped left hand. The community fix negates the x row of the left model only
(``shapedirs[:, 0, :] *= -1``), offered here as ``fix_left_shapedirs=True``. It is off by
default because DexYCB's left-hand annotations were fitted without it (each subject shares one
beta vector between both hands); H2O-3D's left hands instead used a variant with the *whole*
``shapedirs`` negated, which this flag does not reproduce.
"""
from __future__ import annotations

import io
import os
import pickle
import warnings
from typing import Any, Dict, Optional, Tuple, Union

import numpy as np
import torch

from hogan.hand.joints import MANO_PARENTS, tip_vertex_ids
from hogan.hand.output import HandModel, HandOutput
from hogan.utils.checks import check_tensor
from hogan.utils.errors import DataError, UnsafeFileError
from hogan.utils.safe_pickle import SafeUnpickler

__all__ = [
    "MANO_ENV_VAR", "MANO_SUBFOLDERS", "NUM_VERTS", "NUM_FACES", "NUM_JOINTS", "NUM_BETAS", "NUM_HAND_POSE",
    "find_mano_file", "read_mano_pkl", "validate_mano_dict", "MANOLayer", "load_mano",
]

#: Environment variable naming the folder that holds ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl``.
MANO_ENV_VAR = "HOGAN_MANO_DIR"
NUM_VERTS = 778
NUM_FACES = 1538
NUM_JOINTS = 16
NUM_BETAS = 10
NUM_HAND_POSE = 45  # 15 finger joints x 3 axis-angle values

_WHERE_MANO_COMES_FROM = (
    "MANO is not redistributable: register at https://mano.is.tue.mpg.de, download "
    "'mano_v1_2.zip' and unpack it; the model files are 'models/MANO_RIGHT.pkl' and "
    f"'models/MANO_LEFT.pkl'. Pass that file or folder as the path, or set the {MANO_ENV_VAR} "
    "environment variable to the folder (the folder itself and its 'models/', 'mano/', "
    "'mano/models/' and 'models/mano/' sub-folders are searched)."
)

#: Sub-folders of a MANO folder that are searched, in order: the unpacked ``mano_v1_2.zip``
#: (``models/``), smplx (``mano/``), manopth (``mano/models/``) and HOGAN's assets
#: (``models/mano/``).
MANO_SUBFOLDERS: Tuple[Tuple[str, ...], ...] = ((), ("models",), ("mano",), ("mano", "models"), ("models", "mano"))

# key -> (shape, dtype kind: "f" float, "i" integer); every shape entry is exact.
_REQUIRED: Dict[str, Tuple[Tuple[int, ...], str]] = {
    "v_template": ((NUM_VERTS, 3), "f"),
    "f": ((NUM_FACES, 3), "i"),
    "shapedirs": ((NUM_VERTS, 3, NUM_BETAS), "f"),
    "posedirs": ((NUM_VERTS, 3, 9 * (NUM_JOINTS - 1)), "f"),
    "J_regressor": ((NUM_JOINTS, NUM_VERTS), "f"),
    "J": ((NUM_JOINTS, 3), "f"),
    "weights": ((NUM_VERTS, NUM_JOINTS), "f"),
    "kintree_table": ((2, NUM_JOINTS), "i"),
    "hands_components": ((NUM_HAND_POSE, NUM_HAND_POSE), "f"),
    "hands_mean": ((NUM_HAND_POSE,), "f"),
}
# Present in the official files; checked when present (cleaned copies may drop them).
_OPTIONAL_STR = {"bs_style": "lbs", "bs_type": "lrotmin"}


# --------------------------------------------------------------------------------------------
# Locating the file


def find_mano_file(path: Optional[Union[str, os.PathLike]] = None, side: str = "right") -> str:
    """Resolve the MANO pickle for ``side``.

    Args:
        path: a ``.pkl`` file, or a folder searched for ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl``
            in itself and in ``models/``, ``mano/``, ``mano/models/`` and ``models/mano/``.
            ``None`` uses the ``HOGAN_MANO_DIR`` environment variable.
        side: ``"right"`` or ``"left"`` (only used to pick the file in a folder).

    Returns:
        The path of an existing file.

    Raises:
        FileNotFoundError naming what was searched and where MANO comes from.
    """
    _check_side(side)
    if path is None:
        env = os.environ.get(MANO_ENV_VAR)
        if not env:
            raise FileNotFoundError(f"no MANO model path was given and {MANO_ENV_VAR} is not set. "
                                    + _WHERE_MANO_COMES_FROM)
        path = env
    path = os.fspath(path)
    if os.path.isfile(path):
        return path
    if not os.path.isdir(path):
        raise FileNotFoundError(f"MANO model not found: {path!r} does not exist. " + _WHERE_MANO_COMES_FROM)
    name = f"MANO_{side.upper()}.pkl"
    candidates = [os.path.join(path, *sub, name) for sub in MANO_SUBFOLDERS]
    for cand in candidates:
        if os.path.isfile(cand):
            return cand
    raise FileNotFoundError(
        f"MANO model not found: none of {candidates} exists. " + _WHERE_MANO_COMES_FROM
    )


def _check_side(side: str) -> None:
    if side not in ("right", "left"):
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")


# --------------------------------------------------------------------------------------------
# Chumpy- and scipy-free unpickling


class _PickledState:
    """Inert stand-in for a pickled class: keeps whatever ``__setstate__`` receives."""

    _source_name = "?"

    def __setstate__(self, state: Any) -> None:
        # Objects with __slots__ pickle their state as (dict, slots); merge both.
        if isinstance(state, tuple) and len(state) == 2 and isinstance(state[0], (dict, type(None))):
            merged = dict(state[0] or {})
            merged.update(state[1] or {})
            state = merged
        object.__setattr__(self, "state", state)


class _ChumpyStub(_PickledState):
    """Stand-in for any ``chumpy`` class (``Ch``, ``Select``, ...)."""


class _CscStub(_PickledState):
    """Stand-in for ``scipy.sparse.csc_matrix`` (state: ``_shape, data, indices, indptr``)."""

    _source_name = "scipy.sparse.csc_matrix"


_STUB_CLASSES: Dict[str, type] = {}


def _chumpy_stub(module: str, name: str) -> type:
    full = f"{module}.{name}"
    if full not in _STUB_CLASSES:
        _STUB_CLASSES[full] = type(f"ChumpyStub_{name}", (_ChumpyStub,), {"_source_name": full})
    return _STUB_CLASSES[full]


def _mano_extra_global(module: str, name: str) -> Any:
    """The globals a MANO pickle needs beyond :func:`hogan.utils.safe_pickle.allowed_global`
    (numpy arrays, ``set``, ``_codecs.encode``): chumpy classes and the SciPy CSC class, mapped to
    inert stand-ins. None for anything else."""
    if module == "chumpy" or module.startswith("chumpy."):
        return _chumpy_stub(module, name)
    if module in ("scipy.sparse.csc", "scipy.sparse._csc") and name in ("csc_matrix", "csc_array"):
        return _CscStub
    return None


class _MANOUnpickler(SafeUnpickler):
    """The allow-listed :class:`~hogan.utils.safe_pickle.SafeUnpickler` plus the MANO stand-ins.

    Resolves the data-pickle allow-list and :func:`_mano_extra_global`; any other global (or a
    persistent id) raises :class:`~hogan.utils.errors.UnsafeFileError` naming the file and the
    global before anything is built from it. Python 2 byte strings are read as latin1.
    """

    def __init__(self, file: io.BufferedIOBase, source: str) -> None:
        super().__init__(file, source, extra_globals=_mano_extra_global, what="a MANO pickle", encoding="latin1")

    def find_class(self, module: str, name: str) -> Any:
        try:
            return super().find_class(module, name)
        except UnsafeFileError:
            raise UnsafeFileError(
                f"{self._source}: refusing to load the global '{module}.{name}'. A MANO pickle only "
                "references numpy arrays, chumpy objects and a SciPy CSC matrix; this file is not a "
                "MANO model or may be malicious. Use the official MANO_RIGHT.pkl / MANO_LEFT.pkl."
            ) from None


def _state_dict(obj: _PickledState, source: str, key: str) -> dict:
    state = getattr(obj, "state", None)
    if not isinstance(state, dict):
        raise ValueError(f"{source}: key {key!r} holds a {obj._source_name} without a state dict")
    return state


def _eval_chumpy(obj: Any, source: str, key: str, depth: int = 0) -> np.ndarray:
    """Evaluate a stand-in chumpy value: ``Ch`` -> its ``x``; ``Select`` -> ``a.ravel()[idxs]``."""
    if depth > 32:
        raise ValueError(f"{source}: key {key!r}: chumpy expression nested too deeply")
    if not isinstance(obj, _ChumpyStub):
        return np.asarray(obj)
    state = _state_dict(obj, source, key)
    cls = obj._source_name.rsplit(".", 1)[-1]
    if cls == "Select":
        for need in ("a", "idxs"):
            if need not in state:
                raise ValueError(f"{source}: key {key!r}: chumpy Select has no {need!r} in its state")
        flat = np.asarray(_eval_chumpy(state["a"], source, key, depth + 1)).ravel()
        idxs = np.asarray(state["idxs"]).ravel().astype(np.int64)
        out = flat[idxs]
        shape = state.get("preferred_shape")
        return out.reshape(tuple(int(s) for s in shape)) if shape is not None else out
    if cls == "Ch" and "x" in state:
        return np.asarray(_eval_chumpy(state["x"], source, key, depth + 1))
    raise ValueError(
        f"{source}: key {key!r} holds a {obj._source_name} object that cannot be evaluated without "
        "chumpy (only Ch and Select are supported). Convert the file to plain numpy arrays first, "
        "e.g. with smplx's tools/clean_ch.py."
    )


def _csc_to_dense(obj: _CscStub, source: str, key: str) -> np.ndarray:
    state = _state_dict(obj, source, key)
    shape = state.get("_shape", state.get("shape"))
    missing = [k for k in ("data", "indices", "indptr") if k not in state] + ([] if shape is not None else ["_shape"])
    if missing:
        raise ValueError(f"{source}: key {key!r}: CSC matrix state lacks {missing}")
    nrows, ncols = (int(s) for s in shape)
    data = np.asarray(state["data"], dtype=np.float64).ravel()
    indices = np.asarray(state["indices"]).ravel().astype(np.int64)
    indptr = np.asarray(state["indptr"]).ravel().astype(np.int64)
    ok = (
        indptr.shape == (ncols + 1,) and indptr[0] == 0 and np.all(np.diff(indptr) >= 0)
        and indptr[-1] == data.size == indices.size
        and (indices.size == 0 or (indices.min() >= 0 and indices.max() < nrows))
    )
    if not ok:
        raise ValueError(f"{source}: key {key!r}: inconsistent CSC matrix of shape ({nrows}, {ncols})")
    dense = np.zeros((nrows, ncols), dtype=np.float64)
    cols = np.repeat(np.arange(ncols, dtype=np.int64), np.diff(indptr))
    np.add.at(dense, (indices, cols), data)  # add: duplicate entries sum, as in scipy
    return dense


def _to_plain(value: Any, source: str, key: str) -> Union[np.ndarray, str]:
    if isinstance(value, str):
        return value
    if isinstance(value, bytes):
        return value.decode("latin1")
    if isinstance(value, _ChumpyStub):
        return _eval_chumpy(value, source, key)
    if isinstance(value, _CscStub):
        return _csc_to_dense(value, source, key)
    if isinstance(value, (np.ndarray, np.generic, int, float, list, tuple)):
        arr = np.asarray(value)
        if arr.dtype == object:
            raise ValueError(f"{source}: key {key!r} is an object array; expected numbers")
        return arr
    raise ValueError(f"{source}: key {key!r} has unsupported type {type(value).__name__}")


def validate_mano_dict(data: Dict[str, Any], source: str = "MANO model") -> None:
    """Check the keys, shapes, dtypes and invariants of a MANO parameter dict.

    Checks (the official pickle layout, ``docs/data_formats.md``): the ten numeric keys
    ``v_template (778, 3)``, ``f (1538, 3)`` integer in ``[0, 777]``, ``shapedirs (778, 3, 10)``,
    ``posedirs (778, 3, 135)``, ``J_regressor (16, 778)``, ``J (16, 3)``, ``weights (778, 16)``,
    ``kintree_table (2, 16)`` integer with row 1 = ``0..15`` and every parent before its child,
    ``hands_components (45, 45)``, ``hands_mean (45,)``; float keys must be finite, the rows of
    ``weights`` and ``J_regressor`` must sum to one (within ``1e-3``). When present,
    ``hands_coeffs`` must be ``(N, 45)`` and ``bs_style`` / ``bs_type`` must be ``'lbs'`` /
    ``'lrotmin'`` (the only blend-skinning variant implemented).

    Raises:
        KeyError / ValueError naming ``source``, the key and the expected shape.
    """
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise KeyError(
            f"{source}: missing keys {missing}; a MANO model has {sorted(_REQUIRED)} "
            "(plus hands_coeffs, bs_style, bs_type)"
        )
    for key, (shape, kind) in _REQUIRED.items():
        arr = data[key]
        if not isinstance(arr, np.ndarray):
            raise ValueError(f"{source}: key {key!r} must be an array of shape {shape}, got {type(arr).__name__}")
        if arr.shape != shape:
            raise ValueError(f"{source}: key {key!r} must have shape {shape}, got {arr.shape}")
        if kind == "f":
            if arr.dtype.kind not in "fiu":
                raise ValueError(f"{source}: key {key!r} must be numeric, got dtype {arr.dtype}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{source}: key {key!r} has non-finite values")
        elif arr.dtype.kind not in "iu":
            raise ValueError(f"{source}: key {key!r} must be an integer array, got dtype {arr.dtype}")
    faces = data["f"]
    if faces.min() < 0 or faces.max() >= NUM_VERTS:
        raise ValueError(f"{source}: key 'f' must index vertices in [0, {NUM_VERTS - 1}], "
                         f"got [{faces.min()}, {faces.max()}]")
    kin = data["kintree_table"].astype(np.int64)
    if not np.array_equal(kin[1], np.arange(NUM_JOINTS)):
        raise ValueError(f"{source}: key 'kintree_table' row 1 must be 0..{NUM_JOINTS - 1}, got {kin[1].tolist()}")
    parents = kin[0, 1:]
    if np.any(parents < 0) or np.any(parents >= np.arange(1, NUM_JOINTS)):
        raise ValueError(
            f"{source}: key 'kintree_table' row 0 must list each joint's parent before the joint "
            f"(parents[j] < j), got {kin[0].tolist()}"
        )
    if tuple(parents.tolist()) != MANO_PARENTS[1:]:
        # Skinning works with any valid tree, but joint names and fingertips assume MANO's.
        warnings.warn(f"{source}: kintree_table parents {kin[0, 1:].tolist()} differ from MANO's "
                      f"{list(MANO_PARENTS[1:])}; joint names in hogan.hand.joints will not apply")
    for key in ("weights", "J_regressor"):
        sums = data[key].sum(axis=1)
        if np.max(np.abs(sums - 1.0)) > 1e-3:
            raise ValueError(f"{source}: the rows of {key!r} must sum to 1, got sums in "
                             f"[{sums.min():.6g}, {sums.max():.6g}]")
    if "hands_coeffs" in data:
        hc = data["hands_coeffs"]
        if not isinstance(hc, np.ndarray) or hc.ndim != 2 or hc.shape[1] != NUM_HAND_POSE:
            raise ValueError(f"{source}: key 'hands_coeffs' must have shape (N, {NUM_HAND_POSE}), "
                             f"got {getattr(hc, 'shape', type(hc).__name__)}")
    for key, want in _OPTIONAL_STR.items():
        if key in data and data[key] != want:
            raise ValueError(f"{source}: key {key!r} must be {want!r} (the only variant implemented), "
                             f"got {data[key]!r}")


def read_mano_pkl(
    path: Optional[Union[str, os.PathLike]] = None, side: str = "right"
) -> Dict[str, Union[np.ndarray, str]]:
    """Read and validate an official (or cleaned) MANO pickle without chumpy or scipy.

    Args:
        path: ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl``, or a folder searched as in
            :func:`find_mano_file`; ``None`` uses ``$HOGAN_MANO_DIR``.
        side: which file to pick from a folder.

    Returns:
        A dict with every key of the file. Arrays are dense numpy: float keys ``float64``
        (``shapedirs`` evaluated from its chumpy object, ``J_regressor`` densified from its CSC
        matrix), ``f`` and ``kintree_table`` ``int64`` (the root parent keeps its sentinel
        ``4294967295``); ``bs_style`` / ``bs_type`` are ``str``. Lengths in metres.

    Raises:
        FileNotFoundError: no file (the message says where MANO comes from).
        UnsafeFileError (a ``pickle.UnpicklingError``): the pickle references a global outside
            the allow-list (that of :mod:`hogan.utils.safe_pickle` -- numpy arrays, ``set`` and a
            few other inert builtins -- plus chumpy classes and the SciPy CSC class, both mapped
            to inert stand-ins), naming the file and the global; nothing was run.
        DataError (a ``ValueError``): the file is not a complete pickle.
        KeyError / ValueError: a missing key, a wrong shape or dtype (see
            :func:`validate_mano_dict`).
    """
    file = find_mano_file(path, side)
    with open(file, "rb") as fh:
        try:
            raw = _MANOUnpickler(fh, file).load()
        except UnsafeFileError:
            raise
        except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError, IndexError,
                KeyError) as exc:
            raise DataError(f"{file}: not a readable MANO pickle ({type(exc).__name__}: {exc}); the file "
                            "is truncated or corrupt") from exc
    if not isinstance(raw, dict):
        raise ValueError(f"{file}: a MANO pickle holds a dict, got {type(raw).__name__}")
    out: Dict[str, Union[np.ndarray, str]] = {}
    for key, value in raw.items():
        key = key.decode("latin1") if isinstance(key, bytes) else str(key)
        out[key] = _to_plain(value, file, key)
    for key, (_, kind) in _REQUIRED.items():
        if key in out and isinstance(out[key], np.ndarray) and out[key].dtype.kind in "fiub":
            if kind == "f":
                out[key] = out[key].astype(np.float64)
            elif out[key].dtype.kind in "iu":
                out[key] = out[key].astype(np.int64)
    if "hands_coeffs" in out and isinstance(out["hands_coeffs"], np.ndarray):
        out["hands_coeffs"] = out["hands_coeffs"].astype(np.float64)
    validate_mano_dict(out, file)
    return out


# --------------------------------------------------------------------------------------------
# The layer


class MANOLayer(HandModel):
    """Differentiable MANO: ``(global_orient, hand_pose, betas, transl) -> HandOutput``.

    Build it with :func:`load_mano`. All tensors are buffers, so ``.to(device, dtype)`` moves and
    casts the whole model (integer buffers keep their dtype).

    Buffers:
        ``v_template (778, 3)`` metres; ``shapedirs (778, 3, 10)``; ``posedirs (135, 2334)``
        (the pickle's ``(778, 3, 135)`` reshaped for one matmul: row ``9 * (j - 1) + 3 * r + c``
        is the ``(R_j - I)[r, c]`` feature, column ``3 * v + xyz``); ``J_regressor (16, 778)``
        dense; ``weights (778, 16)``; ``hands_components (45, 45)`` (rows are PCA components);
        ``hands_mean (45,)`` (the file's mean finger pose); ``hand_pose_mean (45,)`` (what is
        added to the finger pose: zeros when ``flat_hand_mean``, else ``hands_mean``);
        ``faces (1538, 3)`` int64; ``parents (16,)`` int64 (``-1`` for the root);
        ``tip_ids (5,)`` int64 fingertip vertices (thumb, index, middle, ring, pinky).

    Attributes:
        side: ``"right"`` or ``"left"``.
        use_pca, num_pca_comps, flat_hand_mean, tip_convention: as given to :func:`load_mano`.
    """

    layer_name = "MANO layer"
    num_betas = NUM_BETAS

    def __init__(
        self,
        data: Dict[str, Any],
        side: str = "right",
        use_pca: bool = False,
        num_pca_comps: int = 45,
        flat_hand_mean: bool = True,
        fix_left_shapedirs: bool = False,
        tip_convention: str = "manopth",
        dtype: torch.dtype = torch.float32,
        source: str = "MANO model",
    ) -> None:
        super().__init__()
        _check_side(side)
        validate_mano_dict(data, source)
        if not isinstance(num_pca_comps, int) or not 1 <= num_pca_comps <= NUM_HAND_POSE:
            raise ValueError(f"num_pca_comps must be an int in [1, {NUM_HAND_POSE}], got {num_pca_comps!r}")
        if fix_left_shapedirs and side != "left":
            raise ValueError("fix_left_shapedirs only applies to the left hand (side='left')")
        if not dtype.is_floating_point:
            raise TypeError(f"dtype must be a floating dtype, got {dtype}")
        self.side = side
        self.use_pca = bool(use_pca)
        self.num_pca_comps = int(num_pca_comps)
        self.flat_hand_mean = bool(flat_hand_mean)
        self.fix_left_shapedirs = bool(fix_left_shapedirs)
        self.tip_convention = tip_convention
        self.source = source

        def as_buffer(key: str) -> torch.Tensor:
            return torch.as_tensor(np.asarray(data[key], dtype=np.float64)).to(dtype)

        shapedirs = np.array(data["shapedirs"], dtype=np.float64)
        if fix_left_shapedirs:
            shapedirs[:, 0, :] *= -1.0
        posedirs = np.asarray(data["posedirs"], dtype=np.float64).reshape(NUM_VERTS * 3, -1).T
        parents = np.asarray(data["kintree_table"], dtype=np.int64)[0].copy()
        parents[0] = -1
        self.register_buffer("v_template", as_buffer("v_template"))
        self.register_buffer("shapedirs", torch.as_tensor(shapedirs).to(dtype))
        self.register_buffer("posedirs", torch.as_tensor(np.ascontiguousarray(posedirs)).to(dtype))
        self.register_buffer("J_regressor", as_buffer("J_regressor"))
        self.register_buffer("weights", as_buffer("weights"))
        self.register_buffer("hands_components", as_buffer("hands_components"))
        self.register_buffer("hands_mean", as_buffer("hands_mean"))
        mean = torch.zeros_like(self.hands_mean) if self.flat_hand_mean else self.hands_mean.clone()
        self.register_buffer("hand_pose_mean", mean)
        self.register_buffer("faces", torch.as_tensor(np.asarray(data["f"], dtype=np.int64)))
        self.register_buffer("parents", torch.as_tensor(parents))
        self.register_buffer("tip_ids", torch.as_tensor(tip_vertex_ids(tip_convention, side), dtype=torch.long))

    @property
    def num_joints(self) -> int:
        """Number of MANO joints (16); :class:`HandOutput` adds 5 fingertips."""
        return int(self.J_regressor.shape[0])

    @property
    def hand_pose_dim(self) -> int:
        """Width of ``hand_pose``: ``num_pca_comps`` with PCA, else 45."""
        return self.num_pca_comps if self.use_pca else NUM_HAND_POSE

    def extra_repr(self) -> str:
        return (f"side={self.side!r}, use_pca={self.use_pca}, num_pca_comps={self.num_pca_comps}, "
                f"flat_hand_mean={self.flat_hand_mean}, fix_left_shapedirs={self.fix_left_shapedirs}, "
                f"tip_convention={self.tip_convention!r}")

    def finger_pose(self, hand_pose: torch.Tensor) -> torch.Tensor:
        """Finger axis-angle pose ``(B, 45)`` (radians) that is skinned for ``hand_pose``.

        ``hand_pose_mean + hand_pose`` in axis-angle mode, ``hand_pose_mean + hand_pose @
        hands_components[:num_pca_comps]`` with PCA (``hand_pose`` then holds ``(B,
        num_pca_comps)`` coefficients).
        """
        check_tensor(hand_pose, "hand_pose", (None, self.hand_pose_dim), "float")
        if self.use_pca:
            hand_pose = hand_pose @ self.hands_components[: self.num_pca_comps]
        return self.hand_pose_mean + hand_pose

    def forward(
        self,
        global_orient: Optional[torch.Tensor] = None,
        hand_pose: Optional[torch.Tensor] = None,
        betas: Optional[torch.Tensor] = None,
        transl: Optional[torch.Tensor] = None,
    ) -> HandOutput:
        """Pose and shape the hand.

        Args:
            global_orient: ``(B, 3)`` axis-angle (radians) of the root, applied about the wrist
                joint ``J_0(betas)`` in the frame of the inputs.
            hand_pose: ``(B, 45)`` finger axis-angle (15 joints in native order, each local to
                its parent, radians), or ``(B, num_pca_comps)`` PCA coefficients when
                ``use_pca``; the hand mean is added unless ``flat_hand_mean``.
            betas: ``(B, 10)`` shape coefficients (unitless, typically within +-3).
            transl: ``(B, 3)`` metres, added to vertices and joints after skinning.

            Any argument may be ``None`` (zeros); with all ``None``, ``B = 1``. All given
            tensors must share ``B`` and the layer's dtype and device.

        Returns:
            :class:`HandOutput` with ``vertices (B, 778, 3)``, ``joints (B, 21, 3)`` (16 MANO
            joints then the fingertips, thumb, index, middle, ring, pinky), both in metres,
            and ``full_pose (B, 48)``.
        """
        return self._skin(global_orient, hand_pose, betas, transl)


def load_mano(
    path: Optional[Union[str, os.PathLike]] = None,
    side: str = "right",
    use_pca: bool = False,
    num_pca_comps: int = 45,
    flat_hand_mean: bool = True,
    fix_left_shapedirs: bool = False,
    tip_convention: str = "manopth",
    dtype: torch.dtype = torch.float32,
) -> MANOLayer:
    """Load the official MANO model as a :class:`MANOLayer` (CPU, ``dtype``).

    Args:
        path: ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl`` or a folder holding it (searched as in
            :func:`find_mano_file`); ``None`` uses ``$HOGAN_MANO_DIR``.
        side: ``"right"`` or ``"left"``; must agree with a file named ``MANO_RIGHT*`` /
            ``MANO_LEFT*``.
        use_pca: ``hand_pose`` holds ``num_pca_comps`` PCA coefficients instead of 45
            axis-angle values.
        num_pca_comps: 1..45 PCA components (ignored without ``use_pca``). Unlike smplx, 45 with
            ``use_pca=True`` is a full-rank PCA, not axis-angle.
        flat_hand_mean: if True (default) zero finger parameters give the flat template hand;
            if False the file's ``hands_mean`` is added, in PCA and in axis-angle mode alike.
        fix_left_shapedirs: negate the x row of the left model's ``shapedirs`` (the community
            fix of the MANO_LEFT shape bug; see the module docstring). Left hand only.
        tip_convention: fingertip vertex ids, ``"manopth"`` (default, DexYCB), ``"ho3d"`` or
            ``"smplx"`` (see :mod:`hogan.hand.joints`).
        dtype: floating dtype of the buffers.

    Returns:
        The layer; move it with ``.to(device)``.
    """
    _check_side(side)
    file = find_mano_file(path, side)
    base = os.path.basename(file).upper()
    named = "RIGHT" if "MANO_RIGHT" in base else "LEFT" if "MANO_LEFT" in base else None
    if named is not None and named.lower() != side:
        raise ValueError(f"{file} is the {named.lower()} hand but side={side!r}; pass side={named.lower()!r}")
    data = read_mano_pkl(file, side)
    return MANOLayer(data, side=side, use_pca=use_pca, num_pca_comps=num_pca_comps,
                     flat_hand_mean=flat_hand_mean, fix_left_shapedirs=fix_left_shapedirs,
                     tip_convention=tip_convention, dtype=dtype, source=file)
