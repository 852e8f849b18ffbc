"""Pose-transfer demo: animate a hand-object source image through new hand and object poses.

Without arguments (the embedded default)::

    python -m hogan.apps.pose_transfer

takes a synthetic source image of the shipped model's training distribution and moves its hand
and object along a smooth target trajectory (interpolated grasps and rotations), writing every
frame (source | generated | rendered ground truth) and an animated GIF.

With your own data::

    python -m hogan.apps.pose_transfer --source-image img.png --source-meta src.pkl --target-meta t1.pkl t2.pkl ...

where the meta files are HO3D-style dicts (``handPose`` (48), ``handBeta`` (10), ``handTrans``
(3), ``objRot`` (3 axis-angle or 3x3), ``objTrans`` (3), ``objName``, ``camMat`` (3x3)) in the
OpenCV camera frame (``--opengl`` converts HO-3D's OpenGL annotations; that needs the MANO model
of the checkpoint's hand). The hand parameters must belong to the hand model the checkpoint was
trained with, and the object must be one of its objects.

Meta files are untrusted input: they are read through the allow-listed unpickler (a pickle naming
any global beyond numpy arrays and a few inert builtins is refused, nothing is run) and every key
above is checked (present, the right number of values, finite; ``camMat`` with positive focal
lengths; a 3x3 ``objRot`` a rotation; the object in front of the camera). All files and options
(``--fps`` > 0, ``--frames`` >= 1) are checked before the model is loaded or anything is written;
a mistake is one ``error: ...`` line on stderr and exit status 2 (``--debug`` for the traceback).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from typing import Any, Dict, List, Optional

import cv2
import numpy as np
import torch
from tqdm import tqdm

from hogan.apps.common import hstack, load_inference, synthetic_config_of, write_gif, write_png
from hogan.utils.cli import run_cli
from hogan.utils.errors import ConfigError, DataError

#: The keys a meta file must hold (``objRot`` is checked separately: 3 axis-angle values or 3x3).
META_KEYS = ("handPose", "handBeta", "handTrans", "objTrans", "objName", "camMat")


def _meta_sample(meta: Dict[str, Any], image: Optional[torch.Tensor], size: int, scale: float, opengl: bool,
                 hand_model) -> dict:
    """A sample dict from a meta checked by :func:`_load_meta` (``objRot`` already a 3x3 matrix)."""
    from hogan.data.ho3d import opengl_to_opencv_mano

    pose, trans, betas = meta["handPose"], meta["handTrans"], meta["handBeta"]
    rot, t_obj = meta["objRot"], meta["objTrans"]
    if opengl:
        with torch.no_grad():
            j0 = hand_model(global_orient=torch.zeros(1, 3), hand_pose=torch.zeros(1, 45),
                            betas=torch.as_tensor(betas, dtype=torch.float32)[None], transl=torch.zeros(1, 3)).joints[0, 0]
        pose, trans = opengl_to_opencv_mano(pose, trans, j0.double().numpy())
        d = np.diag([1.0, -1.0, -1.0])
        rot, t_obj = d @ rot, d @ t_obj
    K = meta["camMat"].copy()
    K[:2] *= scale  # the image was resized by `scale` (same for x and y)
    K[:2, 2] += 0.5 * scale - 0.5
    f32 = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float32)  # noqa: E731
    return {"image": image if image is not None else torch.zeros(3, size, size), "K": f32(K), "hand_pose": f32(pose),
            "hand_betas": f32(betas), "hand_trans": f32(trans), "obj_rot": f32(rot), "obj_trans": f32(t_obj),
            "obj_name": meta["objName"], "seq": "user", "frame": "0", "hand_side": "right"}


def _load_meta(path: str, opengl: bool = False) -> Dict[str, Any]:
    """Read and check a pose-transfer meta file (an HO3D-style dict, see the module docstring).

    Returns the checked keys as float64 arrays (``handPose (48,)``, ``handBeta (10,)``,
    ``handTrans (3,)``, ``objRot`` as a ``(3, 3)`` matrix, ``objTrans (3,)``, ``camMat (3, 3)``)
    and ``objName`` as ``str``.

    Raises:
        MissingFileError: no such file.
        UnsafeFileError: the pickle names a global outside the allow-list (nothing was run).
        DataError: naming the file (and the key): a truncated / corrupt pickle, not a dict, a
            missing key, a wrong number of values, a non-finite value, a 3x3 ``objRot`` that is not
            a rotation, or the object at or behind the camera plane (``objTrans`` z, after the
            OpenGL flip when ``opengl``).
    """
    from hogan.data.ho3d import meta_array, parse_meta, rotvec_to_matrix
    from hogan.utils.safe_pickle import load_pickle

    raw = load_pickle(path, what="a pose-transfer meta file (an HO3D-style dict)")
    meta = parse_meta(raw, META_KEYS, path)
    rot = meta_array(raw, "objRot", path, (3,), (3, 3))
    if rot.shape == (3, 3):
        err = float(np.abs(rot @ rot.T - np.eye(3)).max())
        if err > 1e-3 or abs(float(np.linalg.det(rot)) - 1.0) > 1e-3:
            raise DataError(f"{path}: key 'objRot' is a 3x3 matrix but not a rotation (|R R^T - I| = {err:.3g}, "
                            f"det = {float(np.linalg.det(rot)):.4g})")
    else:
        rot = rotvec_to_matrix(rot)
    meta["objRot"] = rot
    z = -meta["objTrans"][2] if opengl else meta["objTrans"][2]
    if not z > 0:
        raise DataError(f"{path}: key 'objTrans' puts the object at or behind the camera (z = {z:.4g} in the OpenCV "
                        f"frame){'' if opengl else '; pass --opengl for annotations in the OpenGL frame of HO-3D'}")
    return meta


def _check_options(fps: float, frames: int, batch_size: int) -> None:
    """Raise :class:`~hogan.utils.errors.ConfigError` for ``fps <= 0`` (or not finite),
    ``frames < 1`` or ``batch_size < 1``."""
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not math.isfinite(fps) or fps <= 0:
        raise ConfigError(f"--fps must be a positive number of frames per second, got {fps!r}")
    if isinstance(frames, bool) or not isinstance(frames, int) or frames < 1:
        raise ConfigError(f"--frames must be a positive integer, got {frames!r}")
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
        raise ConfigError(f"batch_size must be a positive integer, got {batch_size!r}")


def run(checkpoint: str, out: str, frames: int = 24, seed: int = 0, device: str = "cpu", fps: float = 8.0,
        source_image: Optional[str] = None, source_meta: Optional[str] = None, target_meta: Optional[List[str]] = None,
        opengl: bool = False, batch_size: int = 8, progress: bool = True, method: str = "hogan") -> dict:
    """Run the demo; returns ``{"frames": [paths], "gif": path}``. ``method`` is one of
    :data:`hogan.inference.METHODS` (``classical`` / ``coarse`` show the no-learning baselines).

    The options, the source image and every meta file are checked before the model is loaded
    and before anything is written.

    Raises:
        ConfigError: ``fps <= 0``, ``frames < 1`` or ``batch_size < 1``.
        ValueError: only some of ``source_image`` / ``source_meta`` / ``target_meta`` given, or a
            source image that is not square.
        MissingFileError / DataError / UnsafeFileError: a missing, incomplete or unsafe image or
            meta file (see :func:`_load_meta`), naming the file.
    """
    from hogan.data import collate_pairs
    from hogan.data.sample import image_to_tensor, read_image_file

    _check_options(fps, frames, batch_size)
    user = source_image is not None or source_meta is not None or target_meta
    if user:
        if not (source_image and source_meta and target_meta):
            raise ValueError("give --source-image, --source-meta and at least one --target-meta together")
        rgb = read_image_file(source_image, "source image")
        h, w = rgb.shape[:2]
        if h != w:
            raise ValueError(f"the source image must be a square crop around the hand and object, got {w}x{h}")
        src_meta = _load_meta(source_meta, opengl)
        tgt_metas = [_load_meta(p, opengl) for p in target_meta]
    model = load_inference(checkpoint, device=device, method=method)
    size = model.config.data.image_size
    if user:
        scale = size / w
        rgb = cv2.resize(rgb, (size, size), interpolation=cv2.INTER_AREA) if w != size else rgb
        hand_model = model.pipeline.hand_model
        src = _meta_sample(src_meta, image_to_tensor(rgb[:, :, ::-1]), size, scale, opengl, hand_model)
        tgts = [_meta_sample(m, None, size, scale, opengl, hand_model) for m in tgt_metas]
    else:
        from hogan.data.synthetic import make_trajectory

        src, tgts = make_trajectory(synthetic_config_of(model.config), seed=seed, num_frames=frames)
    os.makedirs(os.path.join(out, "frames"), exist_ok=True)
    paths, anim = [], []
    for start in tqdm(range(0, len(tgts), batch_size), desc="pose transfer", unit="batch", disable=not progress):
        chunk = tgts[start:start + batch_size]
        batch = collate_pairs([{"src": src, "tgt": t} for t in chunk])
        res = model.generate(batch, method=method)
        for i, t in enumerate(chunk):
            cols = [src["image"], res["image"][i]] + ([] if user else [t["image"]])
            frame = hstack(cols)
            path = os.path.join(out, "frames", f"{start + i:04d}.png")
            write_png(path, frame)
            paths.append(path)
            anim.append(frame)
    gif = os.path.join(out, "pose_transfer.gif")
    write_gif(gif, anim, fps=fps)
    return {"frames": paths, "gif": gif}


def main(argv=None) -> int:
    from hogan.inference import DEFAULT_CHECKPOINT

    p = argparse.ArgumentParser(prog="python -m hogan.apps.pose_transfer", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default=DEFAULT_CHECKPOINT, help="model (default: %(default)s)")
    p.add_argument("--out", default="outputs/pose_transfer", help="output folder (default: %(default)s)")
    p.add_argument("--frames", type=int, default=24, help="trajectory length of the default demo")
    p.add_argument("--seed", type=int, default=0, help="identity / trajectory of the default demo")
    p.add_argument("--fps", type=float, default=8.0, help="frame rate of the GIF, > 0 (default: %(default)s)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--method", default="hogan", choices=["hogan", "classical", "coarse"],
                   help="the generator or a no-learning baseline (default: %(default)s)")
    p.add_argument("--source-image", default=None, help="your source image (a square crop)")
    p.add_argument("--source-meta", default=None, help="its annotation (HO3D-style pickle)")
    p.add_argument("--target-meta", nargs="+", default=None, help="target annotations, one per output frame")
    p.add_argument("--opengl", action="store_true", help="the meta files are in HO-3D's OpenGL camera frame")
    args = p.parse_args(argv)
    res = run(args.checkpoint, args.out, frames=args.frames, seed=args.seed, device=args.device, fps=args.fps,
              source_image=args.source_image, source_meta=args.source_meta, target_meta=args.target_meta,
              opengl=args.opengl, method=args.method)
    print(f"[hogan] wrote {len(res['frames'])} frames to {os.path.dirname(res['frames'][0])} and the animation {res['gif']}")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
