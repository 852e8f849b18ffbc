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
"""
from __future__ import annotations

import argparse
import os
import sys
from typing import List, Optional

import cv2
import numpy as np
import torch
from tqdm import tqdm

from hogan.apps.common import hstack, load_inference, synthetic_config_of, write_gif, write_png


def _meta_sample(meta: dict, image: Optional[torch.Tensor], size: int, scale: float, opengl: bool, hand_model) -> dict:
    from hogan.data.ho3d import opengl_to_opencv_mano, rotvec_to_matrix

    missing = [k for k in ("handPose", "handBeta", "handTrans", "objRot", "objTrans", "objName", "camMat") if k not in meta]
    if missing:
        raise KeyError(f"meta file lacks {missing}; see `python -m hogan.apps.pose_transfer --help`")
    pose = np.asarray(meta["handPose"], np.float64).reshape(48)
    trans = np.asarray(meta["handTrans"], np.float64).reshape(3)
    betas = np.asarray(meta["handBeta"], np.float64).reshape(10)
    rot = np.asarray(meta["objRot"], np.float64)
    rot = rotvec_to_matrix(rot) if rot.size == 3 else rot.reshape(3, 3)
    t_obj = np.asarray(meta["objTrans"], np.float64).reshape(3)
    if opengl:
        with torch.no_grad():
            j0 = hand_model(global_orient=torch.zeros(1, 3), hand_pose=torch.zeros(1, 45),
                            betas=torch.as_tensor(betas, dtype=torch.float32)[None], transl=torch.zeros(1, 3)).joints[0, 0]
        pose, trans = opengl_to_opencv_mano(pose, trans, j0.double().numpy())
        d = np.diag([1.0, -1.0, -1.0])
        rot, t_obj = d @ rot, d @ t_obj
    K = np.asarray(meta["camMat"], np.float64).reshape(3, 3).copy()
    K[:2] *= scale  # the image was resized by `scale` (same for x and y)
    K[:2, 2] += 0.5 * scale - 0.5
    f32 = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float32)  # noqa: E731
    return {"image": image if image is not None else torch.zeros(3, size, size), "K": f32(K), "hand_pose": f32(pose),
            "hand_betas": f32(betas), "hand_trans": f32(trans), "obj_rot": f32(rot), "obj_trans": f32(t_obj),
            "obj_name": str(meta["objName"]), "seq": "user", "frame": "0", "hand_side": "right"}


def _load_meta(path: str) -> dict:
    from hogan.data.ho3d import load_ho3d_meta

    if not os.path.isfile(path):
        raise FileNotFoundError(f"meta file {path} not found")
    return load_ho3d_meta(path)


def run(checkpoint: str, out: str, frames: int = 24, seed: int = 0, device: str = "cpu", fps: float = 8.0,
        source_image: Optional[str] = None, source_meta: Optional[str] = None, target_meta: Optional[List[str]] = None,
        opengl: bool = False, batch_size: int = 8, progress: bool = True, method: str = "hogan") -> dict:
    """Run the demo; returns ``{"frames": [paths], "gif": path}``. ``method`` is one of
    :data:`hogan.inference.METHODS` (``classical`` / ``coarse`` show the no-learning baselines)."""
    from hogan.data import collate_pairs

    model = load_inference(checkpoint, device=device, method=method)
    size = model.config.data.image_size
    user = source_image is not None or source_meta is not None or target_meta
    if user:
        if not (source_image and source_meta and target_meta):
            raise ValueError("give --source-image, --source-meta and at least one --target-meta together")
        bgr = cv2.imread(source_image, cv2.IMREAD_COLOR)
        if bgr is None:
            raise FileNotFoundError(f"cannot read the source image {source_image}")
        h, w = bgr.shape[:2]
        if h != w:
            raise ValueError(f"the source image must be a square crop around the hand and object, got {w}x{h}")
        scale = size / w
        bgr = cv2.resize(bgr, (size, size), interpolation=cv2.INTER_AREA) if w != size else bgr
        from hogan.data.sample import image_to_tensor

        src = _meta_sample(_load_meta(source_meta), image_to_tensor(bgr), size, scale, opengl, model.pipeline.hand_model)
        tgts = [_meta_sample(_load_meta(p), None, size, scale, opengl, model.pipeline.hand_model) for p in target_meta]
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
    p.add_argument("--fps", type=float, default=8.0)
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
    sys.exit(main())
