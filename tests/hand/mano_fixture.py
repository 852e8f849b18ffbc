"""Synthetic MANO files for tests (the real model is not redistributable).

``write_fake_mano_pkl`` writes a pickle with the 13 keys, shapes and dtypes of the official
``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl`` (their layout: ``docs/data_formats.md``). By default it
also reproduces the official file's encoding: protocol 2, ``shapedirs`` as a chumpy ``Select``
over a ``Ch``, ``J_regressor`` as a ``scipy.sparse.csc.csc_matrix`` and the numpy 1.x global
names.
The pickle references the real global names (``chumpy.ch.Ch`` ...) although neither chumpy nor
the stand-in module is needed to read it back: the stand-ins are pickled under a private
module name, and the GLOBAL opcodes (plain text lines in protocol 2) are then renamed.

The mesh is a closed-tip tube with an open 16-edge "wrist" boundary and exactly MANO's
778 vertices and 1538 faces (a disc, like MANO), so that UV unwrapping and rendering behave
as on a real hand; the topology is fixed, the geometry varies a little with ``seed``.

Other tests import this file: keep ``write_fake_mano_pkl`` and ``write_fake_mano_uv_obj``
stable. Import it with ``sys.path`` pointing at ``tests/hand``.
"""
from __future__ import annotations

import os
import pickle
import sys
import types
from typing import Dict, Union

import numpy as np

__all__ = ["fake_mano_faces", "fake_mano_arrays", "write_fake_mano_pkl", "write_fake_mano_uv_obj",
           "write_pickle_with_globals"]

NUM_VERTS, NUM_FACES, NUM_JOINTS = 778, 1538, 16
_RINGS, _SEGS = 48, 16
_SPLIT_FACES = (100, 250, 400, 550, 700, 850, 1000, 1150, 1300)
_KINTREE_PARENTS = (4294967295, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14)
_STUB_MODULE = "_hogan_test_pickle_stubs"


# ------------------------------------------------------------------------------------------
# Stand-ins pickled under a private module, renamed afterwards


class _State:
    def __init__(self, **state) -> None:
        self.__dict__.update(state)

    def __getstate__(self) -> dict:
        return dict(self.__dict__)


def _stub_module() -> types.ModuleType:
    mod = sys.modules.get(_STUB_MODULE)
    if mod is None:
        mod = types.ModuleType(_STUB_MODULE)
        for name in ("Ch", "Select", "csc_matrix", "system"):
            cls = type(name, (_State,), {"__module__": _STUB_MODULE})
            cls.__qualname__ = name
            setattr(mod, name, cls)
        sys.modules[_STUB_MODULE] = mod
    return mod


def write_pickle_with_globals(obj: object, path: Union[str, os.PathLike], renames: Dict[str, str]) -> bytes:
    """Pickle ``obj`` with protocol 2, rename GLOBAL opcodes and write the bytes to ``path``.

    ``renames`` maps ``"stub_class_name"`` (a class of the private stub module: ``Ch``,
    ``Select``, ``csc_matrix`` or ``system``) or ``"module name"`` (any real global, e.g.
    ``"numpy._core.multiarray _reconstruct"``) to the ``"module name"`` the pickle should
    reference instead. Returns the bytes written.
    """
    data = pickle.dumps(obj, protocol=2)
    for old, new in renames.items():
        old_mod, _, old_name = old.rpartition(" ")
        old_mod = old_mod or _STUB_MODULE
        new_mod, _, new_name = new.rpartition(" ")
        data = data.replace(f"c{old_mod}\n{old_name}\n".encode(), f"c{new_mod}\n{new_name}\n".encode())
    with open(path, "wb") as fh:
        fh.write(data)
    return data


def _ch(x: np.ndarray):
    # The real Ch state also carries a set (hence the __builtin__.set global) and bookkeeping.
    return _stub_module().Ch(x=x, _dirty_vars=set(), _itr=None, _depends_on_deps={},
                             _make_dense=False, _make_sparse=False)


def _select(a, idxs: np.ndarray, shape) -> object:
    return _stub_module().Select(a=a, idxs=idxs, preferred_shape=tuple(shape), _dirty_vars={"a"},
                                 _itr=None, _depends_on_deps={})


def _csc_stub(dense: np.ndarray) -> object:
    cols, rows = np.nonzero(dense.T)  # the nonzeros in column-major order
    indptr = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=dense.shape[1]))]).astype(np.int32)
    return _stub_module().csc_matrix(_shape=tuple(dense.shape), maxprint=50, format="csc",
                                     indices=rows.astype(np.int32), indptr=indptr,
                                     data=dense[rows, cols].astype(np.float64))


# ------------------------------------------------------------------------------------------
# Geometry and parameters


def fake_mano_faces() -> np.ndarray:
    """``(1538, 3)`` int64 faces of the synthetic hand (fixed topology, independent of seed)."""
    faces = []
    for k in range(_RINGS - 1):
        for s in range(_SEGS):
            a, b = _SEGS * k + s, _SEGS * k + (s + 1) % _SEGS
            c, d = a + _SEGS, b + _SEGS
            faces += [(a, b, d), (a, d, c)]
    pole = _RINGS * _SEGS
    last = _SEGS * (_RINGS - 1)
    faces += [(last + s, last + (s + 1) % _SEGS, pole) for s in range(_SEGS)]
    faces = [list(f) for f in faces]
    new = pole + 1
    for fi in _SPLIT_FACES:  # centroid splits bring the counts to exactly 778 / 1538
        a, b, c = faces[fi]
        faces[fi] = [a, b, new]
        faces += [[b, c, new], [c, a, new]]
        new += 1
    out = np.asarray(faces, dtype=np.int64)
    assert out.shape == (NUM_FACES, 3) and new == NUM_VERTS
    return out


def _fake_template(rng: np.random.Generator, faces: np.ndarray) -> np.ndarray:
    t = np.linspace(0.0, 1.0, _RINGS)
    ang = 2 * np.pi * np.arange(_SEGS) / _SEGS
    scale = np.sqrt(np.clip(1.0 - t ** 6, 0.05, 1.0))  # rounded, capsule-like tip
    x = 0.045 * scale[:, None] * np.cos(ang)[None]
    y = 0.02 * scale[:, None] * np.sin(ang)[None]
    z = np.broadcast_to(0.17 * t[:, None], x.shape)
    ring = np.stack([x, y, z], -1).reshape(-1, 3)
    verts = np.concatenate([ring, [[0.0, 0.0, 0.178]], np.zeros((len(_SPLIT_FACES), 3))])
    for i, fi in enumerate(_SPLIT_FACES):
        a, b, _ = faces[fi]
        c = faces[NUM_FACES - 2 * len(_SPLIT_FACES) + 2 * i][1]
        verts[_RINGS * _SEGS + 1 + i] = verts[[a, b, c]].mean(0)
    verts = verts + rng.normal(scale=2e-4, size=verts.shape)
    return verts - np.array([0.0, 0.0, 0.03])  # wrist ring slightly below the origin


def fake_mano_arrays(side: str = "right", seed: int = 0, float32_exact: bool = False
                     ) -> Dict[str, Union[np.ndarray, str]]:
    """The 13 MANO keys with official shapes and dtypes, as plain numpy arrays.

    ``f`` uint32, ``kintree_table`` int64 with the root sentinel 4294967295, the other numeric
    keys float64; ``weights`` and ``J_regressor`` non-negative with rows summing to one;
    ``hands_components`` orthonormal rows; lengths in metres. ``side="left"`` mirrors x.
    ``float32_exact`` rounds the float64 values to float32-representable ones, for float64
    comparisons with loaders (smplx) that go through float32 internally.
    """
    if side not in ("right", "left"):
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    rng = np.random.default_rng(seed + (1000 if side == "left" else 0))
    faces = fake_mano_faces()
    v_template = _fake_template(rng, faces)
    if side == "left":
        v_template[:, 0] *= -1
    # Each joint averages a few vertices of two neighbouring rings on one side of the tube.
    j_reg = np.zeros((NUM_JOINTS, NUM_VERTS))
    for j in range(NUM_JOINTS):
        k = 2 if j == 0 else 12 + 10 * ((j - 1) % 3) + 2 * ((j - 1) // 3)
        start = int(rng.integers(0, _SEGS))
        cols = [_SEGS * kk + (start + s) % _SEGS for kk in (k, k + 1) for s in range(4)]
        w = rng.uniform(0.2, 1.0, size=len(cols))
        j_reg[j, cols] = w / w.sum()
    joints = j_reg @ v_template
    d2 = ((v_template[:, None] - joints[None]) ** 2).sum(-1)
    logits = -d2 / (2 * 0.02 ** 2)
    keep = np.argsort(d2, axis=1)[:, :3]
    weights = np.zeros_like(d2)
    np.put_along_axis(weights, keep, np.exp(np.take_along_axis(logits, keep, 1)
                                            - np.take_along_axis(logits, keep, 1).max(1, keepdims=True)), 1)
    weights /= weights.sum(1, keepdims=True)
    q, _ = np.linalg.qr(rng.normal(size=(45, 45)))
    out = {
        "v_template": v_template.astype(np.float64),
        "f": faces.astype(np.uint32),
        "shapedirs": rng.normal(scale=5e-3, size=(NUM_VERTS, 3, 10)),
        "posedirs": rng.normal(scale=2e-3, size=(NUM_VERTS, 3, 135)),
        "J_regressor": j_reg,
        "J": joints,
        "weights": weights,
        "kintree_table": np.array([_KINTREE_PARENTS, list(range(NUM_JOINTS))], dtype=np.int64),
        "hands_components": q.T.copy(),
        "hands_mean": rng.normal(scale=0.15, size=45),
        "hands_coeffs": rng.normal(scale=0.5, size=(1554, 45)),
        "bs_style": "lbs",
        "bs_type": "lrotmin",
    }
    if float32_exact:
        for key, value in out.items():
            if isinstance(value, np.ndarray) and value.dtype == np.float64:
                out[key] = value.astype(np.float32).astype(np.float64)
    return out


def write_fake_mano_pkl(
    path: Union[str, os.PathLike],
    side: str = "right",
    seed: int = 0,
    with_chumpy_objects: bool = True,
    csc: str = "stub",
    shapedirs_style: str = "select",
    float32_exact: bool = False,
) -> Dict[str, Union[np.ndarray, str]]:
    """Write a synthetic MANO pickle to ``path`` and return the arrays it encodes.

    Args:
        path: output file (``.../MANO_RIGHT.pkl`` for smplx, which picks the file by name).
        side, seed, float32_exact: see :func:`fake_mano_arrays`.
        with_chumpy_objects: True: encoded like the official file (``shapedirs`` a chumpy
            object, ``J_regressor`` a CSC matrix, ``numpy.core.multiarray`` names). False: a
            "cleaned" file of plain arrays that a bare ``pickle.load(encoding='latin1')``
            (smplx) can read.
        csc: with chumpy objects, ``"stub"`` (state dict under ``scipy.sparse.csc.csc_matrix``,
            as in the official file) or ``"scipy"`` (a real SciPy matrix, which pickles as
            ``scipy.sparse._csc.csc_matrix``).
        shapedirs_style: ``"select"`` (a ``Select`` over a permuted ``Ch``) or ``"ch"``.

    Returns:
        The plain arrays (as :func:`fake_mano_arrays`), i.e. what a reader must recover.
    """
    arrays = fake_mano_arrays(side, seed, float32_exact)
    obj: Dict[str, object] = dict(arrays)
    renames: Dict[str, str] = {}
    if with_chumpy_objects:
        sd = arrays["shapedirs"]
        if shapedirs_style == "select":
            perm = np.random.default_rng(seed + 7).permutation(sd.size)
            flat = np.empty(sd.size)
            flat[perm] = sd.ravel()
            obj["shapedirs"] = _select(_ch(flat), perm, sd.shape)
        elif shapedirs_style == "ch":
            obj["shapedirs"] = _ch(sd)
        else:
            raise ValueError(f"shapedirs_style must be 'select' or 'ch', got {shapedirs_style!r}")
        if csc == "stub":
            obj["J_regressor"] = _csc_stub(arrays["J_regressor"])
            renames["csc_matrix"] = "scipy.sparse.csc csc_matrix"
        elif csc == "scipy":
            import scipy.sparse
            obj["J_regressor"] = scipy.sparse.csc_matrix(arrays["J_regressor"])
        else:
            raise ValueError(f"csc must be 'stub' or 'scipy', got {csc!r}")
        renames.update({"Ch": "chumpy.ch Ch", "Select": "chumpy.reordering Select",
                        "numpy._core.multiarray _reconstruct": "numpy.core.multiarray _reconstruct"})
    write_pickle_with_globals(obj, path, renames)
    return arrays


def write_fake_mano_uv_obj(path: Union[str, os.PathLike], seed: int = 0) -> Dict[str, np.ndarray]:
    """Write a synthetic ``MANO_UV_right.obj``: 778 ``v``, 778 ``vn``, 891 ``vt``, 1538 ``f a/b/c``.

    The face vertex indices equal :func:`fake_mano_faces` (the ``f`` of every fake pickle);
    113 vertices get a second UV (a seam), used by about half of their face corners.

    Returns:
        ``{"verts" (778, 3) float64, "uvs" (891, 2) float32 in [0, 1] (exactly as written),
        "face_uvs" (1538, 3) int64, "faces" (1538, 3) int64}``, indices 0-based.
    """
    rng = np.random.default_rng(seed)
    faces = fake_mano_faces()
    verts = _fake_template(np.random.default_rng(seed), faces)
    n_seam = 891 - NUM_VERTS
    face_uvs = faces.copy()
    seam_verts = rng.choice(NUM_VERTS, size=n_seam, replace=False)
    for i, v in enumerate(seam_verts):
        corners = np.argwhere(faces == v)
        take = corners[rng.permutation(len(corners))[: max(1, len(corners) // 2)]]
        face_uvs[take[:, 0], take[:, 1]] = NUM_VERTS + i
    uvs = np.round(rng.uniform(0.0, 1.0, size=(891, 2)), 6)
    lines = ["# synthetic MANO UV map for tests"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in verts]
    lines += ["vn 0.000000 0.000000 1.000000"] * NUM_VERTS
    lines += [f"vt {u:.6f} {v:.6f}" for u, v in uvs]
    lines += [f"f {a + 1}/{ta + 1}/{a + 1} {b + 1}/{tb + 1}/{b + 1} {c + 1}/{tc + 1}/{c + 1}"
              for (a, b, c), (ta, tb, tc) in zip(faces, face_uvs)]
    with open(path, "w") as fh:
        fh.write("\n".join(lines) + "\n")
    return {"verts": verts, "uvs": uvs.astype(np.float32), "face_uvs": face_uvs, "faces": faces}
