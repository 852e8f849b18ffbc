"""Hand keypoint metric: does the generated hand keep the target pose? (HOGAN paper, Table 2)

A pretrained 2D hand landmark network (MediaPipe's ``hand_landmark_full.tflite``, version 0.10.21,
Apache-2.0, shipped unmodified under ``assets/hand_landmark/``) is run on the generated image and on
the ground-truth target image, both cropped with the *same* crop placed from the target pose; the
21 detected landmarks are compared with the target pose's 21 keypoints. The ground-truth image
gives the floor of what the detector can do on our images, so the numbers are meant as a
**paired** comparison ``generated - ground truth`` (per pair, with bootstrap confidence intervals),
not as absolute figures.

Conventions
-----------
- **Keypoints** are ``(B, 21, 2)`` float tensors in continuous image pixels (``docs/conventions.md``
  §3a: x right, y down, the image spans ``[0, W] x [0, H]``, the centre of pixel ``(i, j)`` is at
  ``(j + 0.5, i + 0.5)``), which is what :func:`hogan.render.camera.project` returns. The joint
  order is SNAP (:data:`hogan.hand.joints.SNAP21_NAMES`: wrist, then thumb, index, middle, ring,
  pinky from base to tip), which is also MediaPipe's landmark order.
- **Crop coordinates** follow the same convention in the ``S x S`` crop (``S = 224``): the crop
  spans ``[0, S]^2``, the centre of crop pixel ``(i, j)`` is ``(j + 0.5, i + 0.5)``. The
  landmark model's ``x, y`` outputs are read in these coordinates (MediaPipe normalises them by
  dividing by ``S``, with 0 at the left / top edge). Crops are sampled with ``grid_sample``,
  bilinear, ``align_corners=False`` (:func:`hogan.render.warp.sample_at`).
- **Crop rule** (:func:`tracking_crop`, MediaPipe's rule for the crop it tracks a hand in from
  the previous frame's landmarks; the constants are MediaPipe's):

  1. rotation: with ``p0`` the wrist and ``p1 = ((index_mcp + ring_mcp) / 2 + middle_mcp) / 2``
     (close to the middle MCP), the crop is turned so that ``p0 -> p1`` points up in the crop.
     The angle ``theta = atan2(v_x, -v_y)`` (``v = p1 - p0``, image axes, y down) is 0 for an
     upright hand and ``+pi/2`` for fingers pointing to the image's +x; the crop's right axis is
     ``(cos theta, sin theta)`` and its down axis ``(-sin theta, cos theta)`` in the image.
  2. box: the bounding box of the 12 ROI joints (:data:`ROI_JOINTS`: wrist, the thumb's CMC / MCP
     / IP and the MCP and PIP of the four fingers; no fingertips or DIPs) in the rotated axes.
  3. shift: the box centre moves by ``shift_y * box_height`` along the down axis (``-0.1``: a bit
     towards the fingers) and ``shift_x * box_width`` along the right axis (0).
  4. size: a square of side ``scale * max(box_width, box_height)`` (``scale = 2``), at least
     ``min_side`` pixels.

  Outside the image the crop repeats the border pixels (``padding_mode="border"``).
- **Scores**: the error of a joint is the Euclidean distance in image pixels between the detected
  landmark (mapped back from the crop) and the target keypoint. PCK@``t`` counts a joint as
  correct when the error is at most ``t * box_size``, where **box size** is the longer side of
  the axis-aligned bounding box of the 21 target keypoints in image pixels. Keypoints are scored
  on every image, whether the detector's presence score says there is a hand or not; presence
  (score >= 0.5, MediaPipe's tracking threshold) is reported separately. The "no thumb" variant
  leaves out the four thumb joints (SNAP 1-4): the detector's thumb joints sit at a systematic
  offset from our hand model's (a different joint definition), an error shared by every image.
"""
from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np
import torch

from hogan.hand.joints import native_to_snap
from hogan.render.camera import project
from hogan.render.warp import sample_at
from hogan.utils.checks import check_tensor

__all__ = [
    "DEFAULT_MODEL_PATH", "MODEL_SHA256", "CROP_SIZE", "ROI_JOINTS", "THUMB_JOINTS", "NO_THUMB_JOINTS",
    "CROP_SCALE", "CROP_SHIFT_X", "CROP_SHIFT_Y", "PRESENCE_THRESHOLD",
    "TrackingCrop", "tracking_crop", "warp_to_crop", "box_size",
    "LandmarkOutput", "HandLandmarker",
    "pose_keypoints_px", "joints_to_keypoints_px", "has_hand_pose",
    "bootstrap_ci", "KeypointMetric", "summary_lines",
]

#: The landmark model shipped with the repository (MediaPipe 0.10.21, unmodified).
DEFAULT_MODEL_PATH = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                                  "assets", "hand_landmark", "hand_landmark_full.tflite")
#: SHA-256 of ``mediapipe/modules/hand_landmark/hand_landmark_full.tflite`` in the mediapipe 0.10.21 wheel.
MODEL_SHA256 = "11c272b891e1a99ab034208e23937a8008388cf11ed2a9d776ed3d01d0ba00e3"
#: Side of the model's square input crop, pixels.
CROP_SIZE = 224
#: SNAP indices of the joints the crop box is fitted to: wrist, thumb CMC / MCP / IP, and MCP + PIP of
#: index, middle, ring and pinky (MediaPipe's tracking ROI leaves out the DIPs and fingertips).
ROI_JOINTS: Tuple[int, ...] = (0, 1, 2, 3, 5, 6, 9, 10, 13, 14, 17, 18)
#: SNAP indices of the thumb (MCP... tip in SNAP naming; CMC, MCP, IP, tip anatomically).
THUMB_JOINTS: Tuple[int, ...] = (1, 2, 3, 4)
#: The 17 joints of the "no thumb" scores.
NO_THUMB_JOINTS: Tuple[int, ...] = tuple(k for k in range(21) if k not in THUMB_JOINTS)
#: Square side = ``CROP_SCALE * max(width, height)`` of the rotated ROI box (MediaPipe: 2.0).
CROP_SCALE = 2.0
#: Shift of the box centre in units of the box width (right axis) / height (down axis); MediaPipe: 0 / -0.1.
CROP_SHIFT_X = 0.0
CROP_SHIFT_Y = -0.1
#: Presence score at or above which the detector is taken to see a hand (MediaPipe's tracking default).
PRESENCE_THRESHOLD = 0.5

_WRIST, _INDEX_MCP, _MIDDLE_MCP, _RING_MCP = 0, 5, 9, 13


def _check_keypoints(keypoints_px: torch.Tensor, name: str = "keypoints_px") -> int:
    check_tensor(keypoints_px, name, ("B", 21, 2), "float")
    return int(keypoints_px.shape[0])


# ------------------------------------------------------------------------------------------ crops
@dataclass(frozen=True)
class TrackingCrop:
    """A batch of rotated square crops, in the conventions of the module docstring.

    Attributes:
        centre: ``(B, 2)`` float, crop centre in continuous image pixels.
        angle: ``(B,)`` float, radians; the crop's right axis is ``(cos, sin)`` in the image (y down),
            so a positive angle turns the crop clockwise on screen.
        side: ``(B,)`` float, crop side in image pixels.
        size: the crop's side ``S`` in crop pixels (the model input, 224).

    The map from crop coordinates ``q`` (``[0, S]^2``) to image coordinates is
    ``p = centre + (q_x / S - 1/2) side right + (q_y / S - 1/2) side down``.
    """

    centre: torch.Tensor
    angle: torch.Tensor
    side: torch.Tensor
    size: int = CROP_SIZE

    def axes(self) -> Tuple[torch.Tensor, torch.Tensor]:
        """``(right, down)``: the crop's unit x and y axes in the image, each ``(B, 2)``."""
        c, s = torch.cos(self.angle), torch.sin(self.angle)
        return torch.stack([c, s], -1), torch.stack([-s, c], -1)

    def affine(self) -> torch.Tensor:
        """``(B, 2, 3)``: ``p = A[:, :, :2] @ q + A[:, :, 2]`` maps crop to image coordinates."""
        right, down = self.axes()
        k = (self.side / self.size)[:, None]
        lin = torch.stack([right * k, down * k], -1)  # columns: image direction of crop x, crop y
        offset = self.centre - 0.5 * self.side[:, None] * (right + down)
        return torch.cat([lin, offset[..., None]], -1)

    def crop_to_image(self, points: torch.Tensor) -> torch.Tensor:
        """Crop coordinates ``(B, N, 2)`` -> image coordinates ``(B, N, 2)`` (same dtype as ``points``)."""
        check_tensor(points, "points", (self.centre.shape[0], None, 2), "float")
        a = self.affine().to(points.dtype)
        return points @ a[:, :, :2].transpose(1, 2) + a[:, None, :, 2]

    def image_to_crop(self, points: torch.Tensor) -> torch.Tensor:
        """Image coordinates ``(B, N, 2)`` -> crop coordinates ``(B, N, 2)``; inverts :meth:`crop_to_image`."""
        check_tensor(points, "points", (self.centre.shape[0], None, 2), "float")
        right, down = (a.to(points.dtype) for a in self.axes())
        rel = points - self.centre.to(points.dtype)[:, None]
        k = (self.size / self.side.to(points.dtype))[:, None]
        qx = (rel * right[:, None]).sum(-1) * k + self.size / 2
        qy = (rel * down[:, None]).sum(-1) * k + self.size / 2
        return torch.stack([qx, qy], -1)

    def pixel_positions(self) -> torch.Tensor:
        """``(B, S, S, 2)``: image coordinates of the crop's pixel centres (for :func:`sample_at`)."""
        n = self.centre.shape[0]
        t = torch.arange(self.size, device=self.centre.device, dtype=self.centre.dtype) + 0.5
        qy, qx = torch.meshgrid(t, t, indexing="ij")
        q = torch.stack([qx, qy], -1).reshape(1, -1, 2).expand(n, -1, -1)
        return self.crop_to_image(q).reshape(n, self.size, self.size, 2)


def tracking_crop(keypoints_px: torch.Tensor, scale: float = CROP_SCALE, shift_x: float = CROP_SHIFT_X,
                  shift_y: float = CROP_SHIFT_Y, roi_joints: Optional[Sequence[int]] = ROI_JOINTS,
                  size: int = CROP_SIZE, min_side: float = 8.0) -> TrackingCrop:
    """The landmark model's crop around a known pose (MediaPipe's tracking-crop rule; module docstring).

    Args:
        keypoints_px: ``(B, 21, 2)`` float, SNAP order, continuous image pixels (§3a), finite.
        scale: square side = ``scale * max(width, height)`` of the rotated box.
        shift_x, shift_y: centre shift in units of the box width / height along the crop's right /
            down axes (negative ``shift_y``: towards the fingers).
        roi_joints: SNAP indices the box is fitted to (default :data:`ROI_JOINTS`); ``None``: all 21.
        size: crop side in crop pixels.
        min_side: lower bound on the side in image pixels (guards a degenerate pose).

    Returns:
        :class:`TrackingCrop` with tensors on ``keypoints_px``'s device and dtype. A wrist that
        coincides with the MCP centre gives angle 0.
    """
    _check_keypoints(keypoints_px)
    kp = keypoints_px
    p0 = kp[:, _WRIST]
    p1 = ((kp[:, _INDEX_MCP] + kp[:, _RING_MCP]) / 2 + kp[:, _MIDDLE_MCP]) / 2
    v = p1 - p0
    angle = torch.atan2(v[:, 0], -v[:, 1])
    angle = torch.where((v == 0).all(-1), torch.zeros_like(angle), angle)  # atan2(0, -0) would be pi
    c, s = torch.cos(angle), torch.sin(angle)
    right, down = torch.stack([c, s], -1), torch.stack([-s, c], -1)
    pts = kp if roi_joints is None else kp[:, list(roi_joints)]
    a = (pts * right[:, None]).sum(-1)  # (B, N) coordinate along the crop's right axis
    b = (pts * down[:, None]).sum(-1)
    a_lo, a_hi = a.min(1).values, a.max(1).values
    b_lo, b_hi = b.min(1).values, b.max(1).values
    width, height = a_hi - a_lo, b_hi - b_lo
    along_right = (a_lo + a_hi) / 2 + shift_x * width
    along_down = (b_lo + b_hi) / 2 + shift_y * height
    centre = along_right[:, None] * right + along_down[:, None] * down
    side = (scale * torch.maximum(width, height)).clamp_min(min_side)
    return TrackingCrop(centre=centre, angle=angle, side=side, size=int(size))


def warp_to_crop(images: torch.Tensor, crop: TrackingCrop, padding_mode: str = "border") -> torch.Tensor:
    """Resample images into their crops.

    Args:
        images: ``(B, C, H, W)`` float (any range; the landmark model wants RGB in ``[0, 1]``).
        crop: :class:`TrackingCrop` of the same ``B`` (its coordinates in these images' pixels).
        padding_mode: ``grid_sample`` padding outside the image (``"border"`` repeats the edge).

    Returns:
        ``(B, C, S, S)``, same dtype: crop pixel ``(i, j)`` holds the image bilinearly sampled
        (``align_corners=False``) at ``crop.crop_to_image((j + 0.5, i + 0.5))``.
    """
    check_tensor(images, "images", (crop.centre.shape[0], None, None, None), "float")
    pos = crop.pixel_positions().to(device=images.device, dtype=images.dtype)
    return sample_at(images, pos, padding_mode=padding_mode)


def box_size(keypoints_px: torch.Tensor) -> torch.Tensor:
    """``(B,)``: the longer side of the axis-aligned bounding box of ``(B, N, 2)`` keypoints (pixels)."""
    check_tensor(keypoints_px, "keypoints_px", ("B", None, 2), "float")
    ext = keypoints_px.max(1).values - keypoints_px.min(1).values
    return ext.max(-1).values


# ------------------------------------------------------------------------------------ the model
@dataclass(frozen=True)
class LandmarkOutput:
    """The landmark model's outputs for a batch of crops (float32, CPU).

    Attributes:
        landmarks: ``(B, 21, 3)``: ``x, y`` in crop coordinates (``[0, S]``, module docstring), SNAP /
            MediaPipe order, and a relative depth ``z`` in the same crop-pixel scale (wrist-relative,
            smaller is nearer the camera).
        presence: ``(B,)`` in ``[0, 1]``: the hand presence score (about 0.002 on a grey crop, 0.01 on
            noise, above 0.9 on most of our synthetic hands).
        handedness: ``(B,)`` in ``[0, 1]``: the handedness score (it changes sides when the crop is
            mirrored, e.g. 0.99 -> 0.01; unused by the metric).
        world: ``(B, 21, 3)``: metric 3D landmarks (metres, about the hand's centre; unused).
    """

    landmarks: torch.Tensor
    presence: torch.Tensor
    handedness: torch.Tensor
    world: torch.Tensor


# The model's output tensors by name -> (field, width), as found by running it on synthetic hands
# (see LandmarkOutput): the presence score is the one that collapses on grey / noise crops, the
# handedness score the one that flips under mirroring.
_OUTPUTS = {"Identity": ("landmarks", 63), "Identity_1": ("presence", 1), "Identity_2": ("handedness", 1),
            "Identity_3": ("world", 63)}


def _sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


class HandLandmarker:
    """MediaPipe's 21-point hand landmark network, run with ``ai-edge-litert`` on batches of crops.

    Args:
        model_path: the ``.tflite`` file (default :data:`DEFAULT_MODEL_PATH`, shipped in ``assets/``).
        num_threads: interpreter CPU threads (``None``: the runtime's default).
        max_batch: crops per interpreter call (the input is resized to the batch).
        check_hash: refuse a file whose SHA-256 is not :data:`MODEL_SHA256` (the output layout is
            only known for that file).

    Raises:
        FileNotFoundError: the model file is missing (the message says where to get it).
        ImportError: ``ai-edge-litert`` is not installed.
        ValueError: the file is not the expected model.
    """

    def __init__(self, model_path: Optional[str] = None, num_threads: Optional[int] = None, max_batch: int = 32,
                 check_hash: bool = True) -> None:
        path = os.path.abspath(model_path or DEFAULT_MODEL_PATH)
        if not os.path.isfile(path):
            raise FileNotFoundError(
                f"hand landmark model not found: {path}. It ships with the repository as "
                f"assets/hand_landmark/hand_landmark_full.tflite (restore it from git), or extract "
                f"mediapipe/modules/hand_landmark/hand_landmark_full.tflite from the mediapipe==0.10.21 wheel "
                f"(sha256 {MODEL_SHA256}) and pass its path as model_path")
        if check_hash:
            digest = _sha256(path)
            if digest != MODEL_SHA256:
                raise ValueError(f"{path} has sha256 {digest}, expected {MODEL_SHA256} (hand_landmark_full.tflite "
                                 f"of mediapipe 0.10.21); pass check_hash=False to use another file at your own risk")
        try:
            from ai_edge_litert.interpreter import Interpreter
        except ImportError as e:
            raise ImportError(
                "the hand keypoint metric needs the LiteRT runtime to run "
                f"{os.path.basename(path)}: pip install ai-edge-litert (listed in setup.py's install_requires)"
            ) from e
        if max_batch < 1:
            raise ValueError(f"max_batch must be at least 1, got {max_batch}")
        self.model_path = path
        self.max_batch = int(max_batch)
        self._interp = Interpreter(model_path=path, num_threads=num_threads)
        inp = self._interp.get_input_details()
        if len(inp) != 1 or list(inp[0]["shape"][1:]) != [CROP_SIZE, CROP_SIZE, 3] or inp[0]["dtype"] != np.float32:
            raise ValueError(f"{path}: expected one float32 input (1, {CROP_SIZE}, {CROP_SIZE}, 3), got "
                             f"{[(d['shape'].tolist(), d['dtype']) for d in inp]}")
        self._input = int(inp[0]["index"])
        found = {d["name"]: d for d in self._interp.get_output_details()}
        missing = [n for n in _OUTPUTS if n not in found or int(np.prod(found[n]["shape"][1:])) != _OUTPUTS[n][1]]
        if missing:
            raise ValueError(f"{path}: unexpected outputs {sorted((n, d['shape'].tolist()) for n, d in found.items())}")
        self._outputs = {field: int(found[n]["index"]) for n, (field, _) in _OUTPUTS.items()}
        self._batch = 0

    @property
    def input_size(self) -> int:
        """The crop side ``S`` the model takes (224)."""
        return CROP_SIZE

    def _run(self, x: np.ndarray) -> Dict[str, np.ndarray]:
        if x.shape[0] != self._batch:
            self._interp.resize_tensor_input(self._input, list(x.shape))
            self._interp.allocate_tensors()
            self._batch = x.shape[0]
        self._interp.set_tensor(self._input, x)
        self._interp.invoke()
        return {f: self._interp.get_tensor(i).copy() for f, i in self._outputs.items()}

    @torch.no_grad()
    def __call__(self, crops: torch.Tensor) -> LandmarkOutput:
        """Run the model.

        Args:
            crops: ``(B, 3, S, S)`` float RGB in ``[0, 1]`` (any device), e.g. from :func:`warp_to_crop`.

        Returns:
            :class:`LandmarkOutput` (CPU float32 tensors).
        """
        check_tensor(crops, "crops", ("B", 3, CROP_SIZE, CROP_SIZE), "float")
        x = crops.detach().float().cpu().permute(0, 2, 3, 1).contiguous().numpy()
        parts: Dict[str, List[np.ndarray]] = {f: [] for f, _ in _OUTPUTS.values()}
        for start in range(0, x.shape[0], self.max_batch):
            out = self._run(np.ascontiguousarray(x[start:start + self.max_batch]))
            for f in parts:
                parts[f].append(out[f].reshape(out[f].shape[0], -1))
        cat = {f: torch.from_numpy(np.concatenate(v, 0)).float() for f, v in parts.items()}
        n = x.shape[0]
        return LandmarkOutput(landmarks=cat["landmarks"].reshape(n, 21, 3), presence=cat["presence"].reshape(n),
                              handedness=cat["handedness"].reshape(n), world=cat["world"].reshape(n, 21, 3))

    def detect(self, images01: torch.Tensor, crop: TrackingCrop,
               padding_mode: str = "border") -> Tuple[torch.Tensor, LandmarkOutput]:
        """Landmarks of ``(B, 3, H, W)`` images in ``[0, 1]`` seen through ``crop``.

        Returns:
            ``(landmarks_px, output)``: ``(B, 21, 2)`` float32 CPU, the landmarks in continuous image
            pixels (§3a, SNAP order), and the raw :class:`LandmarkOutput` (crop coordinates).
        """
        out = self(warp_to_crop(images01, crop, padding_mode=padding_mode))
        cpu = TrackingCrop(centre=crop.centre.detach().float().cpu(), angle=crop.angle.detach().float().cpu(),
                           side=crop.side.detach().float().cpu(), size=crop.size)
        return cpu.crop_to_image(out.landmarks[..., :2]), out


# ------------------------------------------------------------------------------ target keypoints
def joints_to_keypoints_px(joints_native: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Project 21 native-order joints to SNAP-order keypoints in continuous image pixels.

    Args:
        joints_native: ``(B, 21, 3)`` float, metres, OpenCV camera frame, MANO-native order
            (:attr:`hogan.hand.output.HandOutput.joints`, a sample's ``hand_joints``).
        K: ``(B, 3, 3)`` or ``(3, 3)`` OpenCV intrinsics of the image (pixel centres at integers).

    Returns:
        ``(B, 21, 2)`` float, SNAP order, §3a pixels (:func:`hogan.render.camera.project`, i.e. the
        OpenCV projection plus 0.5).
    """
    check_tensor(joints_native, "joints_native", ("B", 21, 3), "float")
    return project(native_to_snap(joints_native), K.to(joints_native.device))[..., :2]


@torch.no_grad()
def pose_keypoints_px(hand_model, side: Mapping[str, Any], K: Optional[torch.Tensor] = None) -> torch.Tensor:
    """The 21 keypoints of a batch's posed hand in image pixels (SNAP order), from the hand model.

    Args:
        hand_model: a module with the MANO layer's ``forward(global_orient, hand_pose, betas, transl)
            -> HandOutput`` (the MANO layer or the procedural hand; ``joints`` holds the 16 joints and
            the 5 fingertips, native order), e.g. ``GeometryPipeline.hand_model``.
        side: one side of a collated pair batch (``batch["tgt"]``): ``hand_pose (B, 48)`` (global
            orientation first), ``hand_betas (B, 10)``, ``hand_trans (B, 3)``, and ``K`` if ``K`` is None.
        K: ``(B, 3, 3)`` / ``(3, 3)`` intrinsics (default ``side["K"]``).

    Returns:
        ``(B, 21, 2)`` float32 on the hand model's device, as :func:`joints_to_keypoints_px`.
    """
    ref = next(iter(hand_model.buffers()))
    dev, dt = ref.device, ref.dtype
    pose = side["hand_pose"].to(dev, dt)
    out = hand_model(global_orient=pose[:, :3], hand_pose=pose[:, 3:], betas=side["hand_betas"].to(dev, dt),
                     transl=side["hand_trans"].to(dev, dt))
    K = side["K"] if K is None else K
    return joints_to_keypoints_px(out.joints, K.to(dev, dt)).float()


def has_hand_pose(side: Mapping[str, Any]) -> torch.Tensor:
    """``(B,)`` bool: which samples of a collated batch side have a hand pose (``has_hand_pose``, default True)."""
    n = int(side["hand_pose"].shape[0])
    flag = side.get("has_hand_pose")
    if flag is None:
        return torch.ones(n, dtype=torch.bool)
    return torch.as_tensor(flag, dtype=torch.bool).reshape(n).cpu()


# ------------------------------------------------------------------------------------ statistics
def bootstrap_ci(values, resamples: int = 1000, seed: int = 0, confidence: float = 0.95) -> Dict[str, Optional[float]]:
    """Mean of ``values`` with a percentile bootstrap confidence interval.

    Args:
        values: ``(N,)`` per-pair values (numpy array, tensor or sequence); non-finite values are an error.
        resamples: bootstrap resamples (with replacement, ``N`` each).
        seed: seed of the resampling (the result depends only on it and on ``values``).
        confidence: coverage of the interval (0.95: the 2.5 and 97.5 percentiles of the resampled means).

    Returns:
        ``{"mean", "ci_low", "ci_high"}`` as floats; all ``None`` when ``N == 0``.
    """
    v = np.asarray(values.detach().cpu() if isinstance(values, torch.Tensor) else values, dtype=np.float64).reshape(-1)
    if v.size == 0:
        return {"mean": None, "ci_low": None, "ci_high": None}
    if not np.isfinite(v).all():
        raise ValueError("bootstrap_ci needs finite values")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    idx = np.random.default_rng(seed).integers(0, v.size, size=(int(resamples), v.size))
    means = v[idx].mean(1)
    alpha = (1 - confidence) / 2
    lo, hi = np.quantile(means, [alpha, 1 - alpha])
    return {"mean": float(v.mean()), "ci_low": float(lo), "ci_high": float(hi)}


class KeypointMetric:
    """Mean keypoint error and PCK of generated vs ground-truth images against the target pose.

    Per pair it crops both images with the crop of the target keypoints (:func:`tracking_crop`), runs
    the landmark model on both and measures, against the target keypoints: the mean joint error
    (pixels), PCK (share of joints within ``pck_threshold * box_size``) and the presence score.

    Args:
        landmarker: a :class:`HandLandmarker` (default: built from ``model_path``).
        model_path: the ``.tflite`` file when ``landmarker`` is None.
        pck_threshold: PCK threshold as a fraction of the box size (0.1).
        resamples, seed, confidence: the bootstrap (:func:`bootstrap_ci`).
        crop_scale, crop_shift_y: :func:`tracking_crop`'s ``scale`` and ``shift_y``.
        padding_mode: :func:`warp_to_crop`'s padding.

    Usage: ``update`` per batch, then ``compute``; ``reset`` starts over.
    """

    def __init__(self, landmarker: Optional[HandLandmarker] = None, model_path: Optional[str] = None,
                 pck_threshold: float = 0.1, resamples: int = 1000, seed: int = 0, confidence: float = 0.95,
                 crop_scale: float = CROP_SCALE, crop_shift_y: float = CROP_SHIFT_Y,
                 padding_mode: str = "border") -> None:
        if not pck_threshold > 0:
            raise ValueError(f"pck_threshold must be > 0, got {pck_threshold}")
        self.landmarker = landmarker if landmarker is not None else HandLandmarker(model_path)
        self.pck_threshold = float(pck_threshold)
        self.resamples, self.seed, self.confidence = int(resamples), int(seed), float(confidence)
        self.crop_scale, self.crop_shift_y = float(crop_scale), float(crop_shift_y)
        self.padding_mode = padding_mode
        self.reset()

    def reset(self) -> None:
        """Forget every pair seen so far."""
        self._err: Dict[str, List[torch.Tensor]] = {"generated": [], "ground_truth": []}
        self._presence: Dict[str, List[torch.Tensor]] = {"generated": [], "ground_truth": []}
        self._box: List[torch.Tensor] = []
        self.num_skipped = 0

    @torch.no_grad()
    def update(self, generated01: torch.Tensor, target01: torch.Tensor, keypoints_px: torch.Tensor,
               valid: Optional[torch.Tensor] = None) -> None:
        """Score a batch of pairs.

        Args:
            generated01: ``(B, 3, H, W)`` float RGB in ``[0, 1]``, the generated target images.
            target01: ``(B, 3, H, W)`` float RGB in ``[0, 1]``, the ground-truth target images.
            keypoints_px: ``(B, 21, 2)`` float, the target pose's keypoints in these images' continuous
                pixels, SNAP order (:func:`pose_keypoints_px`).
            valid: optional ``(B,)`` bool; pairs with ``False`` (e.g. no hand pose), non-finite keypoints
                or a zero-size keypoint box are counted in ``num_skipped`` and not scored.
        """
        dims = check_tensor(generated01, "generated01", ("B", 3, "H", "W"), "float")
        check_tensor(target01, "target01", ("B", 3, "H", "W"), "float", dims)
        check_tensor(keypoints_px, "keypoints_px", (dims["B"], 21, 2), "float")
        if dims["B"] == 0:
            return
        for name, x in (("generated01", generated01), ("target01", target01)):
            lo, hi = float(x.min()), float(x.max())
            if not (lo >= 0.0 and hi <= 1.0):
                raise ValueError(f"{name} must have values in [0, 1], got range [{lo:.6g}, {hi:.6g}]"
                                 + (" (convert from [-1, 1] with (x + 1) / 2)" if lo < 0 else ""))
        n = dims["B"]
        kp = keypoints_px.detach().float().cpu()
        ok = torch.isfinite(kp).all(-1).all(-1)
        if valid is not None:
            ok &= torch.as_tensor(valid, dtype=torch.bool).reshape(n).cpu()
        safe = torch.where(ok[:, None, None], kp, torch.zeros_like(kp))
        boxes = box_size(safe)
        ok &= boxes > 0
        self.num_skipped += int((~ok).sum())
        if not ok.any():
            return
        keep = ok.nonzero().reshape(-1)
        kp, boxes = kp[keep], boxes[keep]
        dev = generated01.device
        images = torch.cat([generated01[keep.to(dev)], target01[keep.to(dev)]], 0).float()
        crop = tracking_crop(torch.cat([kp, kp], 0), scale=self.crop_scale, shift_y=self.crop_shift_y)
        crop = TrackingCrop(centre=crop.centre.to(dev), angle=crop.angle.to(dev), side=crop.side.to(dev),
                            size=crop.size)
        landmarks, out = self.landmarker.detect(images, crop, padding_mode=self.padding_mode)
        err = (landmarks - torch.cat([kp, kp], 0)).norm(dim=-1)  # (2m, 21) pixels
        m = keep.numel()
        for k, name in enumerate(("generated", "ground_truth")):
            self._err[name].append(err[k * m:(k + 1) * m].double())
            self._presence[name].append(out.presence[k * m:(k + 1) * m].double())
        self._box.append(boxes.double())

    @property
    def num_pairs(self) -> int:
        """Pairs scored so far."""
        return int(sum(b.numel() for b in self._box))

    def per_pair(self, joints: Sequence[int] = tuple(range(21))) -> Dict[str, np.ndarray]:
        """Per-pair values over ``joints`` (SNAP indices): ``{"<kind>_<stat>": (N,) float64}`` for kind
        ``generated`` / ``ground_truth`` and stat ``mean_error_px``, ``pck``, ``presence_score``,
        ``presence`` (0/1), plus ``box_size`` (pixels)."""
        out: Dict[str, np.ndarray] = {}
        if self.num_pairs == 0:
            empty = np.zeros(0)
            out["box_size"] = empty
            for kind in ("generated", "ground_truth"):
                for stat in ("mean_error_px", "pck", "presence_score", "presence"):
                    out[f"{kind}_{stat}"] = empty
            return out
        box = torch.cat(self._box)
        idx = list(joints)
        out["box_size"] = box.numpy()
        for kind in ("generated", "ground_truth"):
            err = torch.cat(self._err[kind])[:, idx]
            pres = torch.cat(self._presence[kind])
            out[f"{kind}_mean_error_px"] = err.mean(1).numpy()
            out[f"{kind}_pck"] = (err <= self.pck_threshold * box[:, None]).double().mean(1).numpy()
            out[f"{kind}_presence_score"] = pres.numpy()
            out[f"{kind}_presence"] = (pres >= PRESENCE_THRESHOLD).double().numpy()
        return out

    def _block(self, joints: Sequence[int], stats: Sequence[str]) -> Dict[str, Dict[str, Dict[str, Optional[float]]]]:
        v = self.per_pair(joints)
        ci = dict(resamples=self.resamples, seed=self.seed, confidence=self.confidence)
        res: Dict[str, Dict[str, Dict[str, Optional[float]]]] = {"generated": {}, "ground_truth": {}, "difference": {}}
        for stat in stats:
            g, t = v[f"generated_{stat}"], v[f"ground_truth_{stat}"]
            res["generated"][stat] = bootstrap_ci(g, **ci)
            res["ground_truth"][stat] = bootstrap_ci(t, **ci)
            res["difference"][stat] = bootstrap_ci(g - t, **ci)
        return res

    def compute(self) -> Dict[str, Any]:
        """The scores so far (JSON-serialisable; ``None`` where no pair was scored).

        Returns:
            ``{"num_pairs", "num_skipped", "settings", "all": block, "no_thumb": block}`` where a block
            is ``{"generated": s, "ground_truth": s, "difference": s}`` and ``s`` maps ``mean_error_px``,
            ``pck`` (and, in ``all``, ``presence_score`` and ``presence`` -- the presence rate) to
            ``{"mean", "ci_low", "ci_high"}`` over pairs; ``difference`` is the per-pair
            ``generated - ground_truth`` (same pairs, same crops), with its bootstrap interval.
        """
        stats = ("mean_error_px", "pck")
        return {
            "num_pairs": self.num_pairs, "num_skipped": int(self.num_skipped),
            "settings": {"pck_threshold": self.pck_threshold, "box_size": "longer side of the target keypoints' "
                         "axis-aligned bounding box (pixels)", "presence_threshold": PRESENCE_THRESHOLD,
                         "bootstrap_resamples": self.resamples, "bootstrap_seed": self.seed,
                         "confidence": self.confidence, "crop_scale": self.crop_scale,
                         "crop_shift_y": self.crop_shift_y, "model": os.path.basename(self.landmarker.model_path),
                         "model_sha256": MODEL_SHA256},
            "all": self._block(tuple(range(21)), stats + ("presence_score", "presence")),
            "no_thumb": self._block(NO_THUMB_JOINTS, stats),
        }


def summary_lines(result: Mapping[str, Any], label: str = "keypoints") -> List[str]:
    """Console lines for a :meth:`KeypointMetric.compute` result."""
    def fmt(s, scale=1.0, digits=3):
        if s["mean"] is None:
            return "n/a"
        return (f"{s['mean'] * scale:.{digits}f} [{s['ci_low'] * scale:.{digits}f}, "
                f"{s['ci_high'] * scale:.{digits}f}]")

    lines = [f"[hogan] {label}: {result['num_pairs']} pairs scored, {result['num_skipped']} skipped "
             f"(PCK@{result['settings']['pck_threshold']:g} of the keypoint box; 95% bootstrap intervals)"]
    for block in ("all", "no_thumb"):
        b = result[block]
        stats = ("mean_error_px", "pck") + (("presence",) if block == "all" else ())
        for stat in stats:
            lines.append(f"[hogan]   {block:8s} {stat:13s} generated {fmt(b['generated'][stat])}  ground truth "
                         f"{fmt(b['ground_truth'][stat])}  difference {fmt(b['difference'][stat])}")
    return lines
