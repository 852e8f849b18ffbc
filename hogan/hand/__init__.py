"""Hand models with one interface: the MANO layer and the procedural MANO-compatible hand.

Both are ``nn.Module`` s with ``forward(global_orient (B, 3), hand_pose (B, 45), betas (B, 10),
transl (B, 3)) -> HandOutput`` (vertices and the 21 native keypoints in metres, the 48-value
pose), ``faces``, ``num_verts``, ``parents`` and ``side``. Pick one with :func:`load_hand_model`.

``HandOutput`` and ``ProceduralHand`` are imported on first use, and the MANO layer only when a
MANO file is asked for, so ``import hogan.hand`` stays light. The procedural hand's generator
(:mod:`hogan.hand.procedural_build`) is imported only when its bundled asset must be regenerated.
"""
from __future__ import annotations

import os
from typing import Any, Union

__all__ = ["load_hand_model", "HandOutput", "ProceduralHand", "HAND_MODEL_CHOICES"]

#: What :func:`load_hand_model` accepts, for error messages and ``--help`` texts.
HAND_MODEL_CHOICES = (
    "'procedural' (the generated hand, no download needed)",
    "a MANO pickle path such as '.../MANO_RIGHT.pkl'",
    "a folder holding MANO_RIGHT.pkl / MANO_LEFT.pkl (directly or in models/, mano/, mano/models/)",
)

_MANO_SUBDIRS = ((), ("models",), ("mano",), ("mano", "models"))


def _is_mano_folder(path: str) -> bool:
    names = ("MANO_RIGHT.pkl", "MANO_LEFT.pkl")
    return any(os.path.isfile(os.path.join(path, *sub, name)) for sub in _MANO_SUBDIRS for name in names)


def load_hand_model(name_or_path: Union[str, "os.PathLike[str]"] = "procedural", **kwargs: Any):
    """Build a hand model (CPU; move it with ``.to(device)``).

    Args:
        name_or_path: ``"procedural"`` -> :class:`hogan.hand.procedural.ProceduralHand`; a path
            to a ``.pkl`` file, or to a folder holding ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl``
            (searched like :func:`hogan.hand.mano.find_mano_file`) -> the MANO layer from
            :func:`hogan.hand.mano.load_mano`.
        **kwargs: passed on. For MANO: ``side``, ``use_pca``, ``num_pca_comps``,
            ``flat_hand_mean``, ``fix_left_shapedirs``, ``tip_convention``, ``dtype``. For the
            procedural hand: ``path`` (a custom ``.npz``) and ``dtype``; the MANO-only options
            are accepted only at the values that mean "plain axis-angle, flat mean" (``side=
            'right'``, ``use_pca=False``, ``num_pca_comps=45``, ``flat_hand_mean=True``), so one
            set of options can serve both models.

    Raises:
        ValueError: for an unknown name or a path that is neither a ``.pkl`` nor a MANO folder
            (the message lists the valid choices), or for options the model does not support.
    """
    if isinstance(name_or_path, str) and name_or_path == "procedural":
        return _load_procedural(**kwargs)
    if not isinstance(name_or_path, (str, os.PathLike)):
        raise TypeError(f"name_or_path must be a str or path, got {type(name_or_path).__name__}")
    path = os.fspath(name_or_path)
    if (path.lower().endswith(".pkl") and os.path.isfile(path)) or (os.path.isdir(path) and _is_mano_folder(path)):
        from hogan.hand.mano import load_mano

        return load_mano(path, **kwargs)
    if path.lower().endswith(".pkl"):
        why = "that .pkl file does not exist"
    elif os.path.isdir(path):
        why = "that folder holds no MANO_RIGHT.pkl / MANO_LEFT.pkl"
    else:
        why = "it is neither a known model name nor an existing .pkl file or folder"
    raise ValueError(f"unknown hand model {path!r} ({why}); valid choices: " + "; ".join(HAND_MODEL_CHOICES))


def _load_procedural(path=None, dtype=None, side: str = "right", use_pca: bool = False,
                     num_pca_comps: int = 45, flat_hand_mean: bool = True, **unknown: Any):
    from hogan.hand.procedural import ProceduralHand, load_procedural_hand_data

    if unknown:
        raise TypeError(f"load_hand_model('procedural') got unexpected options {sorted(unknown)}; "
                        "it accepts path, dtype (and side / use_pca / num_pca_comps / flat_hand_mean "
                        "at their no-op values)")
    if side != "right":
        raise ValueError(f"the procedural hand is a right hand only, got side={side!r}")
    if use_pca or num_pca_comps != 45 or not flat_hand_mean:
        raise ValueError("the procedural hand has no pose PCA and no mean pose: use_pca=False, "
                         "num_pca_comps=45 and flat_hand_mean=True are the only supported values")
    data = load_procedural_hand_data(path)
    if dtype is None:
        return ProceduralHand(data)
    return ProceduralHand(data, dtype=dtype)


def __getattr__(name: str):
    if name == "HandOutput":
        from hogan.hand.output import HandOutput

        return HandOutput
    if name == "ProceduralHand":
        from hogan.hand.procedural import ProceduralHand

        return ProceduralHand
    raise AttributeError(f"module 'hogan.hand' has no attribute {name!r}")
