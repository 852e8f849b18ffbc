"""Novel hand-object conditions for data creation, and the checks that drop edge cases.

Used by :mod:`hogan.apps.augment` (``python -m hogan.apps.augment``); no file I/O here.

**Conditions.** A *condition* is a target pose of a source frame's hand and object (same hand
shape, same object, same camera ``K``): the four pose entries of the sample contract
(:mod:`hogan.data.sample`), OpenCV camera frame, metres, radians::

    hand_pose (48,)  hand_trans (3,)  obj_rot (3, 3)  obj_trans (3,)     float64 numpy

:class:`ConditionSampler` draws them in three steps, as the data-creation settings of HOGAN
(Table 6) and HandBooster do:

1. **grasp** -- with probability ``grasp_prob`` the finger articulation *and* the object's
   placement in the hand are those of a *donor* frame: another training frame showing the same
   object (any sequence; the placement is carried over relative to the wrist joint, so it fits a
   different hand shape up to the penetration check below); otherwise the source's own grasp.
   Every finger angle is then perturbed by ``N(0, finger_sigma_deg)``;
2. **in-hand rotation** -- the object turns about its own centroid (in the hand's frame) by a
   random rotation of at most ``max_inhand_deg`` (uniform axis, angle ``max * sqrt(U(0, 1))``);
3. **view** -- the hand-object group turns about its centre (midpoint of the bounding box of all
   hand and object vertices, camera frame) by a random rotation of angle ``U(-1, 1) * max_view_deg``
   about a uniform axis: the camera moving on a sphere around the grasp (+-30 degrees by default).

Each source frame's conditions come from their own generator, seeded by ``(seed, seq, frame)``
(:func:`condition_rng`), and the random numbers are drawn in a fixed order whatever branch is
taken, so the same seed gives the same conditions for a frame regardless of which other frames
are processed, of the method that renders them and of the filters.

**Checks** (:class:`GeometryChecks`, before any image is made; :func:`mask_areas` after):

- ``out_of_frame``: a hand or object vertex at or behind the camera plane, or more than
  ``max_outside`` of the hand + object vertices projecting outside the image
  (``[-0.5, W - 0.5] x [-0.5, H - 0.5]``, pixel centres at integers);
- ``penetration``: the deepest hand vertex inside the object (inside: generalised winding number;
  depth: distance to :class:`SurfaceSDF`'s dense surface sample) deeper than ``max_penetration``
  metres (optionally plus the source frame's own depth: the synthetic set's grasps themselves
  let the thumb sink up to a few centimetres into thin boxes);
- ``no_contact``: the hand vertex nearest to the object surface farther than ``max_gap`` metres
  (the object would float beside the hand);
- ``hand_too_small`` / ``object_too_small``: the visible hand / object pixels of the target
  (the generator inputs' ``mask_hand_tgt`` / ``mask_obj_tgt``) cover less than ``min_hand_area`` /
  ``min_obj_area`` of the image (far away, or hidden behind the other);
- ``keypoints`` (optional, image dependent): a :class:`KeypointCheck` -- by default MediaPipe's
  hand-landmark model of :mod:`hogan.metrics.keypoints`, run on the *generated* image through the
  crop placed from the target pose -- disagrees with the target pose's projected keypoints by more
  than a threshold, or finds no hand (:func:`load_keypoint_check`).
"""
from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import math
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np
import torch

from hogan.data.synthetic.grasp import SurfaceSDF, axis_angle, compose_pose, random_rotation, rodrigues

__all__ = ["REASONS", "CONDITION_KEYS", "condition_rng", "rest_grasp", "rotate_group", "ConditionSettings",
           "ConditionSampler", "CheckSettings", "winding_numbers", "GeometryChecks", "mask_areas", "area_reason", "describe", "KeypointCheck",
           "MediaPipeKeypointCheck", "load_keypoint_check", "KEYPOINT_MODULE",
           "keypoint_module_available"]

#: Drop reasons in the order they are tested (a condition is counted under the first that fails).
REASONS = ("out_of_frame", "penetration", "no_contact", "hand_too_small", "object_too_small", "keypoints")
#: The pose entries of a condition (see the module docstring).
CONDITION_KEYS = ("hand_pose", "hand_trans", "obj_rot", "obj_trans")
#: The module the MediaPipe keypoint check is built from.
KEYPOINT_MODULE = "hogan.metrics.keypoints"


def condition_rng(seed: int, seq: str, frame: str) -> np.random.Generator:
    """The generator of one source frame's conditions: seeded by ``seed`` and the UTF-8 bytes of
    ``seq`` and ``frame`` (a separator keeps ``("a", "bc")`` and ``("ab", "c")`` apart)."""
    words = [int(seed) & 0xFFFFFFFF, 0xA06] + list(seq.encode()) + [0x2F] + list(frame.encode())
    return np.random.default_rng(np.random.SeedSequence(words))


def rest_grasp(hand_pose: np.ndarray, hand_trans: np.ndarray, obj_rot: np.ndarray, obj_trans: np.ndarray,
               j0: np.ndarray) -> Dict[str, np.ndarray]:
    """A camera-frame pose split into the hand's rigid view and the grasp in the hand's rest frame.

    The inverse of :func:`hogan.data.synthetic.grasp.compose_pose`: with ``R = rodrigues(hand_pose[:3])``
    the posed hand is ``x_cam = R (x_rest - j0) + j0 + hand_trans`` (MANO's global rotation about
    the rest wrist joint ``j0 (3,)`` of the hand's shape), so the object in the rest frame is
    ``rest_rot = R^T obj_rot``, ``rest_centre = R^T (obj_trans - j0 - hand_trans) + j0``.

    Returns ``{"view" (3, 3), "finger_pose" (45,), "rest_rot" (3, 3), "rest_centre" (3,),
    "transl" (3,)}`` float64.
    """
    R = rodrigues(np.asarray(hand_pose, np.float64)[:3])
    t = np.asarray(hand_trans, np.float64)
    j0 = np.asarray(j0, np.float64)
    return {"view": R, "finger_pose": np.asarray(hand_pose, np.float64)[3:].copy(),
            "rest_rot": R.T @ np.asarray(obj_rot, np.float64),
            "rest_centre": R.T @ (np.asarray(obj_trans, np.float64) - j0 - t) + j0, "transl": t.copy()}


def rotate_group(pose: Mapping[str, np.ndarray], V: np.ndarray, centre: np.ndarray, j0: np.ndarray) -> Dict[str, np.ndarray]:
    """The camera-frame pose after turning hand and object together by ``V (3, 3)`` about ``centre (3,)``.

    Every point moves as ``x' = V (x - centre) + centre``: the hand's global rotation becomes
    ``V R``, its translation ``V (j0 + t - centre) + centre - j0``; the object's rotation ``V obj_rot``
    and translation ``V (obj_trans - centre) + centre``. The finger pose is unchanged.
    """
    R = rodrigues(pose["hand_pose"][:3])
    t = np.asarray(pose["hand_trans"], np.float64)
    return {"hand_pose": np.concatenate([axis_angle(V @ R), np.asarray(pose["hand_pose"], np.float64)[3:]]),
            "hand_trans": V @ (j0 + t - centre) + centre - j0,
            "obj_rot": V @ pose["obj_rot"], "obj_trans": V @ (np.asarray(pose["obj_trans"], np.float64) - centre) + centre}


@dataclasses.dataclass(frozen=True)
class ConditionSettings:
    """How novel conditions are drawn (see the module docstring).

    Attributes:
        grasp_prob: probability in ``[0, 1]`` of taking a donor frame's grasp.
        finger_sigma_deg: standard deviation (degrees, >= 0) of the noise on each finger angle.
        max_inhand_deg: largest in-hand object rotation (degrees, in ``[0, 180]``).
        max_view_deg: largest view rotation about the hand-object centre (degrees, in ``[0, 180]``).
    """

    grasp_prob: float = 0.5
    finger_sigma_deg: float = 4.0
    max_inhand_deg: float = 15.0
    max_view_deg: float = 30.0

    def __post_init__(self):
        if not 0.0 <= self.grasp_prob <= 1.0:
            raise ValueError(f"grasp_prob (--grasp-prob) must be in [0, 1], got {self.grasp_prob}")
        if not self.finger_sigma_deg >= 0:
            raise ValueError(f"finger_sigma_deg (--finger-sigma-deg) must be >= 0, got {self.finger_sigma_deg}")
        for name in ("max_inhand_deg", "max_view_deg"):
            v = getattr(self, name)
            if not 0.0 <= v <= 180.0:
                raise ValueError(f"{name} (--{name.replace('_', '-')}) must be in [0, 180] degrees, got {v}")


class ConditionSampler:
    """Draws novel conditions for the frames of a pose pool (see the module docstring).

    Args:
        hand_model: the hand model of the data (MANO forward; vertices and joints in metres).
        objects: ``{obj_name: ObjectMesh}`` (the meshes the data was rendered with).
        pool: the training poses, one dict per frame with ``seq``, ``frame``, ``obj_name`` (str),
            ``hand_betas (10,)`` and the :data:`CONDITION_KEYS` (numpy or tensors; ``obj_rot`` a
            ``(3, 3)`` matrix), e.g. the samples of a :class:`~hogan.data.synthetic.SyntheticDataset`.
        settings: :class:`ConditionSettings`.

    Raises:
        ValueError: an empty pool, or a pool frame whose object is not in ``objects``.
    """

    def __init__(self, hand_model, objects: Mapping[str, Any], pool: Sequence[Mapping[str, Any]],
                 settings: ConditionSettings = ConditionSettings()):
        if not pool:
            raise ValueError("the pose pool is empty: the source set has no frames to draw grasps from")
        self.hand = hand_model
        self.settings = settings
        self.objects = objects
        self.centroids = {n: m.verts.double().mean(0).numpy() for n, m in objects.items()}
        self.pool: List[Dict[str, Any]] = []
        betas = torch.stack([torch.as_tensor(p["hand_betas"], dtype=torch.float32).reshape(10) for p in pool])
        with torch.no_grad():
            j0 = hand_model(global_orient=torch.zeros(len(pool), 3), hand_pose=torch.zeros(len(pool), 45), betas=betas,
                            transl=torch.zeros(len(pool), 3)).joints[:, 0].double().numpy()
        for i, p in enumerate(pool):
            name = str(p["obj_name"])
            if name not in objects:
                raise ValueError(f"pool frame {p['seq']}/{p['frame']} shows object {name!r}, which is not among the "
                                 f"objects {sorted(objects)}")
            pose = {k: np.asarray(torch.as_tensor(p[k]).double().numpy(), np.float64) for k in CONDITION_KEYS}
            self.pool.append({"seq": str(p["seq"]), "frame": str(p["frame"]), "obj_name": name, "j0": j0[i],
                              "betas": betas[i], **pose,
                              "grasp": rest_grasp(pose["hand_pose"], pose["hand_trans"], pose["obj_rot"],
                                                  pose["obj_trans"], j0[i])})
        self.by_object: Dict[str, List[int]] = {}
        for i, p in enumerate(self.pool):
            self.by_object.setdefault(p["obj_name"], []).append(i)

    def index_of(self, seq: str, frame: str) -> int:
        """Pool index of frame ``(seq, frame)`` (KeyError naming it if absent)."""
        for i, p in enumerate(self.pool):
            if p["seq"] == seq and p["frame"] == frame:
                return i
        raise KeyError(f"frame {seq}/{frame} is not in the pose pool")

    def sample(self, index: int, num: int, seed: int) -> List[Dict[str, Any]]:
        """``num`` conditions of pool frame ``index``, reproducible from ``(seed, seq, frame)``.

        Returns dicts with the :data:`CONDITION_KEYS` (float64 numpy, camera frame) and a
        description: ``k`` (0..num-1), ``donor`` (``"seq/frame"`` of the grasp donor or None),
        ``inhand_deg``, ``view_deg`` (the rotation angles drawn, degrees) and ``view_axis`` (3,).
        """
        if num < 1:
            raise ValueError(f"the number of conditions per frame (--per-frame) must be >= 1, got {num}")
        src = self.pool[index]
        s = self.settings
        rng = condition_rng(seed, src["seq"], src["frame"])
        donors = [i for i in self.by_object[src["obj_name"]] if i != index]
        mesh = self.objects[src["obj_name"]]
        mu = self.centroids[src["obj_name"]]
        j0 = src["j0"]
        own = src["grasp"]
        out = []
        for k in range(num):
            # Every draw happens whatever branch is taken (a fixed stream layout per condition).
            u_grasp = rng.uniform()
            u_donor = rng.uniform()
            noise = rng.normal(0.0, 1.0, size=45)
            q_inhand = random_rotation(rng, s.max_inhand_deg)
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis) + 1e-12
            ang = s.max_view_deg * rng.uniform(-1.0, 1.0)
            donor = None
            finger, rest_rot, rest_centre = own["finger_pose"], own["rest_rot"], own["rest_centre"]
            if donors and u_grasp < s.grasp_prob:
                d = self.pool[donors[min(int(u_donor * len(donors)), len(donors) - 1)]]
                donor = f"{d['seq']}/{d['frame']}"
                g = d["grasp"]
                # The donor's placement relative to its wrist, moved onto this hand's wrist.
                finger, rest_rot, rest_centre = g["finger_pose"], g["rest_rot"], g["rest_centre"] - d["j0"] + j0
            finger = finger + np.deg2rad(s.finger_sigma_deg) * noise
            m = rest_rot @ mu + rest_centre  # object centroid in the rest frame
            rest_rot = q_inhand @ rest_rot
            rest_centre = m - rest_rot @ mu
            pose = compose_pose(own["view"], finger, rest_rot, rest_centre, own["transl"], j0)
            with torch.no_grad():
                hp = torch.as_tensor(pose["hand_pose"], dtype=torch.float32)[None]
                verts = self.hand(global_orient=hp[:, :3], hand_pose=hp[:, 3:], betas=src["betas"][None],
                                  transl=torch.as_tensor(pose["hand_trans"], dtype=torch.float32)[None]).vertices[0]
            pts = np.concatenate([verts.double().numpy(), mesh.verts.double().numpy() @ pose["obj_rot"].T + pose["obj_trans"]])
            centre = 0.5 * (pts.min(0) + pts.max(0))
            pose = rotate_group(pose, rodrigues(axis * np.deg2rad(ang)), centre, j0)
            inhand = float(np.rad2deg(np.linalg.norm(axis_angle(q_inhand))))
            out.append({**pose, "k": k, "donor": donor, "inhand_deg": inhand, "view_deg": float(abs(ang)),
                        "view_axis": axis * (1.0 if ang >= 0 else -1.0)})
        return out


@dataclasses.dataclass(frozen=True)
class CheckSettings:
    """Thresholds of the edge-case checks (see the module docstring).

    Attributes:
        max_outside: largest fraction in ``[0, 1]`` of hand + object vertices outside the image.
        max_penetration: deepest allowed hand-vertex penetration into the object (metres, >= 0).
        max_gap: largest allowed distance (metres, > 0) of the nearest hand vertex to the object.
        min_hand_area, min_obj_area: smallest visible hand / object area (fraction of the image,
            in ``[0, 1]``).
    """

    max_outside: float = 0.0
    max_penetration: float = 0.010
    max_gap: float = 0.01
    min_hand_area: float = 0.02
    min_obj_area: float = 0.01

    def __post_init__(self):
        for name, lo, hi in (("max_outside", 0, 1), ("min_hand_area", 0, 1), ("min_obj_area", 0, 1),
                             ("max_penetration", 0, math.inf)):
            v = getattr(self, name)
            if not lo <= v <= hi:
                raise ValueError(f"{name} must be in [{lo}, {hi}], got {v}")
        if not self.max_gap > 0:
            raise ValueError(f"max_gap must be > 0 metres, got {self.max_gap}")


def winding_numbers(points: np.ndarray, verts: np.ndarray, faces: np.ndarray, chunk: int = 64) -> np.ndarray:
    """Generalised winding numbers ``(N,)`` float64 of points ``(N, 3)`` w.r.t. a triangle mesh.

    ``w(p) = sum_f Omega_f(p) / (4 pi)`` with the signed solid angle of each face (van Oosterom and
    Strackee): about +-1 inside a closed mesh (the sign follows the face orientation), 0 outside,
    and robust to small holes and to concave or thin parts, where a nearest-normal sign is not.
    ``verts (V, 3)`` float, ``faces (F, 3)`` int.
    """
    p_all = np.asarray(points, np.float64).reshape(-1, 3)
    v = np.asarray(verts, np.float64)
    f = np.asarray(faces, np.int64)
    out = np.zeros(len(p_all))
    for s in range(0, len(p_all), chunk):
        p = p_all[s:s + chunk, None]
        a, b, c = v[f[:, 0]][None] - p, v[f[:, 1]][None] - p, v[f[:, 2]][None] - p
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        det = np.einsum("pfi,pfi->pf", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("pfi,pfi->pf", a, b) * lc + np.einsum("pfi,pfi->pf", b, c) * la
               + np.einsum("pfi,pfi->pf", c, a) * lb)
        out[s:s + chunk] = 2.0 * np.arctan2(det, den).sum(1) / (4.0 * math.pi)
    return out


class GeometryChecks:
    """The pose-only checks ``out_of_frame``, ``penetration``, ``no_contact`` of conditions.

    A hand vertex is *inside* the object when its generalised winding number w.r.t. the object
    mesh has magnitude above 1/2 (:func:`winding_numbers`; only vertices within the object's
    bounding box are tested); its distance to the surface is that of the nearest point of the
    object's dense surface sample (:class:`SurfaceSDF`'s points, seeded by the object's position
    in ``objects`` as :class:`~hogan.data.synthetic.render.SyntheticContext` does). The
    penetration depth is the largest such distance over inside vertices, the gap the smallest
    over all vertices when none is inside. (The nearest-normal sign of :class:`SurfaceSDF` alone
    flips beyond convex edges, e.g. a box's, and would report deep penetrations that are not.)

    Args:
        hand_model: the hand model (MANO forward).
        objects: ``{obj_name: ObjectMesh}``.
        settings: :class:`CheckSettings`.
    """

    def __init__(self, hand_model, objects: Mapping[str, Any], settings: CheckSettings = CheckSettings()):
        from scipy.spatial import cKDTree

        self.hand = hand_model
        self.objects = objects
        self.settings = settings
        self._mesh = {}
        self._tree = {}
        for i, (n, m) in enumerate(objects.items()):
            sdf = SurfaceSDF(m.verts, m.faces, seed=i)
            self._tree[n] = cKDTree(sdf.points.double().numpy())
            v = m.verts.double().numpy()
            self._mesh[n] = (v, m.faces.long().numpy(), v.min(0), v.max(0))

    def hand_vertices(self, conditions: Sequence[Mapping[str, Any]], betas: torch.Tensor) -> np.ndarray:
        """Posed hand vertices ``(N, V, 3)`` float64 (camera frame, metres) of conditions of one hand shape."""
        n = len(conditions)
        hp = torch.as_tensor(np.stack([c["hand_pose"] for c in conditions]), dtype=torch.float32)
        ht = torch.as_tensor(np.stack([c["hand_trans"] for c in conditions]), dtype=torch.float32)
        with torch.no_grad():
            return self.hand(global_orient=hp[:, :3], hand_pose=hp[:, 3:],
                             betas=torch.as_tensor(betas).reshape(1, 10).expand(n, -1).float(),
                             transl=ht).vertices.double().numpy()

    def penetration(self, hand_verts: np.ndarray, obj_name: str, obj_rot: np.ndarray,
                    obj_trans: np.ndarray) -> Tuple[float, float]:
        """``(penetration, gap)`` in metres of posed hand vertices ``(V, 3)`` and an object pose."""
        v, f, lo, hi = self._mesh[obj_name]
        x = (np.asarray(hand_verts, np.float64) - obj_trans) @ np.asarray(obj_rot, np.float64)  # R^T (x - t)
        dist, _ = self._tree[obj_name].query(x)
        near = np.nonzero(((x >= lo) & (x <= hi)).all(1))[0]
        inside = near[np.abs(winding_numbers(x[near], v, f)) > 0.5] if len(near) else near
        if len(inside):
            return float(dist[inside].max()), 0.0
        return 0.0, float(dist.min())

    def measure(self, conditions: Sequence[Mapping[str, Any]], betas: torch.Tensor, obj_name: str, K: np.ndarray,
                size: Tuple[int, int]) -> List[Dict[str, float]]:
        """Measurements of conditions of one hand shape ``betas (10,)`` and object.

        Args:
            conditions: dicts with the :data:`CONDITION_KEYS`.
            K: ``(3, 3)`` intrinsics; ``size``: ``(H, W)`` of the image.

        Returns one dict per condition: ``outside`` (fraction of hand + object vertices outside
        the image, 1.0 when any vertex has ``z <= 1 mm``), ``penetration_mm`` (deepest hand vertex
        inside the object, >= 0), ``gap_mm`` (distance of the nearest hand vertex to the surface,
        0 when a vertex is inside).
        """
        if len(conditions) == 0:
            return []
        hv = self.hand_vertices(conditions, betas)
        ov = self._mesh[obj_name][0]
        h, w = size
        K = np.asarray(K, np.float64)
        out = []
        for i, c in enumerate(conditions):
            R, t = np.asarray(c["obj_rot"], np.float64), np.asarray(c["obj_trans"], np.float64)
            pts = np.concatenate([hv[i], ov @ R.T + t])
            if (pts[:, 2] <= 1e-3).any():
                outside = 1.0
            else:
                p = pts @ K.T
                uv = p[:, :2] / p[:, 2:3]
                bad = (uv[:, 0] < -0.5) | (uv[:, 0] > w - 0.5) | (uv[:, 1] < -0.5) | (uv[:, 1] > h - 0.5)
                outside = float(bad.mean())
            pen, gap = self.penetration(hv[i], obj_name, R, t)
            out.append({"outside": outside, "penetration_mm": pen * 1000.0, "gap_mm": gap * 1000.0})
        return out

    def reason(self, m: Mapping[str, float], allowance_mm: float = 0.0) -> Optional[str]:
        """The first failing pose check of :meth:`measure`'s dict ``m`` (None when all pass).

        ``allowance_mm`` is added to the penetration tolerance (the source frame's own depth
        with ``--penetration-relative``)."""
        s = self.settings
        if m["outside"] > s.max_outside:
            return "out_of_frame"
        if m["penetration_mm"] > s.max_penetration * 1000.0 + allowance_mm:
            return "penetration"
        if m["gap_mm"] > s.max_gap * 1000.0:
            return "no_contact"
        return None


def mask_areas(mask_hand: torch.Tensor, mask_obj: torch.Tensor) -> List[Tuple[float, float]]:
    """Visible hand / object area fractions ``[(hand, obj), ...]`` of ``(B, 1, H, W)`` {0, 1} masks."""
    mh = mask_hand.float().flatten(1).mean(1)
    mo = mask_obj.float().flatten(1).mean(1)
    return [(float(a), float(b)) for a, b in zip(mh, mo)]


def area_reason(hand_area: float, obj_area: float, settings: CheckSettings) -> Optional[str]:
    """``hand_too_small`` / ``object_too_small`` / None for the area fractions of :func:`mask_areas`."""
    if hand_area < settings.min_hand_area:
        return "hand_too_small"
    if obj_area < settings.min_obj_area:
        return "object_too_small"
    return None


class KeypointCheck:
    """The pluggable keypoint-agreement step: a hand-landmark model run on the generated images.

    Subclass it (or pass any object with the same ``name``, ``threshold``, ``unit`` and
    ``__call__``). ``__call__(images, tgt, hand_model)`` gets the generated images ``(B, 3, H, W)``
    float in ``[-1, 1]``, the collated target samples (their ``K`` and pose entries, see
    :mod:`hogan.data.sample`) and the hand model, and returns ``(B,)`` float64 numpy: how far the
    keypoints the model finds are from the target pose's (in ``unit``), ``inf`` where it finds no
    hand. A condition whose error exceeds ``threshold`` is dropped as ``keypoints``.
    """

    name = "keypoints"
    unit = "px"
    threshold = math.inf

    def __call__(self, images: torch.Tensor, tgt: Mapping[str, Any], hand_model) -> np.ndarray:
        raise NotImplementedError(f"{type(self).__name__} must implement __call__(images, tgt, hand_model)")


def keypoint_module_available() -> bool:
    """Whether :data:`KEYPOINT_MODULE` (``hogan/metrics/keypoints.py``) exists in this checkout."""
    return importlib.util.find_spec(KEYPOINT_MODULE) is not None


class MediaPipeKeypointCheck(KeypointCheck):
    """:class:`KeypointCheck` with :mod:`hogan.metrics.keypoints`: MediaPipe's hand-landmark network
    (``HandLandmarker``) on the crop placed from the target pose (``tracking_crop`` of
    ``pose_keypoints_px(hand_model, tgt)``), as the keypoint metric of the evaluation does.

    The error of a condition is the mean distance of the detected landmarks to the target's
    keypoints over the 17 joints without the thumb (``NO_THUMB_JOINTS``: the landmarks' thumb sits
    at a constant offset from our hand model's), divided by the longer side of the target
    keypoints' bounding box (``box_size``; ``unit = "box"``, so 0.1 is PCK@0.1's radius); ``inf``
    when the presence score is below ``PRESENCE_THRESHOLD`` (no hand seen).

    Args:
        threshold: largest kept error (fraction of the box size, > 0).
        landmarker: a ``HandLandmarker`` (default: the shipped model, one thread).
    """

    name = "mediapipe"
    unit = "box"

    def __init__(self, threshold: float = 0.25, landmarker=None):
        kp = importlib.import_module(KEYPOINT_MODULE)
        if not threshold > 0:
            raise ValueError(f"--keypoint-threshold must be > 0, got {threshold}")
        self.kp = kp
        self.threshold = float(threshold)
        self.landmarker = landmarker if landmarker is not None else kp.HandLandmarker(num_threads=1)

    @torch.no_grad()
    def __call__(self, images: torch.Tensor, tgt: Mapping[str, Any], hand_model) -> np.ndarray:
        kp = self.kp
        ref = kp.pose_keypoints_px(hand_model, tgt).float().cpu()
        found, out = self.landmarker.detect(((images.float().cpu() + 1) / 2).clamp(0, 1), kp.tracking_crop(ref))
        joints = list(kp.NO_THUMB_JOINTS)
        err = (found[:, joints] - ref[:, joints]).norm(dim=-1).mean(-1) / kp.box_size(ref).clamp_min(1e-6)
        err = torch.where(out.presence >= kp.PRESENCE_THRESHOLD, err, torch.full_like(err, math.inf))
        return err.double().numpy()


def load_keypoint_check(spec: Optional[str], threshold: float) -> Optional[KeypointCheck]:
    """The keypoint check named by ``spec`` (the ``--keypoint-filter`` option).

    ``None`` / ``"off"``: no check. ``"mediapipe"``: :class:`MediaPipeKeypointCheck` (needs
    :data:`KEYPOINT_MODULE`, i.e. ``hogan/metrics/keypoints.py``, and ``ai-edge-litert``).
    ``"MODULE:FACTORY"``: ``FACTORY(threshold)`` from an importable module, returning a
    :class:`KeypointCheck`-like object.

    Raises:
        ValueError: ``"mediapipe"`` while ``hogan/metrics/keypoints.py`` is not in this checkout
            (said so), a malformed or unloadable spec, or a threshold that is not positive.
    """
    if spec is None or spec == "off":
        return None
    if not threshold > 0:
        raise ValueError(f"--keypoint-threshold must be > 0, got {threshold}")
    if spec == "mediapipe":
        if not keypoint_module_available():
            raise ValueError(f"--keypoint-filter mediapipe needs {KEYPOINT_MODULE} (hogan/metrics/keypoints.py), which "
                             "this checkout does not have; run with --keypoint-filter off")
        return MediaPipeKeypointCheck(threshold)
    if ":" not in spec:
        raise ValueError(f"--keypoint-filter must be 'off', 'mediapipe' or 'MODULE:FACTORY', got {spec!r}")
    mod_name, attr = spec.split(":", 1)
    try:
        factory = getattr(importlib.import_module(mod_name), attr)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"--keypoint-filter {spec!r}: cannot load {attr!r} from {mod_name!r} ({exc})") from None
    check = factory(threshold)
    if not callable(check) or not hasattr(check, "threshold"):
        raise ValueError(f"--keypoint-filter {spec!r}: {attr}(threshold) must return a KeypointCheck-like object "
                         f"(callable, with a threshold), got {type(check).__name__}")
    return check


def describe(cond: Mapping[str, Any]) -> Dict[str, Any]:
    """A JSON-ready copy of a condition (numpy arrays as lists of floats)."""
    out = {}
    for k, v in cond.items():
        out[k] = np.asarray(v, np.float64).tolist() if isinstance(v, np.ndarray) else v
    return out

