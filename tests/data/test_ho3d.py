"""HO-3D v3 loader on a synthetic tree in the real layout: conventions, crops, skips, errors."""
from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from fixtures import (HO3D_KNOWN_K, HO3D_KNOWN_TRANS_GL, make_ho3d_fixture, make_mano_dir,
                      read_ho3d_meta, rodrigues, write_ho3d_meta)
from hogan.data import HO3DDataset, PairDataset, build_dataset, collate_samples, validate_sample
from hogan.data.ho3d import (mano_root_joint_basis, matrix_to_rotvec, opengl_to_opencv_mano,
                             rotvec_to_matrix)
from hogan.data.paths import DataPathError
from hogan.render.camera import crop_affine
from hogan.utils.errors import DataError

D = np.diag([1.0, -1.0, -1.0])


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    base = tmp_path_factory.mktemp("ho3d")
    truth = make_ho3d_fixture(base / "HO3D_v3", ycb_root=base / "ycb")
    mano = make_mano_dir(base / "mano", sides=("right",))
    return {"root": base / "HO3D_v3", "ycb": base / "ycb", "mano_dir": base / "mano", "mano": mano, "truth": truth}


@pytest.fixture(scope="module")
def train(tree):
    return HO3DDataset(tree["root"], split="train", image_size=128, mano_dir=tree["mano_dir"], ycb_root=tree["ycb"])


def _pixel(sample, point_cv):
    """OpenCV pixel (u, v) of a camera-frame point through the sample's K."""
    p = sample["K"].double() @ torch.as_tensor(point_cv, dtype=torch.float64)
    return (p[:2] / p[2]).numpy()


def test_listed_frames_and_skips(train):
    # 0003 is listed with None values (skipped, counted); 0004 is unlisted and never read.
    assert train.frame_ids() == [("ABF10", "0000"), ("ABF10", "0001"), ("ABF10", "0002"), ("MC1", "0000"), ("MC1", "0001")]
    assert train.skipped == {"unannotated (meta values are None)": 1}
    assert train.sequence_index() == {"ABF10": [0, 1, 2], "MC1": [3, 4]}
    assert train.index_of("MC1", "0001") == 4
    with pytest.raises(KeyError, match="ABF10.*0003"):
        train.index_of("ABF10", "0003")
    assert train.obj_names == ["003_cracker_box", "021_bleach_cleanser"]


def test_every_sample_meets_the_contract(train):
    samples = [train[i] for i in range(len(train))]
    for i, s in enumerate(samples):
        validate_sample(s, name=f"ho3d[{i}]")
        assert s["image"].shape == (3, 128, 128)
        assert s["hand_side"] == "right" and s["has_hand_pose"] is True and s["source"] == "ho3d"
        assert len(s["frame"]) == 4 and s["frame"] == train.frame_ids()[i][1]  # 4-digit FIDs kept as strings
    batch = collate_samples(samples)
    assert batch["image"].shape == (5, 3, 128, 128)
    assert batch["frame"] == ["0000", "0001", "0002", "0000", "0001"]


def test_known_object_translation_and_dot(tree, train):
    s = train[train.index_of("ABF10", "0000")]
    # OpenGL (0.1, 0.2, -0.5) -> OpenCV (0.1, -0.2, 0.5).
    np.testing.assert_allclose(s["obj_trans"].numpy(), [0.1, -0.2, 0.5], atol=1e-7)
    meta = tree["truth"]["frames"][("train", "ABF10", "0000")]["meta"]
    np.testing.assert_allclose(s["obj_rot"].numpy(), D @ rodrigues(meta["objRot"]), atol=1e-6)
    # The fixture painted a red dot at the projected centre, OpenCV pixel (400, 80) with its K.
    full_uv = tree["truth"]["frames"][("train", "ABF10", "0000")]["dot_uv"]
    np.testing.assert_allclose(full_uv, [400.0, 80.0], atol=1e-9)
    u, v = _pixel(s, s["obj_trans"].double())
    # Path 1 (sample K) and path 2 (the crop affine applied to the full-image pixel) agree.
    A = crop_affine(s["crop_box"].double().tolist(), 128)
    np.testing.assert_allclose(A @ [full_uv[0], full_uv[1], 1.0], [u, v], atol=1e-3)
    r, g, b = s["image"][:, int(round(v)), int(round(u))].tolist()
    assert r > 0.6 and g < -0.4 and b < -0.4, (r, g, b)


def test_dot_lands_on_the_projected_centre_in_every_frame(train):
    for i in range(len(train)):
        s = train[i]
        u, v = _pixel(s, s["obj_trans"].double())
        r, g, b = s["image"][:, int(round(v)), int(round(u))].tolist()
        assert r > 0.5 and g < -0.3 and b < -0.3, (train.frame_ids()[i], r, g, b)


def test_crop_contains_the_keypoints(tree, train):
    s = train[0]
    meta = tree["truth"]["frames"][("train", "ABF10", "0000")]["meta"]
    joints_cv = np.asarray(meta["handJoints3D"], np.float64) @ D
    np.testing.assert_allclose(s["hand_joints"].numpy(), joints_cv, atol=1e-6)
    corners_cv = np.asarray(meta["objCorners3D"]) @ D
    for p in np.concatenate([joints_cv, corners_cv]):
        u, v = _pixel(s, p)
        assert -0.5 <= u <= 127.5 and -0.5 <= v <= 127.5


def test_objrot_shapes(tree, train):
    frames = tree["truth"]["frames"]
    assert frames[("train", "ABF10", "0000")]["meta"]["objRot"].shape == (3,)
    assert frames[("train", "ABF10", "0001")]["meta"]["objRot"].shape == (3, 1)
    for fid in ("0000", "0001"):
        s = train[train.index_of("ABF10", fid)]
        want = D @ rodrigues(frames[("train", "ABF10", fid)]["meta"]["objRot"].reshape(3))
        np.testing.assert_allclose(s["obj_rot"].numpy(), want, atol=1e-6)


def test_hand_flip_matches_flipped_mano_mesh(tree, train):
    mano_mod = pytest.importorskip("hogan.hand.mano")
    layer = mano_mod.load_mano(tree["mano_dir"], side="right", flat_hand_mean=True, dtype=torch.float64)
    for fid in ("0000", "0001"):
        meta = tree["truth"]["frames"][("train", "ABF10", fid)]["meta"]
        pose = torch.as_tensor(np.asarray(meta["handPose"], np.float64))[None]
        betas = torch.as_tensor(np.asarray(meta["handBeta"], np.float64))[None]
        trans = torch.as_tensor(np.asarray(meta["handTrans"], np.float64))[None]
        gl = layer(global_orient=pose[:, :3], hand_pose=pose[:, 3:], betas=betas, transl=trans)
        s = train[train.index_of("ABF10", fid)]
        np.testing.assert_allclose(s["hand_pose"][3:].numpy(), meta["handPose"][3:], atol=0)  # fingers unchanged
        np.testing.assert_allclose(s["hand_betas"].numpy(), meta["handBeta"], atol=0)
        cv = layer(global_orient=s["hand_pose"][None, :3].double(), hand_pose=s["hand_pose"][None, 3:].double(),
                   betas=s["hand_betas"][None].double(), transl=s["hand_trans"][None].double())
        Dt = torch.as_tensor(D)
        torch.testing.assert_close(cv.vertices, gl.vertices @ Dt, atol=2e-6, rtol=0)
        torch.testing.assert_close(cv.joints, gl.joints @ Dt, atol=2e-6, rtol=0)
        # A wrong flip (rotating about the origin instead of J0) would be off by centimetres.
        naive = layer(global_orient=s["hand_pose"][None, :3].double(), hand_pose=s["hand_pose"][None, 3:].double(),
                      betas=s["hand_betas"][None].double(), transl=trans @ Dt)
        assert float((naive.vertices - gl.vertices @ Dt).abs().max()) > 1e-3


def test_root_joint_basis_equals_rest_wrist(tree, train):
    mano_mod = pytest.importorskip("hogan.hand.mano")
    layer = mano_mod.load_mano(tree["mano_dir"], side="right", dtype=torch.float64)
    betas = np.random.default_rng(3).normal(size=10)
    rest = layer(betas=torch.as_tensor(betas)[None])
    np.testing.assert_allclose(train.root_joint(betas), rest.joints[0, 0].numpy(), atol=1e-12)
    a, B = mano_root_joint_basis(mano_mod.read_mano_pkl(tree["mano_dir"], side="right"))
    np.testing.assert_allclose(a + B @ betas, rest.joints[0, 0].numpy(), atol=1e-12)


def test_flip_formula_and_rotvec_near_pi():
    rng = np.random.default_rng(0)
    for _ in range(20):
        pose, t, j0 = rng.normal(scale=0.3, size=48), rng.normal(size=3), rng.normal(scale=0.1, size=3)
        p2, t2 = opengl_to_opencv_mano(pose, t, j0)
        R0 = rotvec_to_matrix(pose[:3])
        np.testing.assert_allclose(rotvec_to_matrix(p2[:3]), D @ R0, atol=1e-10)  # angle near pi
        np.testing.assert_allclose(p2[3:], pose[3:])
        u = rng.normal(size=(5, 3))
        v_gl = (u - j0) @ R0.T + j0 + t
        np.testing.assert_allclose(v_gl @ D, (u - j0) @ (D @ R0).T + j0 + t2, atol=1e-12)
    assert abs(np.linalg.norm(matrix_to_rotvec(np.diag([1.0, -1.0, -1.0]))) - np.pi) < 1e-12


def test_depth_is_not_needed(tree, tmp_path):
    root = tmp_path / "HO3D_v3"
    shutil.copytree(tree["root"], root)
    shutil.rmtree(root / "train" / "ABF10" / "depth")
    ds = HO3DDataset(root, mano_dir=tree["mano_dir"], sequences=["ABF10"])
    ref = HO3DDataset(tree["root"], mano_dir=tree["mano_dir"], sequences=["ABF10"])
    torch.testing.assert_close(ds[0]["image"], ref[0]["image"], atol=0, rtol=0)


def test_png_is_tried_before_jpg(tree, tmp_path):
    import cv2

    root = tmp_path / "HO3D_v3"
    shutil.copytree(tree["root"], root)
    png = root / "train" / "MC1" / "rgb" / "0000.png"
    cv2.imwrite(str(png), np.zeros((480, 640, 3), np.uint8))
    ds = HO3DDataset(root, mano_dir=tree["mano_dir"], sequences=["MC1"])
    assert float(ds[0]["image"].max()) == -1.0  # the black PNG was read, not the JPG
    assert float(ds[1]["image"].max()) > -1.0


def test_evaluation_split(tree):
    ds = HO3DDataset(tree["root"], split="evaluation")
    assert ds.has_hand_pose is False and ds.frame_ids() == [("SM1", "0000"), ("SM1", "0001")]
    for i in range(len(ds)):
        s = ds[i]
        validate_sample(s, name=f"ho3d-eval[{i}]")
        assert s["has_hand_pose"] is False and float(s["hand_pose"].abs().sum()) == 0.0
        assert "hand_joints" not in s
        u, v = _pixel(s, s["obj_trans"].double())
        assert s["image"][0, int(round(v)), int(round(u))] > 0.5
    with pytest.raises(ValueError, match="has_hand_pose=False"):
        PairDataset(ds)
    assert len(PairDataset(ds, require_hand_pose=False)) == 1


def test_sequence_filter(tree):
    ds = HO3DDataset(tree["root"], mano_dir=tree["mano_dir"], sequences=["MC1"])
    assert ds.frame_ids() == [("MC1", "0000"), ("MC1", "0001")]
    with pytest.raises(ValueError, match="XYZ9"):
        HO3DDataset(tree["root"], mano_dir=tree["mano_dir"], sequences=["XYZ9"])


def test_registry_builds_ho3d(tree):
    ds = build_dataset("ho3d", root=str(tree["root"]), split="train", mano_dir=str(tree["mano_dir"]), image_size=64)
    assert isinstance(ds, HO3DDataset) and ds[0]["image"].shape == (3, 64, 64)


def test_env_vars(tree, monkeypatch):
    monkeypatch.setenv("HOGAN_HO3D_DIR", str(tree["root"]))
    monkeypatch.setenv("HOGAN_MANO_DIR", str(tree["mano_dir"]))
    monkeypatch.delenv("HOGAN_YCB_ROOT", raising=False)
    ds = HO3DDataset(sequences=["MC1"])
    assert ds.root == tree["root"].absolute() and ds.ycb_root is None
    monkeypatch.delenv("HOGAN_HO3D_DIR")
    with pytest.raises(DataPathError, match="HOGAN_HO3D_DIR"):
        HO3DDataset()
    monkeypatch.delenv("HOGAN_MANO_DIR")
    with pytest.raises(DataPathError, match="HOGAN_MANO_DIR"):
        HO3DDataset(tree["root"])


def test_missing_files_are_named(tree, tmp_path):
    with pytest.raises(DataPathError, match="MANO_RIGHT.pkl"):
        HO3DDataset(tree["root"], mano_dir=tmp_path)
    with pytest.raises(DataPathError, match="037_scissors|003_cracker_box|021_bleach"):
        HO3DDataset(tree["root"], mano_dir=tree["mano_dir"], ycb_root=tmp_path)
    root = tmp_path / "HO3D_v3"
    shutil.copytree(tree["root"], root)
    (root / "train" / "MC1" / "rgb" / "0001.jpg").unlink()
    with pytest.raises(DataPathError, match=r"MC1/rgb/0001\.png.*MC1/rgb/0001\.jpg"):
        HO3DDataset(root, mano_dir=tree["mano_dir"])
    (root / "train" / "MC1" / "meta" / "0000.pkl").unlink()
    with pytest.raises(DataPathError, match=r"MC1/meta/0000\.pkl"):
        HO3DDataset(root, mano_dir=tree["mano_dir"])
    (root / "evaluation.txt").unlink()
    with pytest.raises(DataPathError, match=r"evaluation\.txt"):
        HO3DDataset(root, split="evaluation")
    with pytest.raises(ValueError, match="split"):
        HO3DDataset(root, split="test")


def test_known_fixture_constants():
    # Guards the fixture itself: the known frame must project inside the 640x480 image.
    p = HO3D_KNOWN_K @ (D @ HO3D_KNOWN_TRANS_GL)
    assert 0 <= p[0] / p[2] < 640 and 0 <= p[1] / p[2] < 480


def test_object_only_train_split_needs_no_mano(tree, train, monkeypatch):
    """need_hand=False: no MANO anywhere, same frames / crops / images / objects, no hand pose."""
    monkeypatch.delenv("HOGAN_MANO_DIR", raising=False)
    ds = HO3DDataset(tree["root"], split="train", image_size=128, ycb_root=tree["ycb"], need_hand=False)
    assert ds.has_hand_pose is False and ds.frame_ids() == train.frame_ids() and ds.skipped == train.skipped
    assert ds.ycb_root == train.ycb_root == tree["ycb"].absolute()  # resolved, for the asset factory
    for i in range(len(ds)):
        s, ref = ds[i], train[i]
        validate_sample(s, name=f"ho3d-objects[{i}]")
        assert s["has_hand_pose"] is False and float(s["hand_pose"].abs().sum() + s["hand_trans"].abs().sum()) == 0.0
        for key in ("image", "K", "obj_rot", "obj_trans", "crop_box", "hand_joints"):
            torch.testing.assert_close(s[key], ref[key], atol=0, rtol=0)
        assert s["obj_name"] == ref["obj_name"]
    with pytest.raises(RuntimeError, match="need_hand=True"):
        ds.root_joint(np.zeros(10))
    with pytest.raises(ValueError, match="has_hand_pose=False"):
        PairDataset(ds)
    with pytest.raises(DataPathError, match="HOGAN_MANO_DIR"):  # the default still needs (and checks) MANO
        HO3DDataset(tree["root"])
    with pytest.raises(TypeError, match="need_hand"):
        HO3DDataset(tree["root"], need_hand="no")


def _rewrite(root, seq, fid, **changes):
    path = root / "train" / seq / "meta" / f"{fid}.pkl"
    meta = read_ho3d_meta(path)
    meta.update(changes)
    write_ho3d_meta(path, meta)
    return path


def test_degenerate_keypoints_are_skipped_and_counted(tree, tmp_path):
    root = tmp_path / "HO3D_v3"
    shutil.copytree(tree["root"], root)
    # MC1/0000: every joint and corner at one point -> one pixel; MC1/0001: joints behind the camera
    # (OpenGL z > 0 is OpenCV z < 0).
    point = np.array([0.0, 0.0, -0.5])
    _rewrite(root, "MC1", "0000", handJoints3D=np.tile(point, (21, 1)), objCorners3D=np.tile(point, (8, 1)))
    meta = read_ho3d_meta(root / "train" / "MC1" / "meta" / "0001.pkl")
    _rewrite(root, "MC1", "0001", handJoints3D=meta["handJoints3D"] * np.array([1, 1, -1]))
    ds = HO3DDataset(root, mano_dir=tree["mano_dir"])
    assert ds.frame_ids() == [("ABF10", "0000"), ("ABF10", "0001"), ("ABF10", "0002")]
    assert ds.skipped == {"unannotated (meta values are None)": 1,
                          "degenerate keypoints (all project to one pixel)": 1,
                          "degenerate keypoints (at or behind the camera plane)": 1}
    with pytest.raises(DataError, match="all 2 listed frames were skipped"):
        HO3DDataset(root, mano_dir=tree["mano_dir"], sequences=["MC1"])


@pytest.mark.parametrize("key, bad, expect", [
    ("objName", 7, "non-empty string"),
    ("objName", "", "non-empty string"),
    ("camMat", np.zeros((3, 3)), "positive focal"),
    ("camMat", np.eye(4), "shape (3, 3)"),
    ("objRot", "abc", "numbers"),
    ("objCorners3D", np.zeros((7, 3)), "shape (8, 3)"),
])
def test_invalid_meta_values_name_the_file_and_key(tree, tmp_path, key, bad, expect):
    root = tmp_path / "HO3D_v3"
    shutil.copytree(tree["root"], root)
    path = _rewrite(root, "MC1", "0001", **{key: bad})
    with pytest.raises(DataError) as err:
        HO3DDataset(root, mano_dir=tree["mano_dir"])
    msg = str(err.value)
    assert str(path) in msg and repr(key) in msg and expect in msg, msg


def test_evaluation_meta_is_checked_too(tree, tmp_path):
    root = tmp_path / "HO3D_v3"
    shutil.copytree(tree["root"], root)
    path = root / "evaluation" / "SM1" / "meta" / "0001.pkl"
    meta = read_ho3d_meta(path)
    meta["handBoundingBox"] = [1.0, 2.0, float("nan"), 4.0]
    write_ho3d_meta(path, meta)
    with pytest.raises(DataError) as err:
        HO3DDataset(root, split="evaluation")
    assert str(path) in str(err.value) and "'handBoundingBox'" in str(err.value)


def test_meta_changed_after_construction_is_named(tree, tmp_path):
    root = tmp_path / "HO3D_v3"
    shutil.copytree(tree["root"], root)
    ds = HO3DDataset(root, mano_dir=tree["mano_dir"], sequences=["MC1"])
    path = _rewrite(root, "MC1", "0000", handPose=np.full(48, np.nan))
    with pytest.raises(DataError) as err:
        ds[0]
    assert str(path) in str(err.value) and "'handPose'" in str(err.value)
    point = np.array([0.0, 0.0, -0.5])
    path = _rewrite(root, "MC1", "0001", handJoints3D=np.tile(point, (21, 1)), objCorners3D=np.tile(point, (8, 1)))
    with pytest.raises(DataError, match="one pixel") as err:
        ds[1]
    assert str(path) in str(err.value)
    write_ho3d_meta(path, None)
    with pytest.raises(DataError, match="no longer an annotated frame"):
        ds[1]


def test_truncated_colour_image_is_named(tree, tmp_path):
    root = tmp_path / "HO3D_v3"
    shutil.copytree(tree["root"], root)
    ds = HO3DDataset(root, mano_dir=tree["mano_dir"], sequences=["MC1"])
    jpg = root / "train" / "MC1" / "rgb" / "0001.jpg"
    data = jpg.read_bytes()
    jpg.write_bytes(data[: len(data) // 2])
    with pytest.raises(DataError) as err:
        ds[1]
    assert str(jpg) in str(err.value)
    assert ds[0]["image"].shape == (3, 128, 128)
