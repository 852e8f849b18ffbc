"""Datasets and the assets their geometry needs, built from a data config.

The one place that turns a :class:`hogan.config.DataConfig` (any object with its fields: this
module does not import the config, which sits a layer above) into

- the frame dataset of a split (:func:`build_frame_dataset`) and the pairs over it
  (:func:`build_pair_dataset`: random pairs for training, the fixed list for evaluation);
- the hand model and the ``{name: ObjectMesh}`` objects of the unified surface atlas
  (:func:`build_assets`);
- the dataset's complete keyword arguments (:func:`resolve_dataset_args`), so that a resolved
  config names every argument the dataset was built with.

Training, evaluation, the tools and the contact sheet all build their data here.
"""
from __future__ import annotations

import inspect
import os
from typing import Any, Dict, Mapping, Tuple

from hogan.utils.errors import ConfigError, MissingFileError

__all__ = ["resolve_dataset_args", "build_frame_dataset", "build_pair_dataset", "build_assets"]

_NOT_ARGS = ("self", "split")


def resolve_dataset_args(name: str, args: Mapping[str, Any], image_size: int) -> Dict[str, Any]:
    """Every keyword argument the dataset ``name`` takes (except ``split``), with its default where
    ``args`` does not give it.

    ``image_size`` is set from the data config unless ``args`` has its own (which must then agree,
    checked when the dataset is built). A dataset class may define ``resolve_args(args) -> dict``
    (the synthetic set: its :class:`~hogan.data.synthetic.SyntheticConfig` fields); otherwise the
    defaults come from its constructor's signature. Values are returned as plain types (tuples as
    lists) so that the result round-trips through YAML unchanged.

    Raises:
        KeyError: ``name`` is not a registered dataset (the message lists them).
        TypeError: ``args`` has a key the dataset does not take (the valid keys are listed).
    """
    from hogan.data.registry import DATASETS
    import hogan.data  # noqa: F401  (registers the built-in datasets)

    if name not in DATASETS:
        raise KeyError(f"unknown dataset {name!r}; registered datasets: {sorted(DATASETS)}")
    if not isinstance(args, Mapping):
        raise TypeError(f"data.args must be a mapping, got {type(args).__name__}")
    factory = DATASETS[name]
    out = dict(args)
    params = inspect.signature(factory).parameters
    if "image_size" in params or hasattr(factory, "resolve_args"):
        out.setdefault("image_size", image_size)
    resolver = getattr(factory, "resolve_args", None)
    if resolver is not None:
        out = dict(resolver(out))
    else:
        valid = [k for k, p in params.items() if k not in _NOT_ARGS and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
        if not any(p.kind is p.VAR_KEYWORD for p in params.values()):
            unknown = sorted(set(out) - set(valid))
            if unknown:
                raise TypeError(f"unknown data.args {unknown} for the {name} dataset; valid: {valid}")
        for key in valid:
            if params[key].default is not params[key].empty:
                out.setdefault(key, params[key].default)
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in out.items()}


def build_frame_dataset(data, split: str = "train"):
    """The frame dataset of ``data`` (a DataConfig, whose ``args`` are resolved) for ``split``.

    Raises:
        ValueError: the dataset's image side differs from ``data.image_size``.
    """
    from hogan.data.registry import build_dataset

    base = build_dataset(data.name, split=split, **data.args)
    if getattr(base, "image_size", data.image_size) != data.image_size:
        raise ValueError(f"data.image_size={data.image_size} but the {data.name} dataset has {base.image_size}; "
                         f"set data.image_size={base.image_size} (or data.args.image_size={data.image_size})")
    return base


def build_pair_dataset(data, split: str = "train", mode: str = "random", seed: int = 0, base=None):
    """``(frame dataset, PairDataset)`` of ``data`` for ``split``.

    Args:
        data: a DataConfig (``name``, ``args``, ``image_size``, ``repeats``).
        split: dataset split.
        mode: ``"random"`` (pairs drawn per epoch from ``seed``) or ``"fixed"`` (the dataset's fixed
            test-pair list, which must exist).
        seed: seed of the random pairs (the training seed).
        base: an already built frame dataset of this split (else it is built).
    """
    from hogan.data.pairs import PairDataset, load_pairs

    base = build_frame_dataset(data, split) if base is None else base
    pairs = None
    if mode == "fixed":
        path = getattr(base, "test_pairs_path", None)
        if path is None or not os.path.isfile(path):
            raise FileNotFoundError(f"the {data.name} dataset has no fixed test pair list"
                                    + (f" ({path} not found)" if path else ""))
        pairs, _ = load_pairs(path)
    return base, PairDataset(base, mode=mode, pairs=pairs, seed=seed, repeats=data.repeats)


def build_assets(data, base=None) -> Tuple[Any, Dict[str, Any]]:
    """The hand model and the ``{name: ObjectMesh}`` objects the surface atlas of ``data`` needs.

    Synthetic data: the procedural objects the dataset was generated with (from its ``info``, or
    ``data.objects`` / every procedural object) at the dataset's face budget, and the dataset's
    hand model. Real data: the YCB models of ``data.objects`` (or of the objects ``base`` shows,
    sampled over ~200 frames), and the MANO right hand at ``data.hand_model`` (full pose, flat hand
    mean, as the annotations use it). The YCB root is the dataset's own (``base.ycb_root``: the
    DexYCB and HO-3D loaders expose the folder their crops used) when it knows one, else
    ``data.ycb_root`` (environment variables expanded), else ``$HOGAN_YCB_ROOT``.

    Raises:
        MissingFileError (a FileNotFoundError): a YCB model is missing; the message says which
            root was used and where it came from (and lists the models under it).
        ConfigError: ``data.ycb_root`` / ``data.hand_model`` name an unset environment variable.
    """
    from hogan.hand import load_hand_model

    if data.name == "synthetic":
        from hogan.objects.procedural import list_procedural_objects, load_procedural_object

        info = getattr(base, "info", None)
        names = list(data.objects) or (info["objects"] if info else []) or list_procedural_objects()
        if info:
            max_faces = info["config"]["obj_max_faces"]
        else:
            from hogan.data.synthetic import SyntheticConfig

            max_faces = data.args.get("obj_max_faces", SyntheticConfig().obj_max_faces)
        objects = {n: load_procedural_object(n, max_faces=max_faces) for n in names}
        hand = load_hand_model(info["hand_model"] if info else data.hand_model)
        return hand, objects
    from hogan.objects.ycb import load_ycb_object

    names = list(data.objects)
    if not names and base is not None:
        names = sorted({base[i]["obj_name"] for i in range(0, len(base), max(1, len(base) // 200))})
    if not names:
        raise ValueError("data.objects is empty and no dataset was given to list the objects; "
                         "set data.objects=[name, ...]")
    ycb_root, source = _ycb_root(data, base)
    objects = {}
    for n in names:
        try:
            objects[n] = load_ycb_object(n, root=ycb_root, max_faces=data.obj_max_faces)
        except FileNotFoundError as e:
            where = f"YCB root {str(ycb_root)!r} (from {source})" if ycb_root is not None else \
                "no YCB root (the dataset knows none, data.ycb_root and $HOGAN_YCB_ROOT are unset)"
            raise MissingFileError(f"the YCB model of object {n!r} is missing, using {where}: {e}") from e
    hand_path = os.path.expandvars(data.hand_model)
    if "$" in hand_path:
        raise ConfigError(f"data.hand_model={data.hand_model!r}: set the environment variable it names "
                          f"(the MANO folder holding MANO_RIGHT.pkl) or give the path directly")
    hand = load_hand_model(hand_path, use_pca=False, flat_hand_mean=True)
    return hand, objects


def _ycb_root(data, base) -> Tuple[Any, str]:
    """``(root or None, where it came from)``: the dataset's ``ycb_root``, ``data.ycb_root``, ``$HOGAN_YCB_ROOT``."""
    known = getattr(base, "ycb_root", None)
    if known is not None:
        return os.fspath(known), f"the {data.name} dataset's ycb_root"
    if data.ycb_root:
        root = os.path.expandvars(data.ycb_root)
        if "$" in root:
            raise ConfigError(f"data.ycb_root={data.ycb_root!r}: set the environment variable it names "
                              "(the YCB root holding models/) or give the path directly")
        return root, "data.ycb_root"
    env = os.environ.get("HOGAN_YCB_ROOT")
    return (env, "$HOGAN_YCB_ROOT") if env else (None, "nothing")
