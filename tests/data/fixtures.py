"""Synthetic HO-3D v3, DexYCB and YCB trees in the exact on-disk layouts (docs/data_formats.md).

Nothing here comes from a real dataset: images are smooth grey backgrounds with one saturated
dot painted at the projected object centre, and every annotation is a random array of the real
shape, dtype and key name. Each builder returns the ground truth the tests compare against.

Import with ``tests/data`` on ``sys.path`` (pytest does this for the test files next to it).
"""
from __future__ import annotations

import os
import pickle
import sys
from pathlib import Path
from typing import Dict, Iterable, Tuple

import cv2
import numpy as np
import yaml

__all__ = [
    "DOT_BGR",
    "DOT_RADIUS",
    "make_ycb_fixture",
    "make_mano_dir",
    "make_ho3d_fixture",
    "make_dexycb_fixture",
    "rodrigues",
    "write_ho3d_meta",
    "read_ho3d_meta",
    "TouchMarker",
    "malicious_pickle_bytes",
    "MALICIOUS_GLOBAL",
]

#: The dot painted at each frame's projected object centre (BGR, as cv2 writes it): pure red.
DOT_BGR = (0, 0, 255)
DOT_RADIUS = 7
_D = np.diag([1.0, -1.0, -1.0])
HO3D_DEPTH_SCALE = 0.00012498664727900177


def rodrigues(r) -> np.ndarray:
    """Axis-angle (3,) -> (3, 3) float64 (cv2.Rodrigues)."""
    return cv2.Rodrigues(np.asarray(r, dtype=np.float64).reshape(3, 1))[0]


def _background(rng: np.random.Generator, h: int = 480, w: int = 640) -> np.ndarray:
    """A smooth grey-green BGR background far from the dot's red."""
    yy, xx = np.mgrid[0:h, 0:w]
    base = 90 + 40 * np.sin(xx / 57.0 + rng.uniform(0, 6)) * np.cos(yy / 43.0)
    img = np.stack([base, base + 20, base], -1)
    return np.clip(img, 0, 255).astype(np.uint8)


def _paint_dot(img: np.ndarray, uv) -> None:
    cv2.circle(img, (int(round(uv[0])), int(round(uv[1]))), DOT_RADIUS, DOT_BGR, thickness=-1)


def _project(points_cv: np.ndarray, K: np.ndarray) -> np.ndarray:
    p = np.asarray(points_cv, dtype=np.float64).reshape(-1, 3) @ K.T
    return p[:, :2] / p[:, 2:3]


# ---------------------------------------------------------------------------------------------
# YCB


def _box_mesh(size: Tuple[float, float, float]):
    """A box centred at the origin: 8 vertices, 12 outward triangles, 24 UVs (4 per side)."""
    sx, sy, sz = (s / 2 for s in size)
    v = np.array([[x, y, z] for x in (-sx, sx) for y in (-sy, sy) for z in (-sz, sz)])
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    faces, face_uvs, uvs = [], [], []
    for k, q in enumerate(quads):
        u0 = (k % 3) / 3.0
        v0 = (k // 3) / 2.0
        base = len(uvs)
        uvs += [(u0 + 0.02, v0 + 0.02), (u0 + 0.31, v0 + 0.02), (u0 + 0.31, v0 + 0.48), (u0 + 0.02, v0 + 0.48)]
        for tri in ((0, 1, 2), (0, 2, 3)):
            f = [q[t] for t in tri]
            ft = [base + t for t in tri]
            n = np.cross(v[f[1]] - v[f[0]], v[f[2]] - v[f[0]])
            if n @ v[f].mean(0) < 0:
                f, ft = f[::-1], ft[::-1]
            faces.append(f)
            face_uvs.append(ft)
    return v, np.array(faces), np.array(uvs), np.array(face_uvs)


def make_ycb_fixture(root, name: str, size: Tuple[float, float, float] = (0.06, 0.08, 0.10), seed: int = 0) -> Dict:
    """Write ``<root>/models/<name>/`` like a YCB-Video model folder (data_formats section 4).

    Files: ``textured_simple.obj`` (``mtllib``, ``usemtl``, ``v``, ``vn`` with the vertex count,
    ``vt`` with a different count, ``f a/b/a`` faces), ``textured_simple.obj.mtl`` (``map_Kd
    texture_map.png``), a 64x64 ``texture_map.png`` and ``points.xyz``.

    Returns:
        ``{"folder", "verts" (8, 3) metres, "faces" (12, 3), "uvs" (24, 2), "face_uvs" (12, 3)}``.
    """
    folder = Path(root) / "models" / name
    folder.mkdir(parents=True, exist_ok=True)
    v, f, vt, ft = _box_mesh(size)
    normals = v / np.linalg.norm(v, axis=1, keepdims=True)
    lines = ["# synthetic YCB-style box", "mtllib ./textured_simple.obj.mtl"]
    lines += [f"v {a:.6f} {b:.6f} {c:.6f}" for a, b, c in v]
    lines += [f"vn {a:.6f} {b:.6f} {c:.6f}" for a, b, c in normals]
    lines += [f"vt {a:.6f} {b:.6f}" for a, b in vt]
    lines.append("usemtl material_0")
    lines += ["f " + " ".join(f"{a + 1}/{t + 1}/{a + 1}" for a, t in zip(fv, fuv)) for fv, fuv in zip(f, ft)]
    (folder / "textured_simple.obj").write_text("\n".join(lines) + "\n")
    (folder / "textured_simple.obj.mtl").write_text(
        "newmtl material_0\nKa 0.2 0.2 0.2\nKd 0.8 0.8 0.8\nKs 0 0 0\nmap_Kd texture_map.png\n")
    rng = np.random.default_rng(seed)
    tex = (rng.uniform(0, 1, (8, 8, 3)) * 255).astype(np.uint8)
    cv2.imwrite(str(folder / "texture_map.png"), cv2.resize(tex, (64, 64), interpolation=cv2.INTER_NEAREST))
    pts = rng.uniform(-0.5, 0.5, (3000, 3)) * np.array(size)
    axis = rng.integers(0, 3, 3000)
    pts[np.arange(3000), axis] = np.sign(pts[np.arange(3000), axis] + 1e-9) * np.array(size)[axis] / 2
    np.savetxt(folder / "points.xyz", pts, fmt="%.6f")
    return {"folder": folder, "verts": v, "faces": f, "uvs": vt, "face_uvs": ft}


# ---------------------------------------------------------------------------------------------
# MANO


def make_mano_dir(folder, sides: Iterable[str] = ("right", "left"), seed: int = 0) -> Dict[str, Dict]:
    """Write synthetic ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl`` into ``folder`` (official encoding).

    Uses ``tests/hand/mano_fixture.write_fake_mano_pkl``; returns ``{side: plain arrays}``.
    """
    hand_tests = str(Path(__file__).resolve().parents[1] / "hand")
    if hand_tests not in sys.path:
        sys.path.insert(0, hand_tests)
    from mano_fixture import write_fake_mano_pkl

    os.makedirs(folder, exist_ok=True)
    return {s: write_fake_mano_pkl(Path(folder) / f"MANO_{s.upper()}.pkl", side=s, seed=seed) for s in sides}


# ---------------------------------------------------------------------------------------------
# HO-3D v3

HO3D_KNOWN_K = np.array([[400.0, 0.0, 320.0], [0.0, 400.0, 240.0], [0.0, 0.0, 1.0]])
HO3D_TYPICAL_K = np.array([[617.343, 0.0, 312.42], [0.0, 617.343, 241.42], [0.0, 0.0, 1.0]])
#: The known-value frame: object translation in the OpenGL frame.
HO3D_KNOWN_TRANS_GL = np.array([0.1, 0.2, -0.5])


def _write_depth_png(path: Path, depth_m: np.ndarray) -> None:
    raw = np.round(depth_m / HO3D_DEPTH_SCALE).astype(np.uint16)
    img = np.zeros(depth_m.shape + (3,), np.uint8)
    img[..., 2] = raw & 0xFF  # red (last in BGR) = low byte
    img[..., 1] = raw >> 8  # green = high byte
    cv2.imwrite(str(path), img)


def _ho3d_train_meta(rng, K, trans_gl, corners_rest, obj_name, rot_shape):
    rotvec = rng.normal(scale=0.6, size=3)
    R = rodrigues(rotvec)
    corners = corners_rest @ R.T + trans_gl
    joints = trans_gl + rng.uniform(-0.06, 0.06, size=(21, 3))
    return {
        "handPose": rng.normal(scale=0.4, size=48).astype(np.float32),
        "handTrans": (trans_gl + rng.uniform(-0.05, 0.05, 3)).astype(np.float32),
        "handBeta": rng.normal(scale=0.8, size=10).astype(np.float32),
        "handJoints3D": joints.astype(np.float32),
        "objRot": rotvec.reshape(rot_shape).astype(np.float64),
        "objTrans": trans_gl.astype(np.float64),
        "objCorners3DRest": corners_rest.astype(np.float64),
        "objCorners3D": corners.astype(np.float64),
        "objName": obj_name,
        "objLabel": 1,
        "camMat": K.astype(np.float64),
        "camIDList": ["0"],
        "handVertContact": rng.uniform(size=778) < 0.1,
        "handVertDist": rng.uniform(0, 0.05, 778).astype(np.float32),
        "handVertIntersec": np.zeros(778, bool),
        "handVertObjSurfProj": rng.normal(size=(778, 3)).astype(np.float32),
    }


def _ho3d_eval_meta(rng, K, trans_gl, corners_rest, obj_name):
    R = rodrigues(rng.normal(scale=0.6, size=3))
    corners = corners_rest @ R.T + trans_gl
    root = trans_gl + rng.uniform(-0.04, 0.04, 3)
    uv = _project((root @ _D)[None], K)[0]
    return {
        "objTrans": trans_gl.astype(np.float32),
        "objRot": cv2.Rodrigues(R)[0].astype(np.float32),
        "objCorners3D": corners.astype(np.float32),
        "objCorners3DRest": corners_rest.astype(np.float32),
        "objName": obj_name,
        "objLabel": 2,
        "camMat": K.astype(np.float32),
        "camIDList": ["0"],
        "handJoints3D": root.astype(np.float32),
        "handBoundingBox": [float(uv[0] - 40), float(uv[1] - 40), float(uv[0] + 40), float(uv[1] + 40)],
    }


_NONE_META_KEYS = ("handPose", "handTrans", "handBeta", "handJoints3D", "objRot", "objTrans",
                   "objCorners3D", "objCorners3DRest", "objName", "objLabel", "camMat")


def make_ho3d_fixture(root, seed: int = 0, ycb_root=None, image_ext: str = ".jpg") -> Dict:
    """Write a small HO-3D v3 tree (data_formats 2.1, 2.4, 2.8) under ``root``.

    Train: ``ABF10`` frames 0000-0003 listed (0003 has all-``None`` values), 0004 unlisted and
    ``None``; ``MC1`` frames 0000-0001. Evaluation: ``SM1`` frames 0000-0001 (root-only
    ``handJoints3D``, ``handBoundingBox``). ``ABF10/0000`` is the known-value frame: ``camMat``
    ``HO3D_KNOWN_K`` and ``objTrans = (0.1, 0.2, -0.5)`` (OpenGL). ``objRot`` is ``(3,)`` in even
    frames and ``(3, 1)`` in odd ones. Every image has a red dot at the projected object centre;
    depth PNGs are written (and must not be needed). With ``ycb_root`` the two object models
    are written there too.

    Returns:
        ``{"frames": {(split, seq, fid): {"meta": dict, "dot_uv": (u, v) OpenCV pixels}},
        "objects": {seq: obj_name}}``.
    """
    root = Path(root)
    rng = np.random.default_rng(seed)
    objects = {"ABF10": "021_bleach_cleanser", "MC1": "003_cracker_box", "SM1": "006_mustard_bottle"}
    sizes = {"021_bleach_cleanser": (0.10, 0.25, 0.07), "003_cracker_box": (0.16, 0.21, 0.07),
             "006_mustard_bottle": (0.09, 0.19, 0.06)}
    plan = {
        "train": {"ABF10": ["0000", "0001", "0002", "0003", "0004"], "MC1": ["0000", "0001"]},
        "evaluation": {"SM1": ["0000", "0001"]},
    }
    none_frames = {("train", "ABF10", "0003"), ("train", "ABF10", "0004")}
    unlisted = {("train", "ABF10", "0004")}
    truth: Dict = {"frames": {}, "objects": objects}
    for split, seqs in plan.items():
        lines = []
        for seq, fids in seqs.items():
            name = objects[seq]
            sx, sy, sz = (s / 2 for s in sizes[name])
            corners_rest = np.array([[x, y, z] for x in (-sx, sx) for y in (-sy, sy) for z in (-sz, sz)])
            for d in ("rgb", "depth", "meta"):
                (root / split / seq / d).mkdir(parents=True, exist_ok=True)
            for k, fid in enumerate(fids):
                key = (split, seq, fid)
                if key not in unlisted:
                    lines.append(f"{seq}/{fid}")
                if seq == "ABF10" and fid == "0000":
                    K, t_gl = HO3D_KNOWN_K, HO3D_KNOWN_TRANS_GL.copy()
                else:
                    K = HO3D_TYPICAL_K
                    t_gl = np.array([rng.uniform(-0.08, 0.08), rng.uniform(-0.06, 0.06), rng.uniform(-0.7, -0.5)])
                if key in none_frames:
                    meta = {k_: None for k_ in _NONE_META_KEYS}
                elif split == "train":
                    meta = _ho3d_train_meta(rng, K, t_gl, corners_rest, name, (3,) if k % 2 == 0 else (3, 1))
                else:
                    meta = _ho3d_eval_meta(rng, K, t_gl, corners_rest, name)
                with open(root / split / seq / "meta" / f"{fid}.pkl", "wb") as f:
                    pickle.dump(meta, f, protocol=2)
                img = _background(rng)
                dot = _project((t_gl @ _D)[None], K)[0]
                if key not in none_frames:
                    _paint_dot(img, dot)
                cv2.imwrite(str(root / split / seq / "rgb" / f"{fid}{image_ext}"), img)
                _write_depth_png(root / split / seq / "depth" / f"{fid}.png", np.full((480, 640), -t_gl[2]))
                truth["frames"][key] = {"meta": meta, "dot_uv": dot}
        (root / f"{split}.txt").write_text("\n".join(lines) + "\n")
    if ycb_root is not None:
        for name in sorted(set(objects.values())):
            make_ycb_fixture(ycb_root, name, size=sizes[name])
    return truth


# ---------------------------------------------------------------------------------------------
# DexYCB

DEX_SERIALS = ("836212060125", "839512060362")
DEX_K = {"836212060125": (613.0762329101562, 611.9989624023438, 313.0279846191406, 245.00865173339844),
         "839512060362": (616.0, 615.5, 320.5, 238.0)}
DEX_SUBJECTS = {
    "20200709-subject-01": ("20200709_140042_subject-01_right", "20200709_14", 6),
    "20200820-subject-03": ("20200820_133405_subject-03_right", "20200820_13", 5),
}
#: Known-value frame: subject 01, sequence 0, first serial, frame 0: grasped object (index 1 of
#: ycb_ids, while object 0 has no pose) at this OpenCV translation.
DEX_KNOWN_TRANS = np.array([0.05, -0.03, 0.6])


def make_dexycb_fixture(root, seed: int = 0, with_models: bool = True) -> Dict:
    """Write a small DexYCB tree (data_formats 3.1-3.5, 3.11) under ``root``.

    Subjects 01 (6 sequences, i = 0..5) and 03 (5 sequences); the sorted sequence index ``i``
    decides the s0 split (``i % 5 == 4`` -> val for subject 01, test for subject 03). Each
    sequence has ``meta.yml`` (8 serials, ``num_frames`` 2), ``pose.npz`` and camera folders
    with colour JPGs, uint16 depth PNGs and ``labels_%06d.npz``:

    * subject 01 / sequence 0 has both serials of ``DEX_SERIALS``; its grasped object is
      ``ycb_ids[1]`` and ``pose_y[0]`` is all zeros in frame 0 (the official code's index bug
      would pick the wrong object); frame 0 of the first serial is the known-value frame
      (``DEX_KNOWN_TRANS``); frame 1 of every camera has all-zero ``pose_m`` and -1 joints;
    * subject 01 / sequence 1 frame 1: the grasped object's ``pose_y`` is all zeros;
    * subject 01 / sequence 2 is left-handed;
    * the others have one camera folder (the first serial) and valid frames.

    Every colour image has a red dot at the projected grasped-object centre; ``seg`` holds 255 on
    a disc around the hand joints and the grasped object's class id on a disc at its centre.
    With ``with_models`` the YCB models of the grasped objects are written to ``<root>/models``.

    Returns:
        ``{"frames": {(seq_id, "%06d"): {"pose_m", "pose_y", "joint_2d", "joint_3d", "K",
        "obj_id", "grasp", "dot_uv", "side", "valid", "reason"}}, "betas": {calib: (10,)},
        "sequences": {(subject, i): name}}`` where ``seq_id = subject/sequence/serial``.
    """
    root = Path(root)
    rng = np.random.default_rng(seed)
    calib_dir = root / "calibration"
    (calib_dir / "intrinsics").mkdir(parents=True, exist_ok=True)
    for serial in DEX_SERIALS:
        fx, fy, cx, cy = DEX_K[serial]
        data = {"color": {"fx": fx, "fy": fy, "ppx": cx, "ppy": cy},
                "depth": {"fx": fx * 0.99, "fy": fy * 0.99, "ppx": cx + 1.0, "ppy": cy - 1.0}}
        (calib_dir / "intrinsics" / f"{serial}_640x480.yml").write_text(yaml.safe_dump(data))
    ext_dir = calib_dir / "extrinsics_20200702_151821"
    ext_dir.mkdir(parents=True, exist_ok=True)
    eye = [1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0, 0]
    (ext_dir / "extrinsics.yml").write_text(yaml.safe_dump(
        {"extrinsics": {**{s: eye for s in DEX_SERIALS}, "apriltag": eye}, "master": DEX_SERIALS[0]}))
    truth: Dict = {"frames": {}, "betas": {}, "sequences": {}}
    ycb_sets = ([1, 11, 12, 20], [2, 5, 10, 14], [3, 6, 9, 15], [12, 17, 4, 8])
    grasped = set()
    for subject, (calib, stamp, nseq) in DEX_SUBJECTS.items():
        betas = rng.normal(scale=0.5, size=10)
        truth["betas"][calib] = betas
        (calib_dir / f"mano_{calib}").mkdir(parents=True, exist_ok=True)
        (calib_dir / f"mano_{calib}" / "mano.yml").write_text(yaml.safe_dump({"betas": [float(b) for b in betas]}))
        for i in range(nseq):
            seq = f"{stamp}{10 + i:02d}{20 + 3 * i:02d}"
            truth["sequences"][(subject, i)] = seq
            seq_dir = root / subject / seq
            seq_dir.mkdir(parents=True, exist_ok=True)
            first = subject.endswith("01") and i == 0
            ycb_ids = ycb_sets[i % len(ycb_sets)]
            grasp = 1 if first else 0
            side = "left" if (subject.endswith("01") and i == 2) else "right"
            meta = {"serials": [str(s) for s in
                                ("836212060125", "839512060362", "840412060917", "841412060263",
                                 "932122060857", "932122060861", "932122061900", "932122062010")],
                    "num_frames": 2, "extrinsics": "20200702_151821", "ycb_ids": ycb_ids,
                    "ycb_grasp_ind": grasp, "mano_sides": [side], "mano_calib": [calib]}
            (seq_dir / "meta.yml").write_text(yaml.safe_dump(meta))
            np.savez(seq_dir / "pose.npz", pose_y=np.zeros((2, len(ycb_ids), 7), np.float32),
                     pose_m=np.zeros((2, 1, 51), np.float32))
            grasped.add(ycb_ids[grasp])
            for serial in (DEX_SERIALS if first else DEX_SERIALS[:1]):
                cam_dir = seq_dir / serial
                cam_dir.mkdir(parents=True, exist_ok=True)
                fx, fy, cx, cy = DEX_K[serial]
                K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
                for f in range(2):
                    if first and serial == DEX_SERIALS[0] and f == 0:
                        t = DEX_KNOWN_TRANS.copy()
                    else:
                        t = np.array([rng.uniform(-0.08, 0.08), rng.uniform(-0.06, 0.06), rng.uniform(0.5, 0.75)])
                    pose_y = np.zeros((len(ycb_ids), 3, 4), np.float32)
                    for o in range(len(ycb_ids)):
                        off = np.array([0.25 * (o - grasp), 0.1, 0.0]) if o != grasp else 0
                        pose_y[o, :, :3] = rodrigues(rng.normal(scale=0.8, size=3))
                        pose_y[o, :, 3] = t + off
                    if first and f == 0:
                        pose_y[0] = 0.0
                    no_hand = first and f == 1
                    no_obj = subject.endswith("01") and i == 1 and f == 1
                    if no_obj:
                        pose_y[grasp] = 0.0
                    joint_3d = (t + rng.uniform(-0.06, 0.06, (21, 3))).astype(np.float32)
                    joint_2d = _project(joint_3d, K).astype(np.float32)
                    pose_m = np.concatenate([rng.normal(scale=0.8, size=3), rng.normal(scale=0.6, size=45),
                                             t + rng.uniform(-0.05, 0.05, 3)]).astype(np.float32)[None]
                    if no_hand:
                        pose_m[:] = 0
                        joint_3d[:] = -1
                        joint_2d[:] = -1
                    img = _background(rng)
                    dot = _project(t[None], K)[0]
                    seg = np.zeros((480, 640), np.uint8)
                    if not no_hand:
                        hc = joint_2d.mean(0)
                        cv2.circle(seg, (int(hc[0]), int(hc[1])), 30, 255, thickness=-1)
                    cv2.circle(seg, (int(round(dot[0])), int(round(dot[1]))), 12, ycb_ids[grasp], thickness=-1)
                    _paint_dot(img, dot)
                    cv2.imwrite(str(cam_dir / f"color_{f:06d}.jpg"), img)
                    cv2.imwrite(str(cam_dir / f"aligned_depth_to_color_{f:06d}.png"),
                                np.full((480, 640), int(t[2] * 1000), np.uint16))
                    np.savez_compressed(cam_dir / f"labels_{f:06d}.npz", seg=seg, pose_y=pose_y, pose_m=pose_m,
                                        joint_3d=joint_3d[None], joint_2d=joint_2d[None])
                    reason = "no_hand" if no_hand else "no_obj" if no_obj else None
                    truth["frames"][(f"{subject}/{seq}/{serial}", f"{f:06d}")] = {
                        "pose_m": pose_m[0].astype(np.float64), "pose_y": pose_y, "joint_2d": joint_2d,
                        "joint_3d": joint_3d, "K": K, "obj_id": ycb_ids[grasp], "grasp": grasp, "dot_uv": dot,
                        "side": side, "valid": reason is None, "reason": reason, "betas": betas,
                        "subject": subject, "seq_index": i}
    if with_models:
        from hogan.data.dexycb import YCB_CLASSES

        for cid in sorted(grasped):
            make_ycb_fixture(root, YCB_CLASSES[cid], seed=cid)
    return truth


# ---------------------------------------------------------------------------------------------
# Untrusted-file helpers (tests/reliability)


def write_ho3d_meta(path, meta) -> None:
    """Pickle ``meta`` to ``path`` as the HO-3D fixture does (protocol 2)."""
    with open(path, "wb") as f:
        pickle.dump(meta, f, protocol=2)


def read_ho3d_meta(path):
    """Plain ``pickle.load`` of a fixture meta file (only for files this module wrote)."""
    with open(path, "rb") as f:
        return pickle.load(f)


class TouchMarker:
    """Pickles as ``os.system("touch <marker>")``: loading it with ``pickle.load`` creates ``marker``."""

    def __init__(self, marker) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        import shlex

        return (os.system, (f"touch {shlex.quote(self.marker)}",))


#: The global a :class:`TouchMarker` pickle names (``posix.system`` on Linux).
MALICIOUS_GLOBAL = f"{os.system.__module__}.{os.system.__name__}"


def malicious_pickle_bytes(marker, key: str = "handPose") -> bytes:
    """A protocol-2 pickle of an HO-3D-like dict whose ``key`` value runs ``touch marker`` on load."""
    return pickle.dumps({"objName": "021_bleach_cleanser", key: TouchMarker(marker)}, protocol=2)
