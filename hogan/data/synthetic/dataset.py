"""The synthetic dataset on disk: generation, the cache, the reader and the command line.

Frames are rendered (:mod:`hogan.data.synthetic.render`) and stored like HO-3D::

    <root>/info.json                     settings, their hash, generator version, sequence lists
    <root>/test_pairs.json               the fixed evaluation pairs (see hogan.data.pairs)
    <root>/<split>/<SEQ>/rgb/<FID>.png   colour image (RGB, 8 bit)
    <root>/<split>/<SEQ>/seg/<FID>.png   red = hand, green = object (visible pixels)
    <root>/<split>/<SEQ>/meta/<FID>.pkl  handPose (48), handBeta (10), handTrans (3), objRot
                                         (3, axis-angle), objTrans (3), objName, camMat (3x3),
                                         handJoints3D (21x3), objCorners3D (8x3)
    <root>/<split>/<SEQ>/skin.png, background.png

Unlike HO-3D, the annotations are in the **OpenCV** camera frame (``info.json`` says
``"frame": "opencv"``) and the hand parameters are those of the procedural hand
(``"hand_model": "procedural"``). Everything is determined by the config (and its seed):
:func:`ensure_synthetic` generates the dataset on first use into a folder named after the hash
of the settings (:meth:`SyntheticConfig.digest`), so a changed setting regenerates rather than
silently reusing old data. PNGs are written by :func:`hogan.utils.image.write_png`.

**Safe cache.** A dataset is generated into a temporary folder next to its final place and renamed
into place only when complete, so a folder named ``synthetic_<digest>`` is always a whole dataset.
Two processes asking for the same dataset at once (e.g. the ranks of a multi-GPU run) take turns
on a lock file ``<cache_root>/.synthetic_<digest>.lock`` (``fcntl.flock``): one generates, the
other waits and then uses the finished folder. Where locking is unavailable, a process that finds
the folder completed by another one when it goes to rename its own copy discards its copy and
uses the existing one. Created folders and files follow the user's umask (``0o777 & ~umask`` /
``0o666 & ~umask``), not the private ``0o700`` of :func:`tempfile.mkdtemp`.

**Reading is checked.** The per-frame meta pickles go through the allow-listed unpickler
(:func:`hogan.utils.safe_pickle.load_pickle`: a pickle naming any global other than numpy arrays
and a few inert builtins is refused with :class:`~hogan.utils.errors.UnsafeFileError`) and
:func:`hogan.data.ho3d.parse_meta` (every key present, the right shape, finite); images are read
with :func:`hogan.data.sample.read_image_file`, so a truncated or corrupt PNG is a
:class:`~hogan.utils.errors.DataError` naming the file.
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import logging
import os
import pickle
import shutil
import tempfile
from typing import Any, Dict, Iterator, Mapping, Optional, Sequence

import numpy as np
import torch
from tqdm import tqdm

from hogan.data.ho3d import parse_meta
from hogan.data.registry import register_dataset
from hogan.data.sample import FrameDataset, image_to_tensor, mask_to_tensor, read_image_file
from hogan.data.synthetic.appearance import sample_identity
from hogan.data.synthetic.config import GENERATOR_VERSION, SyntheticConfig, default_cache_root
from hogan.data.synthetic.grasp import axis_angle, rodrigues, sequence_poses
from hogan.data.synthetic.render import SyntheticContext, atlas_image, render_frames, segmentation_image
from hogan.utils.config import config_from_dict
from hogan.utils.errors import DataError, MissingFileError
from hogan.utils.image import write_png
from hogan.utils.io import atomic_write_bytes, default_dir_mode
from hogan.utils.safe_pickle import load_pickle

__all__ = ["generate_synthetic", "ensure_synthetic", "SyntheticDataset", "main"]

log = logging.getLogger("hogan.data")

#: The keys of every frame's ``meta/<FID>.pkl`` (all are checked when a sample is read).
META_KEYS = ("handPose", "handBeta", "handTrans", "objRot", "objTrans", "objName", "camMat", "handJoints3D",
             "objCorners3D")


# ----------------------------------------------------------------------------------------------
# generation

def _generate_sequence(ctx: SyntheticContext, cfg: SyntheticConfig, rng: np.random.Generator,
                       folder: str) -> Dict[str, Any]:
    """Generate one sequence into ``folder`` (``rgb/``, ``seg/``, ``meta/``, ``skin.png``,
    ``background.png``; module docs); returns its ``info.json`` entry."""
    betas, obj_name, skin, background = sample_identity(ctx, cfg, rng)
    frames, K = sequence_poses(ctx, cfg, rng, obj_name, betas)
    img, frag, out = render_frames(ctx, cfg, obj_name, betas, atlas_image(ctx, skin, obj_name), background, K, frames)
    mesh = ctx.objects[obj_name]
    fh = ctx.atlas.num_hand_faces
    corners = mesh.verts.double().numpy()
    lo, hi = corners.min(0), corners.max(0)
    box = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    for d in ("rgb", "seg", "meta"):
        os.makedirs(os.path.join(folder, d), exist_ok=True)
    for i, f in enumerate(frames):
        fid = f"{i:04d}"
        write_png(os.path.join(folder, "rgb", fid + ".png"), img[i].permute(1, 2, 0).numpy(), value_range=(0, 1))
        write_png(os.path.join(folder, "seg", fid + ".png"), segmentation_image(frag.pix_to_face[i], fh),
                  value_range=(0, 1))
        meta = {
            "handPose": f["hand_pose"].astype(np.float32), "handBeta": betas.numpy().astype(np.float32),
            "handTrans": f["hand_trans"].astype(np.float32), "objRot": axis_angle(f["obj_rot"]).astype(np.float32),
            "objTrans": f["obj_trans"].astype(np.float32), "objName": obj_name, "camMat": K.astype(np.float32),
            "handJoints3D": out.joints[i].numpy().astype(np.float32),
            "objCorners3D": (box @ f["obj_rot"].T + f["obj_trans"]).astype(np.float32),
        }
        atomic_write_bytes(os.path.join(folder, "meta", fid + ".pkl"), pickle.dumps(meta, protocol=4))
    write_png(os.path.join(folder, "skin.png"), skin, value_range=(0, 1))
    write_png(os.path.join(folder, "background.png"), background, value_range=(0, 1))
    return {"object": obj_name, "frames": len(frames)}


def generate_synthetic(cfg: SyntheticConfig, out_dir: str, progress: bool = True) -> str:
    """Generate the dataset of ``cfg`` into ``out_dir`` (written to a temporary folder, then moved).

    Returns ``out_dir``. An existing ``out_dir`` is an error (nothing is overwritten), also when
    it appears while this call generates (``FileExistsError``; the temporary folder is removed).
    Folders and files get the modes the user's umask gives.
    """
    return _generate(cfg, out_dir, progress, reuse=False)


def _read_info(root: str) -> Optional[Dict[str, Any]]:
    """``<root>/info.json`` as a dict, or None when the file does not exist.

    Raises:
        DataError: the file is not JSON or not an object (truncated or edited), naming it.
    """
    path = os.path.join(root, "info.json")
    if not os.path.isfile(path):
        return None
    try:
        with open(path, "rb") as fh:
            info = json.loads(fh.read().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataError(f"{path}: not a readable synthetic dataset description ({exc}); remove {root} "
                        f"to regenerate it") from None
    if not isinstance(info, dict):
        raise DataError(f"{path}: expected a JSON object, got {type(info).__name__}; remove {root} to regenerate it")
    return info


def _is_complete(root: str, cfg: SyntheticConfig) -> bool:
    """Whether ``root`` holds the finished dataset of ``cfg`` (its ``info.json`` has ``cfg``'s digest).

    Raises:
        DataError: ``root`` holds a dataset with another digest, or an unreadable ``info.json``.
    """
    info = _read_info(root)
    if info is None:
        return False
    if info.get("digest") != cfg.digest():
        raise DataError(f"{root} holds a dataset with digest {info.get('digest')}, expected {cfg.digest()}; remove it")
    return True


def _generate(cfg: SyntheticConfig, out_dir: str, progress: bool, reuse: bool) -> str:
    """:func:`generate_synthetic`; with ``reuse``, a complete dataset of ``cfg`` found at ``out_dir``
    (before starting or when renaming the finished temporary copy) is used instead and the
    temporary copy is discarded."""
    from hogan.data.pairs import make_test_pairs, save_pairs

    out_dir = os.path.abspath(out_dir)
    if os.path.exists(out_dir):
        if reuse:
            if _is_complete(out_dir, cfg):
                return out_dir
            raise FileExistsError(f"{out_dir} exists but is not a finished synthetic dataset (no info.json); remove it")
        raise FileExistsError(f"{out_dir} already exists; remove it or choose another --out")
    parent = os.path.dirname(out_dir)
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=".tmp_synthetic_", dir=parent)
    try:
        os.chmod(tmp, default_dir_mode())  # mkdtemp makes it private (0o700); the dataset is not
        torch.manual_seed(cfg.seed)
        ctx = SyntheticContext(cfg)
        seqs = {"train": [f"T{i:04d}" for i in range(cfg.num_train_sequences)],
                "test": [f"E{i:04d}" for i in range(cfg.num_test_sequences)]}
        info_seq: Dict[str, Dict[str, Any]] = {}
        jobs = [(split, name) for split in ("train", "test") for name in seqs[split]]
        bar = tqdm(jobs, desc="synthetic sequences", unit="seq", disable=not progress)
        for split, name in bar:
            # One generator per sequence, derived from the master seed and the sequence name,
            # so any sequence can be regenerated on its own.
            words = [cfg.seed] + [ord(c) for c in name]
            rng = np.random.default_rng(words)
            info_seq[name] = dict(split=split, **_generate_sequence(ctx, cfg, rng, os.path.join(tmp, split, name)))
        info = {"generator_version": GENERATOR_VERSION, "config": cfg.to_dict(), "digest": cfg.digest(),
                "frame": "opencv", "hand_model": cfg.hand_model, "sequences": info_seq, "splits": seqs,
                "objects": ctx.object_names}
        atomic_write_bytes(os.path.join(tmp, "info.json"), json.dumps(info, indent=1).encode())
        test = SyntheticDataset(root=tmp, split="test")
        f = cfg.frames_per_sequence
        capacity = cfg.num_test_sequences * f * (f - 1)  # ordered within-sequence pairs
        pairs = make_test_pairs(test, min(cfg.num_test_pairs, capacity), seed=cfg.seed)
        save_pairs(os.path.join(tmp, "test_pairs.json"), pairs, meta={"dataset": "synthetic", "digest": cfg.digest()},
                   base=test)
        try:
            os.rename(tmp, out_dir)  # atomic; fails if another process put a dataset there meanwhile
        except OSError:
            if not os.path.isdir(out_dir):  # not "the destination exists" (ENOTEMPTY / EEXIST)
                raise
            if reuse and _is_complete(out_dir, cfg):
                log.info("%s was completed by another process meanwhile; using it", out_dir)
                shutil.rmtree(tmp, ignore_errors=True)
                return out_dir
            raise FileExistsError(f"{out_dir} appeared while the dataset was being generated; remove it or "
                                  f"choose another --out") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir


@contextlib.contextmanager
def _cache_lock(path: str) -> Iterator[None]:
    """Hold an exclusive ``fcntl.flock`` on ``path`` (created with the umask's file mode, kept).

    Where ``fcntl`` or file locking is unavailable (some network file systems), nothing is
    locked: :func:`_generate` then still keeps the cache consistent (the rename check).
    """
    try:
        import fcntl
    except ImportError:  # not POSIX
        yield
        return
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            log.info("waiting for another process generating the synthetic dataset (lock %s)", path)
            fcntl.flock(fd, fcntl.LOCK_EX)
        except OSError as exc:
            log.warning("cannot lock %s (%s); generating without a lock", path, exc)
        yield
    finally:
        os.close(fd)  # releases the lock


def ensure_synthetic(cfg: SyntheticConfig, cache_root: Optional[str] = None, progress: bool = True) -> str:
    """The folder of ``cfg``'s dataset under ``cache_root``, generating it on first use.

    The folder is ``<cache_root>/synthetic_<digest>``; the digest covers every setting and the
    generator version, so changed settings get a new folder. Safe under concurrency: processes
    asking for the same dataset take turns on ``<cache_root>/.synthetic_<digest>.lock``, and one
    that finds the dataset finished (before, while waiting, or when renaming its own copy) uses
    it. A complete folder is never modified.

    Raises:
        DataError: the folder holds a dataset of another digest or an unreadable ``info.json``.
        FileExistsError: the folder exists but is not a finished dataset (no ``info.json``).
    """
    cache = cache_root or default_cache_root()
    root = os.path.join(cache, f"synthetic_{cfg.digest()}")
    if _is_complete(root, cfg):
        return root
    os.makedirs(cache, exist_ok=True)
    with _cache_lock(os.path.join(cache, f".synthetic_{cfg.digest()}.lock")):
        if _is_complete(root, cfg):  # another process generated it while this one waited
            return root
        log.info("generating the synthetic dataset (seed %d) into %s", cfg.seed, root)
        return _generate(cfg, root, progress, reuse=True)


# ----------------------------------------------------------------------------------------------
# reading

@register_dataset("synthetic")
class SyntheticDataset(FrameDataset):
    """Frames of the synthetic dataset as samples (see :mod:`hogan.data.sample`).

    Args:
        root: a generated dataset folder; if None it is ``ensure_synthetic(config, cache_root)``.
        split: ``"train"`` or ``"test"``.
        cache_root: where generated datasets are cached (default :func:`default_cache_root`).
        generate: allow generation when ``root`` is None and the cache has no such dataset.
        **config: :class:`SyntheticConfig` fields (``seed``, ``image_size``, ...), used when
            ``root`` is None.

    Samples carry ``mask_hand`` / ``mask_obj`` (rendered visibility masks) and
    ``source = "synthetic"``; the hand parameters are those of the procedural hand.

    Raises:
        MissingFileError: no ``info.json`` in ``root`` (or no cached dataset and ``generate`` is
            False); a sample's image, segmentation or meta file is missing (named).
        DataError: an unreadable ``info.json``; a sample's PNG that does not decode completely, or
            a meta pickle that is truncated or fails :func:`hogan.data.ho3d.parse_meta` (file and
            key named).
        UnsafeFileError: a meta pickle naming a global outside the allow-list (nothing is run).
    """

    name = "synthetic"

    @classmethod
    def resolve_args(cls, args: Mapping[str, Any]) -> Dict[str, Any]:
        """The complete keyword arguments of a data config's ``args`` (see
        :func:`hogan.data.factory.resolve_dataset_args`): with ``root`` set, just ``{"root": root}``
        (the folder's own ``info.json`` holds its settings; ``image_size`` is then checked against
        the folder's); otherwise ``root: None``, ``cache_root`` and every :class:`SyntheticConfig`
        field with its default where not given. ``generate`` / ``progress`` are kept when given.

        Raises:
            TypeError: a key that is neither a :class:`SyntheticConfig` field nor a constructor
                argument (the valid keys are listed), or settings given together with ``root``.
        """
        args = dict(args)
        runtime = {k: args.pop(k) for k in ("generate", "progress") if k in args}
        root = args.pop("root", None)
        if root is not None:
            args.pop("image_size", None)
            if args:
                raise TypeError(f"synthetic dataset settings {sorted(args)} are only used when data.args.root is "
                                f"not set (root={root!r} holds a generated set with its own settings)")
            return {"root": root, **runtime}
        cache_root = args.pop("cache_root", None)
        fields = [f.name for f in dataclasses.fields(SyntheticConfig)]
        unknown = sorted(set(args) - set(fields))
        if unknown:
            raise TypeError(f"unknown synthetic dataset arguments {unknown}; valid: "
                            f"{['root', 'cache_root', 'generate', 'progress'] + fields}")
        cfg = config_from_dict(SyntheticConfig, args, "data.args")
        return {"root": None, "cache_root": cache_root, **cfg.to_dict(), **runtime}

    def __init__(self, root: Optional[str] = None, split: str = "train", cache_root: Optional[str] = None,
                 generate: bool = True, progress: bool = True, **config):
        super().__init__()
        if split not in ("train", "test"):
            raise ValueError(f"split must be 'train' or 'test', got {split!r}")
        if root is None:
            cfg = SyntheticConfig(**config)
            cache = cache_root or default_cache_root()
            expected = os.path.join(cache, f"synthetic_{cfg.digest()}")
            if not generate and not os.path.isfile(os.path.join(expected, "info.json")):
                raise MissingFileError(f"no synthetic dataset at {expected}; run "
                                        f"`python -m hogan.data.synthetic --out {expected} --seed {cfg.seed}`")
            root = ensure_synthetic(cfg, cache, progress=progress)
        elif config:
            raise TypeError(f"config keys {sorted(config)} are only used when root is None")
        info_path = os.path.join(root, "info.json")
        info = _read_info(root)
        if info is None:
            raise MissingFileError(f"{info_path} not found: {root} is not a generated synthetic dataset")
        self.info = info
        self.root = root
        self.split = split
        try:
            self.image_size = int(self.info["config"]["image_size"])
            for seq in self.info["splits"][split]:
                for i in range(int(self.info["sequences"][seq]["frames"])):
                    self._frames.append((seq, f"{i:04d}"))
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"{info_path}: not a synthetic dataset description (bad or missing entry: "
                            f"{type(exc).__name__}: {exc}); remove {root} to regenerate it") from None
        self._finalise_index()

    @property
    def test_pairs_path(self) -> str:
        """The fixed evaluation pair list of this dataset."""
        return os.path.join(self.root, "test_pairs.json")

    def __getitem__(self, index: int) -> Dict[str, Any]:
        """The sample at ``index`` (the files are checked as the class docstring says)."""
        seq, fid = self._frames[self._check_index(index)]
        folder = os.path.join(self.root, self.split, seq)
        rgb = read_image_file(os.path.join(folder, "rgb", fid + ".png"), "synthetic colour image")
        seg = read_image_file(os.path.join(folder, "seg", fid + ".png"), "synthetic segmentation image")
        meta_path = os.path.join(folder, "meta", fid + ".pkl")
        meta = parse_meta(load_pickle(meta_path, what="a synthetic frame meta file"), META_KEYS, meta_path)
        return {
            "image": image_to_tensor(rgb[:, :, ::-1]),
            "K": torch.as_tensor(meta["camMat"], dtype=torch.float32),
            "hand_pose": torch.as_tensor(meta["handPose"], dtype=torch.float32),
            "hand_betas": torch.as_tensor(meta["handBeta"], dtype=torch.float32),
            "hand_trans": torch.as_tensor(meta["handTrans"], dtype=torch.float32),
            "obj_rot": torch.as_tensor(rodrigues(meta["objRot"]), dtype=torch.float32),
            "obj_trans": torch.as_tensor(meta["objTrans"], dtype=torch.float32),
            "obj_name": str(meta["objName"]),
            "seq": seq, "frame": fid, "hand_side": "right",
            "mask_hand": mask_to_tensor(seg[:, :, 0]), "mask_obj": mask_to_tensor(seg[:, :, 1]),
            "hand_joints": torch.as_tensor(meta["handJoints3D"], dtype=torch.float32),
            "source": "synthetic",
        }


def main(argv: Optional[Sequence[str]] = None) -> int:
    """CLI: ``python -m hogan.data.synthetic --out DIR --seed S [...]``."""
    defaults = SyntheticConfig()
    p = argparse.ArgumentParser(prog="python -m hogan.data.synthetic", description="Generate the synthetic hand-object dataset.")
    p.add_argument("--out", required=True, help="output folder (must not exist)")
    p.add_argument("--seed", type=int, default=defaults.seed)
    p.add_argument("--image-size", type=int, default=defaults.image_size)
    p.add_argument("--train-sequences", type=int, default=defaults.num_train_sequences)
    p.add_argument("--test-sequences", type=int, default=defaults.num_test_sequences)
    p.add_argument("--frames", type=int, default=defaults.frames_per_sequence, help="frames per sequence")
    p.add_argument("--objects", default="", help="comma-separated procedural object names (default: all)")
    p.add_argument("--test-pairs", type=int, default=defaults.num_test_pairs)
    args = p.parse_args(argv)
    cfg = SyntheticConfig(seed=args.seed, image_size=args.image_size, num_train_sequences=args.train_sequences,
                          num_test_sequences=args.test_sequences, frames_per_sequence=args.frames,
                          objects=tuple(o for o in args.objects.split(",") if o), num_test_pairs=args.test_pairs)
    out = generate_synthetic(cfg, args.out)
    print(f"wrote the synthetic dataset ({cfg.num_train_sequences} train + {cfg.num_test_sequences} test sequences "
          f"x {cfg.frames_per_sequence} frames, {cfg.image_size}px) to {out}")
    return 0

