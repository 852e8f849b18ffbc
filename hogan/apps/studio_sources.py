"""Where HOGAN Studio's source samples come from: the synthetic set, or an uploaded image and its annotation.

Synthetic sources are the first frames of :func:`hogan.data.synthetic.make_trajectory` for a seed
(held in memory, nothing is written), of the distribution the shipped model was trained on.

An upload is an image (any size; PNG / JPEG, read completely and checked by
:func:`hogan.data.sample.read_image_file`) with one annotation file, in the OpenCV camera frame of
that image, metres:

* **HO-3D style** (``.pkl``): the dict :mod:`hogan.apps.pose_transfer` reads (``handPose`` (48),
  ``handBeta`` (10), ``handTrans`` (3), ``objRot`` (3 axis-angle or 3x3), ``objTrans`` (3),
  ``objName``, ``camMat`` (3x3)), through the allow-listed unpickler. An ``objTrans`` behind the
  camera (``z < 0``) is taken for HO-3D's OpenGL frame and converted.
* **DexYCB style** (``.npz``, read with ``allow_pickle=False``): ``pose_m`` (51: global
  axis-angle 3, finger pose 45, translation 3), ``pose_y`` (``(3, 4)`` ``[R | t]``, or ``(k, 3,
  4)`` with ``ycb_grasp_ind`` choosing the grasped object, default 0), ``betas`` (10), the
  intrinsics as ``K`` (3x3) or ``fx``, ``fy``, ``ppx``, ``ppy``, and the object as ``obj_name``
  or ``ycb_id`` (a YCB class id, 1..21). As in DexYCB's labels the 45 finger values are MANO PCA
  coefficients (``flat_hand_mean=False``) unless ``mano_pca`` is 0 (full axis-angle); PCA needs
  a checkpoint with the MANO hand.

A square image is used whole (resized to the model's size); any other is cropped to a square box
around the projected hand joints and object (1.5 times their extent) first. Every mistake is a
:class:`~hogan.utils.errors.DataError` (or ``MissingFileError`` / ``UnsafeFileError``) with one
sentence naming the file and the key, never a traceback.
"""
from __future__ import annotations

import os
from typing import Any, Dict, List, Tuple

import numpy as np
import torch

from hogan.utils.errors import DataError

__all__ = ["synthetic_source", "load_upload", "read_dexycb_annotation", "read_ho3d_annotation", "MAX_IMAGE_SIDE",
           "CROP_SCALE"]

#: Uploaded images larger than this (pixels, either side) are refused.
MAX_IMAGE_SIDE = 8192
#: Side of the crop box around the hand and object of a non-square upload, relative to their extent.
CROP_SCALE = 1.5


def synthetic_source(model, seed: int) -> Dict[str, Any]:
    """The synthetic source sample of ``seed`` for ``model`` (a :class:`~hogan.inference.HOGANInference`
    trained on the synthetic set; others raise ``ValueError``)."""
    from hogan.apps.common import synthetic_config_of
    from hogan.data.synthetic import make_trajectory

    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    src, _ = make_trajectory(synthetic_config_of(model.config), seed=seed, num_frames=2)
    return src


def read_ho3d_annotation(path: str) -> Tuple[Dict[str, Any], bool]:
    """``(meta, opengl)`` of an HO-3D-style pickle (checked by :func:`hogan.apps.pose_transfer._load_meta`);
    ``opengl`` is True when ``objTrans`` lies behind the camera, i.e. the file is in HO-3D's OpenGL frame."""
    from hogan.apps.pose_transfer import _load_meta
    from hogan.data.ho3d import meta_array
    from hogan.utils.safe_pickle import load_pickle

    raw = load_pickle(path, what="an HO-3D-style annotation")
    opengl = False
    if isinstance(raw, dict) and "objTrans" in raw:
        opengl = float(meta_array(raw, "objTrans", path)[2]) < 0
    return _load_meta(path, opengl), opengl


def read_dexycb_annotation(path: str, hand_model=None) -> Dict[str, Any]:
    """A DexYCB-style ``.npz`` (module docstring) as the HO-3D-style dict of :func:`read_ho3d_annotation`
    (``objRot`` a 3x3 matrix, OpenCV frame).

    Raises:
        MissingFileError: no such file.
        DataError: naming the file and key: not an npz, pickled contents, a missing / malformed
            key, a non-rotation ``pose_y``, an object behind the camera, an unknown ``ycb_id``, or
            a PCA pose with a hand model that has no PCA basis.
    """
    import zipfile

    from hogan.data.dexycb import YCB_CLASSES, pca_to_full_pose
    from hogan.data.ho3d import meta_array
    from hogan.utils.errors import MissingFileError

    if not os.path.isfile(path):
        raise MissingFileError(f"{path}: no such file (a DexYCB-style annotation)")
    try:
        with np.load(path, allow_pickle=False) as npz:
            data = {k: npz[k] for k in npz.files}
    except ValueError as e:
        raise DataError(f"{path}: holds pickled (object) arrays, which are not read; store plain numeric arrays and "
                        f"strings ({e})") from None
    except (OSError, zipfile.BadZipFile, EOFError) as e:
        raise DataError(f"{path}: not a readable .npz file ({e})") from None
    pose_m = meta_array(data, "pose_m", path, (51,))
    betas = meta_array(data, "betas", path, (10,))
    n_obj = max(1, int(np.asarray(data["pose_y"]).size) // 12) if "pose_y" in data else 1
    pose_y = meta_array(data, "pose_y", path, (n_obj, 3, 4))
    g = 0
    if "ycb_grasp_ind" in data:
        g = int(meta_array(data, "ycb_grasp_ind", path, (1,))[0])
        if not 0 <= g < pose_y.shape[0]:
            raise DataError(f"{path}: key 'ycb_grasp_ind' {g} is out of range for the {pose_y.shape[0]} objects of 'pose_y'")
    R, t = pose_y[g, :, :3], pose_y[g, :, 3]
    err = float(np.abs(R @ R.T - np.eye(3)).max())
    if err > 1e-3 or abs(float(np.linalg.det(R)) - 1.0) > 1e-3:
        raise DataError(f"{path}: key 'pose_y' (object {g}) is not a rotation and translation [R | t] "
                        f"(|R R^T - I| = {err:.3g})")
    if not t[2] > 0:
        raise DataError(f"{path}: key 'pose_y' puts the object at or behind the camera (z = {t[2]:.4g}); DexYCB-style "
                        "annotations are in the OpenCV camera frame")
    if "K" in data:
        K = meta_array(data, "K", path, (3, 3))
    elif all(k in data for k in ("fx", "fy", "ppx", "ppy")):
        fx, fy, px, py = (float(meta_array(data, k, path, (1,))[0]) for k in ("fx", "fy", "ppx", "ppy"))
        K = np.array([[fx, 0.0, px], [0.0, fy, py], [0.0, 0.0, 1.0]])
    else:
        raise DataError(f"{path}: missing the intrinsics: give 'K' (3x3) or 'fx', 'fy', 'ppx', 'ppy'; present keys: "
                        f"{sorted(data)}")
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise DataError(f"{path}: the intrinsics must have positive focal lengths, got {K.tolist()}")
    if "obj_name" in data:
        name = str(np.asarray(data["obj_name"]).reshape(-1)[0]) if np.asarray(data["obj_name"]).size else ""
        if not name.strip():
            raise DataError(f"{path}: key 'obj_name' must be a non-empty string")
    elif "ycb_id" in data:
        cid = int(meta_array(data, "ycb_id", path, (1,))[0])
        if cid not in YCB_CLASSES:
            raise DataError(f"{path}: key 'ycb_id' {cid} is not a YCB class id (1..21)")
        name = YCB_CLASSES[cid]
    else:
        raise DataError(f"{path}: missing the object: give 'obj_name' or 'ycb_id'; present keys: {sorted(data)}")
    pca = True
    if "mano_pca" in data:
        pca = bool(meta_array(data, "mano_pca", path, (1,))[0])
    pose = pose_m[:48]
    if pca:
        comps = getattr(hand_model, "hands_components", None)
        mean = getattr(hand_model, "hands_mean", None)
        if comps is None or mean is None:
            raise DataError(f"{path}: 'pose_m' holds MANO PCA coefficients (DexYCB's labels), but this checkpoint's hand "
                            "model has no PCA basis (it is not MANO); store the full axis-angle finger pose and set "
                            "mano_pca=0")
        pose = pca_to_full_pose(pose, mean.double().cpu().numpy(), comps.double().cpu().numpy())
    return {"handPose": pose, "handBeta": betas, "handTrans": pose_m[48:51], "objRot": R, "objTrans": t,
            "objName": name, "camMat": K}


def _points_px(meta: Dict[str, Any], sample: Dict[str, Any], pipeline) -> np.ndarray:
    """Rasterizer-convention pixel positions ``(N, 2)`` of the hand joints and the object's vertices."""
    from hogan.render.camera import project

    with torch.no_grad():
        pose = sample["hand_pose"][None]
        out = pipeline.hand_model(global_orient=pose[:, :3], hand_pose=pose[:, 3:], betas=sample["hand_betas"][None],
                                  transl=sample["hand_trans"][None])
        pts = [out.joints[0].cpu()]
        mesh = pipeline.objects.get(meta["objName"])
        if mesh is not None:
            pts.append((mesh.verts.cpu() @ sample["obj_rot"].T + sample["obj_trans"]))
        else:
            pts.append(sample["obj_trans"][None])
        pts = torch.cat(pts)
        pts = pts[pts[:, 2] > 1e-6]
        return project(pts[None], sample["K"])[0, :, :2].numpy()


def load_upload(model, image_path: str, annotation_path: str) -> Tuple[Dict[str, Any], List[str]]:
    """The source sample of an uploaded image and annotation (module docstring) and notes for the user.

    Raises:
        MissingFileError / DataError / UnsafeFileError: a missing, unreadable or malformed file,
            an unknown extension, an object the model does not know (listing the known ones), or
            hand and object both outside the image.
    """
    import cv2

    from hogan.apps.pose_transfer import _meta_sample
    from hogan.data.sample import crop_and_resize, image_to_tensor, read_image_file
    from hogan.render.camera import crop_intrinsics, square_box

    notes: List[str] = []
    if not image_path:
        raise DataError("no image uploaded: give the source image and its annotation")
    if not annotation_path:
        raise DataError("no annotation uploaded: give an HO-3D-style .pkl or a DexYCB-style .npz with the image")
    rgb = read_image_file(image_path, "source image")
    h, w = rgb.shape[:2]
    if max(h, w) > MAX_IMAGE_SIDE:
        raise DataError(f"{os.path.basename(image_path)}: the image is {w}x{h}; at most {MAX_IMAGE_SIDE} pixels a side")
    ext = os.path.splitext(annotation_path)[1].lower()
    pipeline = model.pipeline
    opengl = False
    if ext == ".pkl":
        meta, opengl = read_ho3d_annotation(annotation_path)
        if opengl:
            notes.append("the annotation is in HO-3D's OpenGL camera frame (objTrans z < 0): converted to OpenCV")
    elif ext == ".npz":
        meta = read_dexycb_annotation(annotation_path, pipeline.hand_model)
    else:
        raise DataError(f"{os.path.basename(annotation_path)}: unknown annotation type {ext or '(no extension)'!r}; "
                        "give an HO-3D-style .pkl or a DexYCB-style .npz")
    pipeline.object_indices([meta["objName"]])  # an unknown object: the sentence listing the known ones
    size = int(model.config.data.image_size)
    full = _meta_sample(meta, None, size, 1.0, opengl, pipeline.hand_model)  # K of the full image
    if h == w:
        box = (0.0, 0.0, float(w), float(h))
    else:
        try:
            box = square_box(_points_px(meta, full, pipeline), scale=CROP_SCALE)
        except ValueError:
            raise DataError(f"{os.path.basename(annotation_path)}: neither the hand nor the object is in front of the "
                            "camera; check the annotation's frame") from None
        notes.append(f"cropped the {w}x{h} image to the square box x0={box[0]:.0f}, y0={box[1]:.0f}, side "
                     f"{box[2]:.0f} around the hand and object")
    side = max(1, int(round(box[2])))
    crop = rgb if (h == w and box[0] == 0) else crop_and_resize(rgb, box, side)
    crop = cv2.resize(crop, (size, size), interpolation=cv2.INTER_AREA if side > size else cv2.INTER_LINEAR) \
        if crop.shape[0] != size else crop
    sample = dict(full)
    sample["image"] = image_to_tensor(np.ascontiguousarray(crop[:, :, ::-1]))
    sample["K"] = torch.as_tensor(crop_intrinsics(full["K"].double().numpy(), box, size), dtype=torch.float32)
    sample["seq"], sample["frame"] = "upload", os.path.basename(image_path)
    return sample, notes
