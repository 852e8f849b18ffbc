"""DexYCB loader on a synthetic tree in the real layout: splits, skips, PCA pose, crops, errors."""
from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from fixtures import DEX_KNOWN_TRANS, DEX_SERIALS, make_dexycb_fixture, make_mano_dir
from hogan.data import DexYCBDataset, build_dataset, collate_samples, validate_sample
from hogan.data.dexycb import SNAP_TO_NATIVE, YCB_CLASSES, pca_to_full_pose, split_selection
from hogan.data.paths import DataPathError
from hogan.render.camera import crop_affine

S01, S03 = "20200709-subject-01", "20200820-subject-03"


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    base = tmp_path_factory.mktemp("dexycb")
    truth = make_dexycb_fixture(base / "dex_ycb", with_models=False)
    mano = make_mano_dir(base / "mano", sides=("right", "left"))
    return {"root": base / "dex_ycb", "mano_dir": base / "mano", "mano": mano, "truth": truth}


@pytest.fixture(scope="module")
def train(tree):
    return DexYCBDataset(tree["root"], split="train", mano_dir=tree["mano_dir"], serials=DEX_SERIALS)


def _seq(tree, subject, i, serial=DEX_SERIALS[0]):
    return f"{subject}/{tree['truth']['sequences'][(subject, i)]}/{serial}"


def _pixel(sample, point_cv):
    p = sample["K"].double() @ torch.as_tensor(point_cv, dtype=torch.float64)
    return (p[:2] / p[2]).numpy()


def test_s0_split_by_sequence_index(tree, train):
    ids = train.frame_ids()
    seqs = {s for s, _ in ids}
    # Subject 01: i = 0, 1, 3, 5 (2 is left-handed, 4 is val); subject 03: i = 0..3 (4 is test).
    want = {_seq(tree, S01, 0), _seq(tree, S01, 0, DEX_SERIALS[1]), _seq(tree, S01, 1), _seq(tree, S01, 3),
            _seq(tree, S01, 5)} | {_seq(tree, S03, i) for i in range(4)}
    assert seqs == want
    val = DexYCBDataset(tree["root"], split="val", mano_dir=tree["mano_dir"], serials=DEX_SERIALS)
    assert {s for s, _ in val.frame_ids()} == {_seq(tree, S01, 4)}
    test = DexYCBDataset(tree["root"], split="test", mano_dir=tree["mano_dir"], serials=DEX_SERIALS)
    assert {s for s, _ in test.frame_ids()} == {_seq(tree, S03, 4)}
    assert "20200813-subject-02" in val.missing_subjects
    assert all(f.isdigit() and len(f) == 6 for _, f in ids)


def test_split_selection_tables():
    subj, cams, keep = split_selection("s0", "train")
    assert subj == tuple(range(10)) and cams == tuple(range(8)) and [keep(i) for i in range(6)] == [1, 1, 1, 1, 0, 1]
    assert split_selection("s0", "val")[0] == (0, 1) and split_selection("s0", "test")[0] == tuple(range(2, 10))
    assert split_selection("s1", "test")[0] == (7, 8)
    assert split_selection("s2", "val")[1] == (6,)
    keep3 = split_selection("s3", "val")[2]
    assert keep3(15) and keep3(95) and not keep3(14)
    with pytest.raises(ValueError, match="s0"):
        split_selection("s9", "train")


def test_skipping_rules(tree, train):
    # Frame 1 of sequence 0 (both cameras): pose_m all zero and -1 joints.
    # Frame 1 of sequence 1: the grasped object has no pose. Sequence 2 is left-handed (2 frames).
    assert train.skipped["no hand (pose_m all zero)"] == 2
    assert train.skipped["grasped object has no pose (pose_y row all zero)"] == 1
    assert train.skipped["left hand (sides=('right',))"] == 2 * len(DEX_SERIALS)
    kept = set(train.frame_ids())
    for key, t in tree["truth"]["frames"].items():
        if t["side"] == "right" and t["seq_index"] % 5 != 4:
            assert (key in kept) == t["valid"], key
    # Without a serial filter the 6 absent camera folders of each sequence are counted, not hidden.
    every = DexYCBDataset(tree["root"], split="val", mano_dir=tree["mano_dir"])
    assert every.skipped["camera folder not on disk"] == 7 * 2


def test_every_sample_meets_the_contract(train):
    samples = [train[i] for i in range(len(train))]
    for i, s in enumerate(samples):
        validate_sample(s, name=f"dexycb[{i}]")
        assert s["mask_hand"].shape == (1, 128, 128) and s["mask_obj"].shape == (1, 128, 128)
        assert s["hand_side"] == "right" and s["source"] == "dexycb"
    batch = collate_samples(samples)
    assert batch["mask_obj"].shape == (len(train), 1, 128, 128) and len(batch["seq"]) == len(train)


def test_known_value_frame(tree, train):
    key = (_seq(tree, S01, 0), "000000")
    t = tree["truth"]["frames"][key]
    s = train[train.index_of(*key)]
    # The grasped object is ycb_ids[1] (pose_y[0] is all zero here: the index must not shift).
    assert t["grasp"] == 1 and s["obj_name"] == YCB_CLASSES[11] == "019_pitcher_base"
    np.testing.assert_allclose(s["obj_trans"].numpy(), DEX_KNOWN_TRANS, atol=1e-7)
    np.testing.assert_allclose(s["obj_rot"].numpy(), t["pose_y"][1, :, :3], atol=1e-7)
    u, v = _pixel(s, DEX_KNOWN_TRANS)
    A = crop_affine(s["crop_box"].double().tolist(), 128)
    np.testing.assert_allclose(A @ [*t["dot_uv"], 1.0], [u, v], atol=1e-3)
    r, g, b = s["image"][:, int(round(v)), int(round(u))].tolist()
    assert r > 0.6 and g < -0.4 and b < -0.4, (r, g, b)
    assert s["mask_obj"][0, int(round(v)), int(round(u))] == 1.0
    assert s["mask_hand"][0, int(round(v)), int(round(u))] == 0.0


def test_dot_and_masks_in_every_frame(train):
    for i in range(len(train)):
        s = train[i]
        u, v = _pixel(s, s["obj_trans"].double())
        assert s["image"][0, int(round(v)), int(round(u))] > 0.5, train.frame_ids()[i]
        assert s["mask_obj"][0, int(round(v)), int(round(u))] == 1.0
        assert float(s["mask_hand"].sum()) > 0


def test_pca_pose_conversion(tree, train):
    mano = tree["mano"]["right"]
    for key in [(_seq(tree, S01, 0), "000000"), (_seq(tree, S03, 2), "000001")]:
        t = tree["truth"]["frames"][key]
        s = train[train.index_of(*key)]
        pm = t["pose_m"]
        want = np.concatenate([pm[:3], mano["hands_mean"] + pm[3:48] @ mano["hands_components"]])
        np.testing.assert_allclose(s["hand_pose"].numpy(), want, atol=1e-5)
        np.testing.assert_allclose(s["hand_trans"].numpy(), pm[48:51], atol=0)
        np.testing.assert_allclose(s["hand_betas"].numpy(), t["betas"], atol=1e-7)
        np.testing.assert_allclose(s["hand_joints"].numpy(), t["joint_3d"][list(SNAP_TO_NATIVE)], atol=0)


def test_pca_mesh_equals_full_pose_mesh(tree, train):
    mano_mod = pytest.importorskip("hogan.hand.mano")
    pca = mano_mod.load_mano(tree["mano_dir"], use_pca=True, num_pca_comps=45, flat_hand_mean=False, dtype=torch.float64)
    full = mano_mod.load_mano(tree["mano_dir"], flat_hand_mean=True, dtype=torch.float64)
    key = (_seq(tree, S01, 3), "000000")
    pm = torch.as_tensor(tree["truth"]["frames"][key]["pose_m"])[None]
    betas = torch.as_tensor(tree["truth"]["frames"][key]["betas"])[None]
    ref = pca(global_orient=pm[:, :3], hand_pose=pm[:, 3:48], betas=betas, transl=pm[:, 48:])
    s = train[train.index_of(*key)]
    got = full(global_orient=s["hand_pose"][None, :3].double(), hand_pose=s["hand_pose"][None, 3:].double(),
               betas=s["hand_betas"][None].double(), transl=s["hand_trans"][None].double())
    torch.testing.assert_close(got.vertices, ref.vertices, atol=1e-5, rtol=0)


def test_pca_to_full_pose_checks():
    comps = np.eye(45)
    out = pca_to_full_pose(np.arange(48.0), np.ones(45), comps)
    np.testing.assert_allclose(out, np.concatenate([np.arange(3.0), 1 + np.arange(3.0, 48.0)]))
    with pytest.raises(ValueError, match="48"):
        pca_to_full_pose(np.zeros(45), np.zeros(45), comps)


def test_snap_to_native_order():
    native_to_snap = [0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20]
    native = np.arange(21)
    snap = native[native_to_snap]
    assert list(snap[list(SNAP_TO_NATIVE)]) == list(native)


def test_left_hands(tree):
    ds = DexYCBDataset(tree["root"], mano_dir=tree["mano_dir"], serials=DEX_SERIALS[:1], sides=("right", "left"))
    left_seq = _seq(tree, S01, 2)
    idx = ds.sequence_index()[left_seq]
    assert len(idx) == 2
    s = ds[idx[0]]
    validate_sample(s)
    assert s["hand_side"] == "left"
    left = tree["mano"]["left"]
    pm = tree["truth"]["frames"][(left_seq, "000000")]["pose_m"]
    np.testing.assert_allclose(s["hand_pose"][3:].numpy(), left["hands_mean"] + pm[3:48] @ left["hands_components"], atol=1e-5)


def test_serial_filter(tree):
    ds = DexYCBDataset(tree["root"], mano_dir=tree["mano_dir"], serials=[DEX_SERIALS[1]])
    assert ds.frame_ids() == [(_seq(tree, S01, 0, DEX_SERIALS[1]), "000000")]
    with pytest.raises(ValueError, match="unknown DexYCB serials"):
        DexYCBDataset(tree["root"], mano_dir=tree["mano_dir"], serials=["123"])


def test_radius_crop_without_models(train):
    assert train.ycb_root is None
    s = train[0]
    # The centre padded by 0.08 m must fit in the crop.
    t = s["obj_trans"].double()
    for d in ([0.08, 0, 0], [-0.08, 0, 0], [0, 0.08, 0], [0, -0.08, 0]):
        u, v = _pixel(s, t + torch.tensor(d, dtype=torch.float64))
        assert -0.5 <= u <= 127.5 and -0.5 <= v <= 127.5


def test_crop_from_ycb_model(tree, tmp_path):
    pytest.importorskip("hogan.objects.ycb")
    from fixtures import make_ycb_fixture
    from hogan.render.camera import square_box

    verts = {}
    for cid in (1, 2, 3, 11, 12):
        verts[YCB_CLASSES[cid]] = make_ycb_fixture(tmp_path, YCB_CLASSES[cid], size=(0.3, 0.05, 0.05), seed=cid)["verts"]
    ds = DexYCBDataset(tree["root"], mano_dir=tree["mano_dir"], serials=DEX_SERIALS, ycb_root=tmp_path)
    assert ds.ycb_root == tmp_path.absolute()
    for i in range(len(ds)):
        s = ds[i]
        validate_sample(s)
        t = tree["truth"]["frames"][ds.frame_ids()[i]]
        pose = t["pose_y"][t["grasp"]].astype(np.float64)
        p = (verts[s["obj_name"]] @ pose[:, :3].T + pose[:, 3]) @ t["K"].T
        uv = np.concatenate([t["joint_2d"], p[:, :2] / p[:, 2:]])
        # The crop is the square box around the joints and the projected model vertices.
        np.testing.assert_allclose(s["crop_box"].numpy(), square_box(uv + 0.5, scale=1.3), rtol=1e-6)
        for x in (-0.15, 0.15):  # so the long box's end faces are inside the crop
            u, v = _pixel(s, s["obj_rot"].double() @ torch.tensor([x, 0.0, 0.0], dtype=torch.float64) + s["obj_trans"].double())
            assert -0.5 <= u <= 127.5 and -0.5 <= v <= 127.5


def test_ycb_models_folder_as_root(tree, tmp_path):
    from fixtures import make_ycb_fixture

    for cid in (1, 2, 3, 11, 12):
        make_ycb_fixture(tmp_path, YCB_CLASSES[cid])
    ds = DexYCBDataset(tree["root"], mano_dir=tree["mano_dir"], serials=DEX_SERIALS, ycb_root=tmp_path / "models")
    assert ds.ycb_root == (tmp_path / "models").absolute()
    (tmp_path / "models" / YCB_CLASSES[11] / "textured_simple.obj").unlink()
    with pytest.raises(DataPathError, match=f"{YCB_CLASSES[11]}/textured_simple.obj"):
        DexYCBDataset(tree["root"], mano_dir=tree["mano_dir"], serials=DEX_SERIALS, ycb_root=tmp_path)


def test_registry_and_env(tree, monkeypatch):
    monkeypatch.setenv("HOGAN_DEXYCB_DIR", str(tree["root"]))
    monkeypatch.setenv("HOGAN_MANO_DIR", str(tree["mano_dir"]))
    monkeypatch.delenv("HOGAN_YCB_ROOT", raising=False)
    ds = build_dataset("dexycb", split="val", serials=DEX_SERIALS, image_size=64)
    assert ds[0]["image"].shape == (3, 64, 64)
    monkeypatch.delenv("HOGAN_DEXYCB_DIR")
    with pytest.raises(DataPathError, match="HOGAN_DEXYCB_DIR"):
        DexYCBDataset()
    monkeypatch.delenv("HOGAN_MANO_DIR")
    with pytest.raises(DataPathError, match="HOGAN_MANO_DIR"):
        DexYCBDataset(tree["root"])


def test_missing_files_are_named(tree, tmp_path):
    root = tmp_path / "dex_ycb"
    shutil.copytree(tree["root"], root)
    (root / "calibration" / "intrinsics" / f"{DEX_SERIALS[0]}_640x480.yml").unlink()
    with pytest.raises(DataPathError, match=f"intrinsics/{DEX_SERIALS[0]}_640x480.yml"):
        DexYCBDataset(root, mano_dir=tree["mano_dir"])
    shutil.rmtree(root / "calibration" / "mano_20200709_140042_subject-01_right")
    with pytest.raises(DataPathError, match="mano_20200709_140042_subject-01_right/mano.yml"):
        DexYCBDataset(root, mano_dir=tree["mano_dir"])
    seq = tree["truth"]["sequences"][(S01, 0)]
    (root / S01 / seq / "meta.yml").unlink()
    with pytest.raises(DataPathError, match=f"{seq}/meta.yml"):
        DexYCBDataset(root, mano_dir=tree["mano_dir"])
    with pytest.raises(DataPathError, match="subject"):
        DexYCBDataset(tmp_path, mano_dir=tree["mano_dir"])
